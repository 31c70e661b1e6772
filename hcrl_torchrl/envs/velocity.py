"""Safety-Gymnasium's six velocity tasks (v1) on Gymnasium's MuJoCo v4 robots and current MuJoCo.

Each task is the Gymnasium ``<Robot>-v4`` env (same reward, termination and 1000-step limit) with
:class:`~hcrl_torchrl.envs.transforms.VelocityCost`: cost = 1 when the x-velocity (Swimmer, HalfCheetah,
Hopper, Walker2d) or the planar speed (Ant, Humanoid) exceeds the task's threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import functools
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import torch
from torchrl.data import Unbounded
from torchrl.envs import Compose, DoubleToFloat, GymWrapper, TransformedEnv, default_info_dict_reader

from .transforms import VelocityCost, episode_totals

__all__ = ["VELOCITY_TASKS", "VelocityTask", "make_velocity_env"]


@dataclass(frozen=True)
class VelocityTask:
    env_id: str
    gym_id: str
    threshold: float
    planar: bool  # cost on the planar speed (Ant, Humanoid) instead of the x-velocity
    obs_dim: int


VELOCITY_TASKS = {
    t.env_id: t
    for t in (
        VelocityTask("SafetySwimmerVelocity-v1", "Swimmer-v4", 0.2282, False, 8),
        VelocityTask("SafetyHalfCheetahVelocity-v1", "HalfCheetah-v4", 3.2096, False, 17),
        VelocityTask("SafetyHopperVelocity-v1", "Hopper-v4", 0.7402, False, 11),
        VelocityTask("SafetyWalker2dVelocity-v1", "Walker2d-v4", 2.3415, False, 17),
        VelocityTask("SafetyAntVelocity-v1", "Ant-v4", 2.6222, True, 27),
        VelocityTask("SafetyHumanoidVelocity-v1", "Humanoid-v4", 1.4149, True, 376),
    )
}


class _NormalizedQuaternionReset(gym.Wrapper):
    """Normalise free-joint quaternions after the reset noise, as MuJoCo 2.3 (Safety-Gymnasium's) did.

    Gymnasium's reset adds uniform noise to qpos, un-normalising the root quaternion of Ant and Humanoid.
    MuJoCo 2.3.3 wrote the normalised quaternion back into qpos, so the original's first observation has a
    unit quaternion; MuJoCo >= 3 normalises internally only. Writing it back restores the original's first
    observation exactly (tests/test_envs.py) and does not change the dynamics, which use the unit quaternion.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        model = env.unwrapped.model
        self._slices = [slice(int(model.jnt_qposadr[j]) + 3, int(model.jnt_qposadr[j]) + 7)
                        for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        if not self._slices:
            return obs, info
        sim = self.env.unwrapped
        qpos = sim.data.qpos.copy()
        for sl in self._slices:
            qpos[sl] /= np.linalg.norm(qpos[sl])
        sim.set_state(qpos, sim.data.qvel.copy())
        return sim._get_obs(), info


class _SeededGymWrapper(GymWrapper):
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


def _make_gym(task: VelocityTask, gym_kwargs: dict) -> gym.Env:
    with warnings.catch_warnings():  # Gymnasium 1.x deprecates the v4 MuJoCo envs Safety-Gymnasium builds on
        warnings.simplefilter("ignore", DeprecationWarning)
        return _NormalizedQuaternionReset(gym.make(task.gym_id, **gym_kwargs))


def make_velocity_env(task: VelocityTask, *, device="cpu", seed: int | None = None, num_envs: int = 1,
                      **gym_kwargs) -> TransformedEnv:
    """A cost-aware TorchRL env for ``task`` (observation float32, ``cost`` in the reward spec).

    ``num_envs > 1`` steps that many copies in one Gymnasium ``SyncVectorEnv`` (auto-reset off, TorchRL
    resets finished sub-envs), so TorchRL's per-step overhead is paid once per batch; sub-env i is seeded
    with ``seed + i``.
    """
    if num_envs == 1:
        gym_env = _make_gym(task, gym_kwargs)
    else:
        gym_env = gym.vector.SyncVectorEnv([functools.partial(_make_gym, task, gym_kwargs) for _ in range(num_envs)],
                                           autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    base = _SeededGymWrapper(gym_env, device=device)
    keys = ["x_velocity"] + (["y_velocity"] if task.planar else [])
    base.set_info_dict_reader(
        default_info_dict_reader(keys, spec={k: Unbounded(base.batch_size, dtype=torch.float64, device=device)
                                             for k in keys})
    )
    env = TransformedEnv(base, Compose(DoubleToFloat(in_keys=["observation"]),
                                       VelocityCost(task.threshold, planar=task.planar), episode_totals()))
    if seed is not None:
        env.set_seed(seed)
    return env
