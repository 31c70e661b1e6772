"""``NavigationEnv``: the Goal level 1 tasks as TorchRL envs (:class:`~hcrl_torchrl.envs.worlds.BatchedGymnasiumEnv`
over :class:`~.goal.GoalEnv` worlds)."""

from __future__ import annotations

import functools

from ..worlds import BatchedGymnasiumEnv
from .goal import GoalEnv

__all__ = ["NavigationEnv"]


def _info_cost(info: dict) -> float:
    return info["cost"]


class NavigationEnv(BatchedGymnasiumEnv):
    """``num_envs`` worlds of ``GoalEnv(robot, **env_kwargs)``, cost from the step's ``info["cost"]``.
    See :class:`BatchedGymnasiumEnv` for keys, seeding and resets."""

    def __init__(self, robot: str, *, num_envs: int = 1, device="cpu", **env_kwargs) -> None:
        super().__init__(functools.partial(GoalEnv, robot, **env_kwargs), cost=_info_cost, num_envs=num_envs,
                         device=device)
        self.robot = self.worlds[0].robot.name
