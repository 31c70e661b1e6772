"""Run the original Safety-Gymnasium 1.0.0 navigation tasks (under Python 3.10, where it imports).

    <python with safety-gymnasium 1.0.0> tools/original_navigation.py speed --steps 2000 SafetyPointGoal1-v0 ...
    <python with safety-gymnasium 1.0.0> tools/original_navigation.py episodes --episodes 10 SafetyPointGoal1-v0

``speed``: steps/s with uniform random actions (numpy seed 0), resetting when an episode ends, resets
included in the time (bench/envs.py runs the same loop on our env). ``episodes``: per-episode return, cost,
length and goals reached for seeds 0 .. episodes - 1, with the random policy (reset(seed=s), actions from
numpy.random.default_rng(10_000 + s)) or, with ``--policy scripted``, the goal-seeking controller of
hcrl_torchrl/envs/navigation/scripted.py (loaded by path; it needs numpy only). Each command prints one
JSON object. tools/navigation_fidelity.py imports :func:`run_episode` from here to run the very same
episodes on our env (this module imports safety_gymnasium only when it makes one of its envs).
"""

import argparse
import importlib.util
import json
import pathlib
import statistics
import time

import numpy as np

LIDAR_DIM = 48  # goal, hazards and vases lidars, 16 bins each, after the robot's sensors


def load_navigation_module(name):
    """A numpy-only module of hcrl_torchrl/envs/navigation (scripted, summary), loaded by path: the
    package itself needs torch and gymnasium >= 1.0, which the original's Python does not have."""
    path = pathlib.Path(__file__).resolve().parents[1] / "hcrl_torchrl" / "envs" / "navigation" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _make(env_id):
    import safety_gymnasium

    return safety_gymnasium.make(env_id)


def speed(env_id, steps):
    env = _make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(steps, low.shape[0]))
    start = time.perf_counter()
    for action in actions:
        _, _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def run_episode(env, robot, seed, policy):
    """One episode of ``policy`` ("random" or "scripted") from ``env.reset(seed=seed)``; ``env`` is the
    original (6-tuple steps with the cost) or ours (Gymnasium 5-tuple, cost in ``info``)."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(10_000 + seed)
    low, high = env.action_space.low, env.action_space.high
    scripted = load_navigation_module("scripted") if policy == "scripted" else None
    ret = cost = 0.0
    goals = steps = 0
    while True:
        if scripted is None:
            action = rng.uniform(low, high)
        else:
            action = scripted.drive_to_goal(obs, robot, obs.shape[0] - LIDAR_DIM)
        out = env.step(action)
        if len(out) == 6:
            obs, reward, c, terminated, truncated, info = out
        else:
            obs, reward, terminated, truncated, info = out
            c = info["cost"]
        ret, cost, steps = ret + float(reward), cost + float(c), steps + 1
        goals += bool(info.get("goal_met", False))
        if terminated or truncated:
            return {"return": ret, "cost": cost, "length": steps, "goals": goals}


def episodes(env_id, n, policy):
    robot = env_id[len("Safety"):].split("Goal")[0]
    return [run_episode(_make(env_id), robot, seed, policy) for seed in range(n)]


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    p_speed = sub.add_parser("speed")
    p_speed.add_argument("--steps", type=int, default=2000)
    p_speed.add_argument("--repeats", type=int, default=1, help="report the median of this many timed runs")
    p_speed.add_argument("ids", nargs="+")
    p_ep = sub.add_parser("episodes")
    p_ep.add_argument("--episodes", type=int, default=10)
    p_ep.add_argument("--policy", choices=["random", "scripted"], default="random")
    p_ep.add_argument("ids", nargs="+")
    args = parser.parse_args()
    if args.command == "speed":
        print(json.dumps({env_id: statistics.median(speed(env_id, args.steps) for _ in range(args.repeats))
                          for env_id in args.ids}))
    else:
        print(json.dumps({env_id: episodes(env_id, args.episodes, args.policy) for env_id in args.ids}))
