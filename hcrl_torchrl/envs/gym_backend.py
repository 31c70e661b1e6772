"""Gymnasium envs behind TorchRL: seeding of the first reset, batching in one SyncVectorEnv, info readers."""

from __future__ import annotations

from typing import Callable, Sequence

import gymnasium as gym
import torch
from torchrl.data import Unbounded
from torchrl.envs import Compose, GymWrapper, Transform, TransformedEnv, default_info_dict_reader

__all__ = ["SeededGymWrapper", "wrap_gym"]


class SeededGymWrapper(GymWrapper):
    """GymWrapper whose ``set_seed`` seeds the *next* reset (``reset(seed=s)``, as Safety-Gymnasium users do),
    instead of resetting immediately and discarding that first episode start."""

    _pending_seed: int | None = None

    def _set_seed(self, seed: int | None) -> None:
        self._pending_seed = seed
        if seed is not None:
            self._env.action_space.seed(seed)

    def _reset(self, tensordict=None, **kwargs):
        if self._pending_seed is not None and "seed" not in kwargs:
            kwargs["seed"] = self._pending_seed
        self._pending_seed = None
        return super()._reset(tensordict, **kwargs)


def wrap_gym(make: Callable[[], gym.Env], *, info_keys: Sequence[str], transforms: Sequence[Transform],
             device="cpu", seed: int | None = None, num_envs: int = 1) -> TransformedEnv:
    """A TorchRL env over ``make()`` (``num_envs > 1``: one Gymnasium SyncVectorEnv of that many copies,
    auto-reset off so that TorchRL resets finished sub-envs, sub-env i seeded ``seed + i``), reading the
    float64 ``info_keys`` from the step's info dict, then ``transforms``."""
    if num_envs == 1:
        gym_env = make()
    else:
        gym_env = gym.vector.SyncVectorEnv([make] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    base = SeededGymWrapper(gym_env, device=device)
    base.set_info_dict_reader(default_info_dict_reader(
        list(info_keys), spec={k: Unbounded(base.batch_size, dtype=torch.float64, device=device) for k in info_keys}))
    env = TransformedEnv(base, Compose(*transforms))
    if seed is not None:
        env.set_seed(seed)
    return env
