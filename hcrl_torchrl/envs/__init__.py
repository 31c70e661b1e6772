"""Cost-aware TorchRL environments: Safety-Gymnasium's tasks on current Gymnasium / MuJoCo."""

from .navigation import NAVIGATION_TASKS, GoalEnv, NavigationTask, make_navigation_env
from .registry import available_envs, make_env, register_env, resolve_device
from .safety_gymnasium import safety_gymnasium_available, wrap_safety_gymnasium
from .transforms import ActionEnergyCost, CostToReward, VelocityCost, episode_totals
from .velocity import VELOCITY_TASKS, VelocityTask, make_velocity_env
from .worlds import BatchedGymnasiumEnv, WorldsEnv

__all__ = [
    "ActionEnergyCost",
    "CostToReward",
    "GoalEnv",
    "NAVIGATION_TASKS",
    "NavigationTask",
    "VELOCITY_TASKS",
    "VelocityCost",
    "VelocityTask",
    "BatchedGymnasiumEnv",
    "WorldsEnv",
    "available_envs",
    "episode_totals",
    "make_env",
    "make_navigation_env",
    "make_velocity_env",
    "register_env",
    "resolve_device",
    "safety_gymnasium_available",
    "wrap_safety_gymnasium",
]
