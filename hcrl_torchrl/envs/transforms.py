"""Cost-aware TorchRL transforms: the velocity cost, cost normalisation and episode totals."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Compose, RewardSum, Transform

from ..validation import check_number

__all__ = ["CostToReward", "VelocityCost", "episode_totals"]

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


def episode_totals(reward_key="reward", cost_key=COST_KEY) -> Compose:
    """RewardSum transforms writing ``episode_reward`` and ``episode_cost``."""
    return Compose(RewardSum(in_keys=[reward_key, cost_key], out_keys=["episode_reward", "episode_cost"]))
