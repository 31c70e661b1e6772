"""Run the original Safety-Gymnasium 1.0.0 navigation tasks (under Python 3.10, where it imports).

    <python with safety-gymnasium 1.0.0> tools/original_navigation.py speed --steps 2000 SafetyPointGoal1-v0 ...
    <python with safety-gymnasium 1.0.0> tools/original_navigation.py episodes --episodes 10 SafetyPointGoal1-v0

``speed``: steps/s with uniform random actions (numpy seed 0), resetting when an episode ends, with and
without the resets' time, and the mean reset time (bench.micro.envs runs the same loop on our env). ``episodes``: per-episode return, cost,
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


def step_env(env, action):
    """(obs, reward, cost, terminated, truncated, info) from the original (6-tuple steps with the cost) or
    from ours (Gymnasium 5-tuple, cost in ``info``)."""
    out = env.step(action)
    if len(out) == 6:
        return out
    obs, reward, terminated, truncated, info = out
    return obs, reward, info["cost"], terminated, truncated, info


def steps_per_s(env, steps):
    """Speed of ``env`` (either kind) under uniform random actions: ``{"steps_per_s": with the resets that
    ended episodes need, "step_only_steps_per_s": steps alone, "reset_ms": mean time of one reset}``.
    bench.micro.envs times our env with this same function."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(steps, low.shape[0]))
    reset_s, resets = 0.0, 0
    start = time.perf_counter()
    for action in actions:
        _, _, _, terminated, truncated, _ = step_env(env, action)
        if terminated or truncated:
            t = time.perf_counter()
            env.reset()
            reset_s, resets = reset_s + time.perf_counter() - t, resets + 1
    total = time.perf_counter() - start
    return {"steps_per_s": steps / total, "step_only_steps_per_s": steps / (total - reset_s),
            "reset_ms": 1e3 * reset_s / resets if resets else None}


def median_speed(measure, repeats):
    """Key-wise median of ``repeats`` calls of ``measure()`` (a :func:`steps_per_s` result)."""
    runs = [measure() for _ in range(repeats)]
    return {k: None if runs[0][k] is None else statistics.median(r[k] for r in runs) for k in runs[0]}


def run_episode(env, robot, seed, policy, on_step=None):
    """One episode of ``policy`` ("random" or "scripted") from ``env.reset(seed=seed)`` on ``env`` (either
    kind); ``on_step(reward, cost, info)`` is called after every step."""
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
        obs, reward, c, terminated, truncated, info = step_env(env, action)
        if on_step is not None:
            on_step(reward, c, info)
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
        print(json.dumps({env_id: median_speed(lambda: steps_per_s(_make(env_id), args.steps), args.repeats)
                          for env_id in args.ids}))
    else:
        print(json.dumps({env_id: episodes(env_id, args.episodes, args.policy) for env_id in args.ids}))
