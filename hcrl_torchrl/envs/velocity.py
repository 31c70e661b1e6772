"""Safety-Gymnasium's six velocity tasks (v1) on Gymnasium's MuJoCo v4 robots and current MuJoCo.

Each task is the Gymnasium ``<Robot>-v4`` env (same reward, termination and 1000-step limit) with
:class:`~hcrl_torchrl.envs.transforms.VelocityCost`: cost = 1 when the x-velocity (Swimmer, HalfCheetah,
Hopper, Walker2d) or the planar speed (Ant, Humanoid) exceeds the task's threshold.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import gymnasium as gym
from gymnasium.wrappers import TimeLimit
import mujoco
import numpy as np

from .lean_step import lean_step
from .transforms import VelocityCost
from .worlds import BatchedGymnasiumEnv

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


def _free_joint_slices(model: mujoco.MjModel) -> list[slice]:
    """The qpos slices of the model's free-joint quaternions."""
    return [slice(int(model.jnt_qposadr[j]) + 3, int(model.jnt_qposadr[j]) + 7)
            for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]


class _NormalizedQuaternionReset(gym.Wrapper):
    """Normalise free-joint quaternions after the reset noise, as MuJoCo 2.3 (Safety-Gymnasium's) did.

    Gymnasium's reset adds uniform noise to qpos, un-normalising the root quaternion of Ant and Humanoid.
    MuJoCo 2.3.3 wrote the normalised quaternion back into qpos, so the original's first observation has a
    unit quaternion; MuJoCo >= 3 normalises internally only. Writing it back restores the original's first
    observation exactly (tests/test_envs.py) and does not change the dynamics, which use the unit quaternion.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._slices = _free_joint_slices(env.unwrapped.model)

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


def _make_gym(task: VelocityTask, gym_kwargs: dict) -> gym.Env:
    """The Gymnasium env with only the wrappers that change what it computes: its TimeLimit, and the
    quaternion normalisation for robots with a free joint. ``gym.make``'s OrderEnforcing and
    PassiveEnvChecker only check calls (BatchedGymnasiumEnv resets before stepping and hands over checked arrays); with a
    pass-through wrapper they were three Python layers on every step."""
    with warnings.catch_warnings():  # Gymnasium 1.x deprecates the v4 MuJoCo envs Safety-Gymnasium builds on
        warnings.simplefilter("ignore", DeprecationWarning)
        made = gym.make(task.gym_id, **gym_kwargs)
    env = TimeLimit(made.unwrapped, max_episode_steps=made.spec.max_episode_steps)
    return _NormalizedQuaternionReset(env) if _free_joint_slices(env.unwrapped.model) else env


def make_velocity_env(task: VelocityTask, *, device="cpu", seed: int | None = None, num_envs: int = 1,
                      **gym_kwargs) -> BatchedGymnasiumEnv:
    """A cost-aware TorchRL env for ``task``: a :class:`~hcrl_torchrl.envs.worlds.BatchedGymnasiumEnv` over
    ``num_envs`` copies of the Gymnasium env (batch ``[num_envs]`` when > 1, copy i seeded ``seed + i``),
    observation float32, ``cost`` from :class:`VelocityCost`'s rule in the reward spec, the velocities that
    define it (``x_velocity``, and ``y_velocity`` for the planar tasks) as observation entries, and episode
    totals. Swimmer, HalfCheetah, Hopper and Walker2d step through
    :func:`~hcrl_torchrl.envs.lean_step.lean_step` (Gymnasium's step, bit for bit, without its per-call layers)."""
    rule = VelocityCost(task.threshold, planar=task.planar)
    env = BatchedGymnasiumEnv(functools.partial(_make_gym, task, gym_kwargs), cost=rule.cost_from_info,
                    info_keys=rule.in_keys, num_envs=num_envs, device=device, lean_step=lean_step)
    if seed is not None:
        env.set_seed(seed)
    return env
