"""Steps/s of the cost-aware TorchRL tasks: velocity tasks against the raw Gymnasium loop of the same robot,
navigation tasks against the original Safety-Gymnasium.

For each velocity task, random actions:

- ``noop``: a TorchRL EnvBase whose step does nothing (TorchRL's fixed per-step cost in ``rollout``);
- ``raw``: ``gym.make("<Robot>-v4")`` stepped in a Python loop (with Gymnasium's default wrappers);
- ``torchrl_gymenv``: TorchRL's plain ``GymEnv`` of the same robot (no cost, no episode totals): TorchRL's own
  way of wrapping the robot, for comparison;
- ``single``: ``make_env(id)``, the native task: a ``WorldsEnv`` that steps the Gymnasium robot itself (only
  its TimeLimit wrapper, and the quaternion normalisation for Ant and Humanoid; ``lean_step`` for Swimmer,
  HalfCheetah, Hopper and Walker2d), computes the cost (``VelocityCost``'s rule) and the episode totals in
  numpy and builds one tensordict per step, via ``env.rollout``;
- ``vector``: ``make_env(id, num_envs=N)`` (one ``WorldsEnv`` of N worlds), steps/s counted over all N
  worlds; and ``parallel``: ``vectorize="parallel"`` with 2 worker processes (the cores of the machine),
  one run.

For each navigation task (Goal level 1), random actions:

- ``gym``: our Gymnasium env (``GoalEnv``) stepped in a Python loop, resets included (and, separately,
  the steps alone and the mean reset time): like for like with
- ``original``: Safety-Gymnasium 1.0.0's env in the same loop (one function, ``steps_per_s`` of
  ``tools/original_navigation.py``, times both), run by that script under the
  Python that has the original (``--original-python``, default ``$HCRL_SAFETY_GYMNASIUM_PYTHON`` or
  ``/tmp/sg310/bin/python``; the recipe is in docs/envs.md); it does not import on our stack;
- ``single``: ``make_env(id)`` (a ``NavigationEnv``, the ``WorldsEnv`` of ``GoalEnv`` worlds) via
  ``env.rollout`` (``steps_per_s``), and ``vector``: ``make_env(id, num_envs=N)``, env-steps/s over all N
  worlds.

    python -m bench.micro.envs [--steps 2000] [--num-envs 16] [--repeats 3] [--ids SafetyHopperVelocity-v1 ...]

Every rate is the median of ``--repeats`` timed runs, a task's variants interleaved
(``bench.common.timing.interleave``, shuffled order each round; this machine's timings scatter by ~30% run to
run); the original's repeats run in its own process. The last line is a JSON object keyed by env id.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import time
import warnings

import gymnasium as gym
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, GymEnv

from bench.common import ROOT, tool
from bench.common.timing import interleave
from hcrl_torchrl.envs import NAVIGATION_TASKS, VELOCITY_TASKS, GoalEnv, make_env

_ORIGINAL_SCRIPT = ROOT / "tools" / "original_navigation.py"
original_navigation = tool("original_navigation")  # the loop that times the original times ours too


class NoOpEnv(EnvBase):
    """An env whose step does nothing but build its output tensordict: TorchRL's own per-step cost."""

    def __init__(self, obs_dim: int = 17, act_dim: int = 6) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.observation_spec = Composite(observation=Unbounded((obs_dim,)))
        self.action_spec = Bounded(-1.0, 1.0, (act_dim,))
        self.reward_spec = Composite(reward=Unbounded((1,)), cost=Unbounded((1,)))
        self._obs, self._zero = torch.zeros(obs_dim), torch.zeros(1)
        self._false = torch.zeros(1, dtype=torch.bool)

    def _reset(self, tensordict=None, **kwargs):
        return TensorDict._new_unsafe({"observation": self._obs.clone(), "done": self._false.clone(),
                                       "terminated": self._false.clone(), "truncated": self._false.clone()},
                                      torch.Size([]))

    def _step(self, tensordict):
        return TensorDict._new_unsafe({"observation": self._obs.clone(), "reward": self._zero.clone(),
                                       "cost": self._zero.clone(), "done": self._false.clone(),
                                       "terminated": self._false.clone(), "truncated": self._false.clone()},
                                      torch.Size([]))

    def _set_seed(self, seed):
        pass


def raw_steps_per_s(gym_id: str, steps: int) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make(gym_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def rollout_steps_per_s(env, steps: int) -> float:
    env.rollout(50, break_when_any_done=False)  # warm-up
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    return steps * env.batch_size.numel() / (time.perf_counter() - start)


def original_speed(python: str | None, env_id: str, steps: int, repeats: int) -> dict | None:
    """The original's speed (``tools/original_navigation.py``'s ``steps_per_s`` result, medians of
    ``repeats``), measured in a subprocess under ``python``; None when it is not available."""
    if not python or not os.path.exists(python):
        return None
    run = subprocess.run([python, str(_ORIGINAL_SCRIPT), "speed", "--steps", str(steps), "--repeats", str(repeats),
                          env_id], capture_output=True, text=True, check=False)
    if run.returncode != 0:
        print(f"original {env_id} failed under {python}: {run.stderr.strip().splitlines()[-1:]}", flush=True)
        return None
    return json.loads(run.stdout.strip().splitlines()[-1])[env_id]


def bench_navigation(env_id: str, args) -> dict:
    task = NAVIGATION_TASKS[env_id]
    slow = task.robot == "Ant"  # the original's Ant falls every ~40 steps and each reset rebuilds its model
    r, n = args.repeats, args.num_envs
    original = original_speed(args.original_python, env_id, args.steps // 8 if slow else args.steps, r)
    single_env, vector_env = make_env(env_id, seed=0), make_env(env_id, seed=0, num_envs=n)
    runs = interleave({"gym": lambda: original_navigation.steps_per_s(GoalEnv(task.robot), args.steps),
                       "single": lambda: rollout_steps_per_s(single_env, args.steps),
                       "vector": lambda: rollout_steps_per_s(vector_env, max(1, args.steps // n) * 4)}, r)
    gym_speed = {k: None if runs["gym"][0][k] is None else statistics.median(s[k] for s in runs["gym"])
                 for k in runs["gym"][0]}  # key-wise, as the original's side
    single, vector = statistics.median(runs["single"]), statistics.median(runs["vector"])
    gym_sps = gym_speed["steps_per_s"]
    out = {"steps_per_s": round(single, 1), "gym_steps_per_s": round(gym_sps, 1),
           "gym_step_only_steps_per_s": round(gym_speed["step_only_steps_per_s"], 1),
           "gym_reset_ms": gym_speed["reset_ms"] and round(gym_speed["reset_ms"], 2),
           f"vector{n}_steps_per_s": round(vector, 1)}
    line = f"{env_id:30s} gym {gym_sps:6.0f}/s  make_env {single:6.0f}/s  vector{n} {vector:6.0f}/s"
    if original is not None:
        orig = original["steps_per_s"]
        step_only = gym_speed["step_only_steps_per_s"] / original["step_only_steps_per_s"]
        out.update({"original_steps_per_s": round(orig, 1),
                    "original_step_only_steps_per_s": round(original["step_only_steps_per_s"], 1),
                    "original_reset_ms": original["reset_ms"] and round(original["reset_ms"], 1),
                    "gym_speedup_vs_original": round(gym_sps / orig, 2),
                    "gym_step_only_speedup_vs_original": round(step_only, 2),
                    "speedup_vs_original": round(single / orig, 2),
                    f"vector{n}_speedup_vs_original": round(vector / orig, 2)})
        line += (f"  original {orig:5.0f}/s  (gym x{gym_sps / orig:.1f}, steps alone x{step_only:.1f}; "
                 f"make_env x{single / orig:.1f}, vector{n} x{vector / orig:.1f}; original reset "
                 f"{original['reset_ms'] or float('nan'):.0f} ms)")
    else:
        line += "  original: not measured (no Python with safety-gymnasium 1.0.0)"
    print(line, flush=True)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ids", nargs="*", default=sorted(VELOCITY_TASKS) + sorted(NAVIGATION_TASKS))
    parser.add_argument("--original-python", default=os.environ.get("HCRL_SAFETY_GYMNASIUM_PYTHON",
                                                                    "/tmp/sg310/bin/python"),
                        help="a Python with safety-gymnasium 1.0.0, for the navigation tasks' original_steps_per_s")
    args = parser.parse_args()
    unknown = [i for i in args.ids if i not in VELOCITY_TASKS and i not in NAVIGATION_TASKS]
    if unknown:
        parser.error(f"unknown ids {unknown}; choose from {sorted(VELOCITY_TASKS) + sorted(NAVIGATION_TASKS)}")
    torch.set_num_threads(1)
    noop = NoOpEnv()
    noop_us = 1e6 / interleave({"noop": lambda: rollout_steps_per_s(noop, args.steps)}, args.repeats).medians()["noop"]
    print(f"no-op TorchRL EnvBase: {noop_us:.0f} us per rollout step (TorchRL's fixed per-step cost)", flush=True)
    results = {"noop_envbase_us_per_step": round(noop_us, 1)}
    for env_id in args.ids:
        if env_id in NAVIGATION_TASKS:
            results[env_id] = bench_navigation(env_id, args)
            continue
        task, n = VELOCITY_TASKS[env_id], args.num_envs
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plain_env = GymEnv(task.gym_id)
        single_env, vector_env = make_env(env_id, seed=0), make_env(env_id, seed=0, num_envs=n)
        rates = interleave({"raw": lambda: raw_steps_per_s(task.gym_id, args.steps),
                            "plain": lambda: rollout_steps_per_s(plain_env, args.steps),
                            "single": lambda: rollout_steps_per_s(single_env, args.steps),
                            "vector": lambda: rollout_steps_per_s(vector_env, max(1, args.steps // n) * 4)},
                           args.repeats).medians()
        raw, plain, single, vector = rates["raw"], rates["plain"], rates["single"], rates["vector"]
        par_env = make_env(env_id, seed=0, num_envs=2, vectorize="parallel")
        try:
            parallel = rollout_steps_per_s(par_env, args.steps // 2)
        finally:
            par_env.close()
        results[env_id] = {
            "steps_per_s": round(single, 1), "raw_steps_per_s": round(raw, 1),
            "ratio_vs_raw": round(single / raw, 3), "torchrl_gymenv_steps_per_s": round(plain, 1),
            "ratio_vs_torchrl_gymenv": round(single / plain, 3),
            f"vector{n}_steps_per_s": round(vector, 1), f"vector{n}_ratio_vs_raw": round(vector / raw, 3),
            "parallel2_steps_per_s": round(parallel, 1),
        }
        print(f"{env_id:30s} raw {raw:7.0f}/s  GymEnv {plain:6.0f}/s  ours {single:6.0f}/s "
              f"(x{single / raw:.2f} raw, x{single / plain:.2f} GymEnv)  vector{n} {vector:6.0f}/s "
              f"(x{vector / raw:.2f} raw)  parallel2 {parallel:6.0f}/s", flush=True)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
