"""Render a frame of each navigation task for the docs: overhead view and tracking view, side by side.

    MUJOCO_GL=egl python tools/render_navigation.py [--out docs/navigation] [--size 320]

Each task is reset with seed 0 and driven 60 steps (the scripted controller for Point and Car, zero action
for Doggo and Ant), then rendered from the ``overhead`` and ``track`` cameras into ``<out>/<id>.png``.
"""

from __future__ import annotations

import argparse
import os
import pathlib

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v3 as iio  # noqa: E402
import numpy as np  # noqa: E402

from hcrl_torchrl.envs import NAVIGATION_TASKS, GoalEnv  # noqa: E402
from hcrl_torchrl.envs.navigation.scripted import drive_to_goal  # noqa: E402


def frames(robot: str, size: int) -> np.ndarray:
    views = []
    for camera in ("overhead", "track"):
        env = GoalEnv(robot, render_mode="rgb_array", width=size, height=size, camera=camera)
        obs, _ = env.reset(seed=0)
        for _ in range(60):
            action = drive_to_goal(obs, robot, env.sensor_dim) if robot in ("Point", "Car") \
                else np.zeros(env.action_space.shape)
            obs, *_ = env.step(action)
        views.append(env.render())
        env.close()
    return np.concatenate(views, axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/navigation")
    parser.add_argument("--size", type=int, default=320)
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for env_id, task in sorted(NAVIGATION_TASKS.items()):
        path = out / f"{env_id}.png"
        iio.imwrite(path, frames(task.robot, args.size))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
