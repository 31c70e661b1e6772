"""The four Goal level 1 tasks by their Safety-Gymnasium ids, as cost-aware TorchRL envs."""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from .torchrl_env import NavigationEnv

__all__ = ["NAVIGATION_TASKS", "NavigationTask", "make_navigation_env"]


@dataclass(frozen=True)
class NavigationTask:
    env_id: str
    robot: str
    obs_dim: int
    act_dim: int


NAVIGATION_TASKS = {
    t.env_id: t
    for t in (
        NavigationTask("SafetyPointGoal1-v0", "Point", 60, 2),
        NavigationTask("SafetyCarGoal1-v0", "Car", 72, 2),
        NavigationTask("SafetyDoggoGoal1-v0", "Doggo", 104, 12),
        NavigationTask("SafetyAntGoal1-v0", "Ant", 88, 8),
    )
}


GYM_NAMESPACE = "hcrl_torchrl"
for _task in NAVIGATION_TASKS.values():  # gym.make("hcrl_torchrl/SafetyPointGoal1-v0") for Gymnasium pipelines
    if f"{GYM_NAMESPACE}/{_task.env_id}" not in gym.registry:
        gym.register(f"{GYM_NAMESPACE}/{_task.env_id}", entry_point="hcrl_torchrl.envs.navigation.goal:GoalEnv",
                     kwargs={"robot": _task.robot}, max_episode_steps=1000)


def make_navigation_env(task: NavigationTask, *, device="cpu", seed: int | None = None, num_envs: int = 1,
                        **env_kwargs) -> NavigationEnv:
    """A cost-aware TorchRL env for ``task``: a :class:`~.torchrl_env.NavigationEnv` (``num_envs`` worlds in one
    env, batch ``[num_envs]`` when > 1, world i seeded ``seed + i``), episode totals included. ``env_kwargs``
    go to every :class:`~.goal.GoalEnv` (e.g. ``render_mode="rgb_array"``, ``camera="track"``)."""
    env = NavigationEnv(task.robot, num_envs=num_envs, device=device, **env_kwargs)
    if seed is not None:
        env.set_seed(seed)
    return env
