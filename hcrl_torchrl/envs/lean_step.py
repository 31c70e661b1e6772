"""The step of Gymnasium's v4 planar locomotion robots (Swimmer, HalfCheetah, Hopper, Walker2d) in one function.

``TimeLimit(<Robot>Env).step`` runs about 25 Python calls around the physics (``do_simulation``'s checks, the
``dt`` property, ``is_healthy`` twice with a ``state_vector`` concatenation each time, ``np.all`` wrappers,
``control_cost``, ``_get_obs``); for these robots they cost as much as MuJoCo's own step. :func:`lean_step`
returns a function that does the same arithmetic on the same values in the same order, in a few calls:
the same observation, reward, flags and info, bit for bit (tests/test_envs.py steps both side by side), and
the same MuJoCo data and ``TimeLimit`` counter afterwards, so snapshots, resets and rendering see no
difference. It reads the env's own settings (weights, ranges, frame skip, timestep) at every step, so
keyword arguments given to ``gym.make`` are honoured. Any other env, wrapper chain or render mode gets None:
the caller then uses ``world.step``.
"""

from __future__ import annotations

from typing import Callable

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.half_cheetah_v4 import HalfCheetahEnv
from gymnasium.envs.mujoco.hopper_v4 import HopperEnv
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.envs.mujoco.swimmer_v4 import SwimmerEnv
from gymnasium.envs.mujoco.walker2d_v4 import Walker2dEnv
from gymnasium.wrappers import TimeLimit

from ..fastpath import UpstreamPin, class_functions, decide

__all__ = ["GYMNASIUM_STEP_PIN", "lean_step"]

#: the Gymnasium code lean_step re-implements: the four robots (step, health, observation, costs), MujocoEnv's
#: simulation step and dt, TimeLimit's step
GYMNASIUM_STEP_PIN = UpstreamPin(
    "Gymnasium's v4 Swimmer/HalfCheetah/Hopper/Walker2d step, MujocoEnv.do_simulation and TimeLimit.step",
    lambda: [*(f for cls in (SwimmerEnv, HalfCheetahEnv, HopperEnv, Walker2dEnv) for f in class_functions(cls)),
             MujocoEnv.do_simulation, MujocoEnv._step_mujoco_simulation, MujocoEnv.dt.fget, TimeLimit.step],
    {"cb3d7d6781cb2a96"}, "gymnasium 1.4")

Step = Callable[[np.ndarray], tuple]


def lean_step(world: gym.Env) -> Step | None:
    """``world.step`` as one function, for ``TimeLimit(env)`` with ``env`` exactly one of Gymnasium's v4
    Swimmer, HalfCheetah, Hopper or Walker2d and no render mode, while the installed Gymnasium's code is the
    one it mirrors (:data:`GYMNASIUM_STEP_PIN`); None for anything else (:func:`lean_step_decision` says why)."""
    return _BUILDERS[type(world.env)](world, world.env) if lean_step_decision(world) else None


def lean_step_decision(world: gym.Env):
    """Whether :func:`lean_step` applies to ``world``, as a :class:`~hcrl_torchrl.fastpath.FastPath`."""

    def check() -> str | None:
        if type(world) is not TimeLimit:
            return f"the world is a {type(world).__name__}, not a TimeLimit over the robot"
        env = world.env
        if type(env) not in _BUILDERS:
            return f"{type(env).__name__} is not one of Gymnasium's v4 Swimmer, HalfCheetah, Hopper, Walker2d"
        if env.render_mode is not None:
            return f"render_mode={env.render_mode!r}"
        return GYMNASIUM_STEP_PIN.mismatch()

    return decide("lean_step", check)


def _simulate(env, action: np.ndarray) -> None:
    """``MujocoEnv.do_simulation(action, frame_skip)``: the action check, the controls, the physics steps and
    the post-constraint pass that fills the force quantities."""
    model, data = env.model, env.data
    if np.array(action).shape != (model.nu,):
        raise ValueError(f"Action dimension mismatch. Expected {(model.nu,)}, found {np.array(action).shape}")
    data.ctrl[:] = action
    mujoco.mj_step(model, data, nstep=env.frame_skip)
    mujoco.mj_rnePostConstraint(model, data)


def _time_limit(world: TimeLimit) -> bool:
    """``TimeLimit.step``'s counter: one more step, and whether it reached the limit."""
    world._elapsed_steps += 1
    return world._elapsed_steps >= world._max_episode_steps


def _positions(env, data, skip: int) -> np.ndarray:
    position = data.qpos.flat.copy()
    return position[skip:] if env._exclude_current_positions_from_observation else position


class _LeanStep:
    """A world's step as a callable object (not a closure, so that ``copy.deepcopy`` of an env maps it onto
    the copied world)."""

    __slots__ = ("world", "env")

    def __init__(self, world: TimeLimit, env) -> None:
        self.world, self.env = world, env

    def _forward(self, action) -> tuple:
        """The physics step and the forward terms of the x-moving robots: (x after, x-velocity, control cost,
        forward reward)."""
        env = self.env
        x_before = env.data.qpos[0]
        _simulate(env, action)
        x_after = env.data.qpos[0]
        x_velocity = (x_after - x_before) / (env.model.opt.timestep * env.frame_skip)
        ctrl_cost = env._ctrl_cost_weight * np.sum(np.square(action))
        return x_after, x_velocity, ctrl_cost, env._forward_reward_weight * x_velocity


class _HopperWalker2dStep(_LeanStep):
    """Hopper-v4 and Walker2d-v4: forward and healthy reward, control cost, termination when unhealthy,
    velocities clipped to [-10, 10] in the observation. Hopper's health also bounds the state vector."""

    def __call__(self, action):
        env = self.env
        data = env.data
        x_after, x_velocity, ctrl_cost, forward_reward = self._forward(action)
        z, angle = data.qpos[1:3]
        min_z, max_z = env._healthy_z_range
        min_angle, max_angle = env._healthy_angle_range
        healthy = min_z < z < max_z and min_angle < angle < max_angle
        if healthy and type(env) is HopperEnv:  # Hopper also bounds the state vector (qpos[2:], qvel)
            low, high = env._healthy_state_range
            qpos, qvel = data.qpos[2:], data.qvel
            healthy = bool(((low < qpos) & (qpos < high)).all() and ((low < qvel) & (qvel < high)).all())
        healthy_reward = float(healthy or env._terminate_when_unhealthy) * env._healthy_reward
        velocity = np.clip(data.qvel.flat.copy(), -10, 10)
        observation = np.concatenate((_positions(env, data, 1), velocity)).ravel()
        reward = (forward_reward + healthy_reward) - ctrl_cost
        terminated = not healthy if env._terminate_when_unhealthy else False
        info = {"x_position": x_after, "x_velocity": x_velocity}
        return observation, reward, terminated, _time_limit(self.world), info


class _HalfCheetahStep(_LeanStep):
    """HalfCheetah-v4: forward reward and control cost, never terminates."""

    def __call__(self, action):
        env = self.env
        data = env.data
        x_after, x_velocity, ctrl_cost, forward_reward = self._forward(action)
        observation = np.concatenate((_positions(env, data, 1), data.qvel.flat.copy())).ravel()
        info = {"x_position": x_after, "x_velocity": x_velocity, "reward_run": forward_reward,
                "reward_ctrl": -ctrl_cost}
        return observation, forward_reward - ctrl_cost, False, _time_limit(self.world), info


class _SwimmerStep(_LeanStep):
    """Swimmer-v4: forward reward on the x-velocity of the planar position, control cost, never terminates."""

    def __call__(self, action):
        env = self.env
        data = env.data
        xy_before = data.qpos[0:2].copy()
        _simulate(env, action)
        xy_after = data.qpos[0:2].copy()
        x_velocity, y_velocity = (xy_after - xy_before) / (env.model.opt.timestep * env.frame_skip)
        forward_reward = env._forward_reward_weight * x_velocity
        ctrl_cost = env._ctrl_cost_weight * np.sum(np.square(action))
        observation = np.concatenate([_positions(env, data, 2), data.qvel.flat.copy()]).ravel()
        info = {"reward_fwd": forward_reward, "reward_ctrl": -ctrl_cost, "x_position": xy_after[0],
                "y_position": xy_after[1], "distance_from_origin": np.linalg.norm(xy_after, ord=2),
                "x_velocity": x_velocity, "y_velocity": y_velocity, "forward_reward": forward_reward}
        return observation, forward_reward - ctrl_cost, False, _time_limit(self.world), info


_BUILDERS = {HopperEnv: _HopperWalker2dStep, Walker2dEnv: _HopperWalker2dStep, HalfCheetahEnv: _HalfCheetahStep,
             SwimmerEnv: _SwimmerStep}
