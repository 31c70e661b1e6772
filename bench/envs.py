"""Steps/s of the cost-aware TorchRL velocity tasks against the raw Gymnasium step loop of the same robot.

For each task, random actions:

- ``noop``: a TorchRL EnvBase whose step does nothing (TorchRL's fixed per-step cost in ``rollout``);
- ``raw``: ``gym.make("<Robot>-v4")`` stepped in a Python loop (with Gymnasium's default wrappers);
- ``torchrl_gymenv``: TorchRL's plain ``GymEnv`` of the same robot, no cost, no transforms: the floor that
  any GymEnv-based task pays;
- ``single``: ``make_env(id)`` (GymEnv + info reader + DoubleToFloat + VelocityCost + RewardSum), via
  ``env.rollout``;
- ``vector``: ``make_env(id, num_envs=N)`` (one TorchRL env over a Gymnasium SyncVectorEnv), steps/s
  counted over all N envs; and ``parallel``: ``vectorize="parallel"`` with 2 worker processes (the cores of
  the machine).

    python bench/envs.py [--steps 2000] [--num-envs 16] [--ids SafetyHopperVelocity-v1 ...]

The last line is a JSON object keyed by env id.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import gymnasium as gym
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, GymEnv

from hcrl_torchrl.envs import VELOCITY_TASKS, make_env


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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--ids", nargs="*", default=sorted(VELOCITY_TASKS))
    args = parser.parse_args()
    torch.set_num_threads(1)
    noop_us = 1e6 / rollout_steps_per_s(NoOpEnv(), args.steps)
    print(f"no-op TorchRL EnvBase: {noop_us:.0f} us per rollout step (TorchRL's fixed per-step cost)", flush=True)
    results = {"noop_envbase_us_per_step": round(noop_us, 1)}
    for env_id in args.ids:
        task = VELOCITY_TASKS[env_id]
        raw = raw_steps_per_s(task.gym_id, args.steps)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plain = rollout_steps_per_s(GymEnv(task.gym_id), args.steps)
        single = rollout_steps_per_s(make_env(env_id, seed=0), args.steps)
        n = args.num_envs
        vector = rollout_steps_per_s(make_env(env_id, seed=0, num_envs=n), max(1, args.steps // n) * 4)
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
