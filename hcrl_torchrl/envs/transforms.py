"""Cost-aware TorchRL transforms: the velocity cost, a second cost component (actuation energy), cost
normalisation and episode totals."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, RewardSum, Transform

from ..validation import check_number

__all__ = ["ActionEnergyCost", "CostToReward", "VelocityCost", "episode_totals"]

COST_KEY = "cost"


def _add_cost_to_reward_spec(reward_spec: Composite, key, dtype=torch.float32) -> Composite:
    shape = (*reward_spec.shape, 1)
    reward_spec[key] = Unbounded(shape=shape, dtype=dtype, device=reward_spec.device)
    return reward_spec


class VelocityCost(Transform):
    """cost = 1 when the velocity exceeds ``threshold`` (Safety-Gymnasium's velocity tasks, v1).

    Reads ``x_velocity`` (and ``y_velocity`` for ``planar=True``, where the speed is the planar norm) from
    the step's tensordict, as written by the env's info-dict reader, and writes ``cost`` (float32,
    shape [..., 1]) next to the reward, declared in the reward spec so that RewardSum and GAE treat it
    like a reward.
    """

    def __init__(self, threshold: float, *, planar: bool = False, x_key="x_velocity", y_key="y_velocity",
                 out_key=COST_KEY) -> None:
        check_number("threshold", threshold, low=0.0, low_open=True, type_error=ValueError)
        super().__init__(in_keys=[x_key] + ([y_key] if planar else []), out_keys=[out_key])
        self.threshold = float(threshold)
        self.planar = planar

    def cost_from_info(self, info: dict) -> float:
        """The same rule on one step's info dict (floats), for envs that compute the cost themselves."""
        vx = float(info[self.in_keys[0]])
        speed = math.hypot(vx, float(info[self.in_keys[1]])) if self.planar else vx
        return float(speed > self.threshold)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        vx = next_tensordict.get(self.in_keys[0])
        speed = torch.hypot(vx, next_tensordict.get(self.in_keys[1])) if self.planar else vx
        cost = (speed > self.threshold).to(torch.float32)
        next_tensordict.set(self.out_keys[0], cost.reshape(*next_tensordict.batch_size, 1))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        return _add_cost_to_reward_spec(reward_spec, self.out_keys[0])

    def extra_repr(self) -> str:
        return f"threshold={self.threshold}, planar={self.planar}"


class CostToReward(Transform):
    """Move a cost the env reports as an observation (TorchRL's SafetyGymnasiumEnv: float64, shape [...])
    into the reward spec as float32 [..., 1], the convention of every hcrl_torchrl env."""

    def __init__(self, in_key=COST_KEY, out_key=COST_KEY) -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        cost = next_tensordict.pop(self.in_keys[0])
        next_tensordict.set(self.out_keys[0], cost.to(torch.float32).reshape(*next_tensordict.batch_size, 1))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        tensordict_reset.pop(self.in_keys[0], None)
        return tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.in_keys[0] in observation_spec.keys(True):
            del observation_spec[self.in_keys[0]]
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        return _add_cost_to_reward_spec(reward_spec, self.out_keys[0])


class ActionEnergyCost(Transform):
    """Appends a cost component to the env's: the step's actuation energy ``scale * sum(action ** 2)``, so that
    ``cost`` becomes ``[..., K + 1]`` (K the env's components, 1 for every hcrl_torchrl task) and the running
    ``episode_cost`` does too (its new column summed here, 0 after a reset, like the env's own). Both specs say
    the new shape, so the losses, the multipliers (shape ``(K + 1,)``) and GAE take one constraint per column;
    ``finished_episode_costs`` reads each episode's total per component.

    Example:
        >>> from hcrl_torchrl.envs import make_env
        >>> env = make_env("SafetyHopperVelocity-v1", seed=0).append_transform(ActionEnergyCost(scale=0.5))
        >>> env.reward_spec["cost"].shape, env.rollout(3)["next", "episode_cost"].shape
        (torch.Size([2]), torch.Size([3, 2]))
    """

    def __init__(self, scale: float = 1.0, *, action_key="action", cost_key=COST_KEY,
                 episode_cost_key="episode_cost") -> None:
        self.scale = check_number("scale", scale, low=0.0, low_open=True, type_error=ValueError)
        super().__init__(in_keys=[action_key], out_keys=[cost_key, episode_cost_key])

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        cost_key, total_key = self.out_keys
        energy = tensordict.get(self.in_keys[0]).pow(2).sum(-1, keepdim=True).mul(self.scale).to(torch.float32)
        cost = next_tensordict.get(cost_key)
        next_tensordict.set(cost_key, torch.cat([cost, energy.reshape(*cost.shape[:-1], 1)], -1))
        total = next_tensordict.get(total_key, None)
        if total is not None:  # the env's own running totals, then this column's (0 from a reset)
            before = tensordict.get(total_key, None)
            extra = energy.reshape(*total.shape[:-1], 1)
            if before is not None and before.shape[-1] == total.shape[-1] + 1:
                extra = extra + before[..., -1:]
            next_tensordict.set(total_key, torch.cat([total, extra], -1))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        total = tensordict_reset.get(self.out_keys[1], None)
        if total is not None:  # a fresh episode's totals: 0 for the new column too
            tensordict_reset.set(self.out_keys[1], torch.cat([total, torch.zeros_like(total[..., -1:])], -1))
        return tensordict_reset

    def _widened(self, spec):
        return Unbounded(shape=(*spec.shape[:-1], spec.shape[-1] + 1), dtype=spec.dtype, device=spec.device)

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        reward_spec[self.out_keys[0]] = self._widened(reward_spec[self.out_keys[0]])
        return reward_spec

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.out_keys[1] in observation_spec.keys(True):
            observation_spec[self.out_keys[1]] = self._widened(observation_spec[self.out_keys[1]])
        return observation_spec

    def extra_repr(self) -> str:
        return f"scale={self.scale}"


def episode_totals(reward_key="reward", cost_key=COST_KEY) -> Compose:
    """RewardSum transforms writing ``episode_reward`` and ``episode_cost``."""
    return Compose(RewardSum(in_keys=[reward_key, cost_key], out_keys=["episode_reward", "episode_cost"]))
