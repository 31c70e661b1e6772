"""Safety-Gymnasium's Goal level 1 navigation tasks (Point, Car, Doggo, Ant), native on MuJoCo >= 3."""

from .arena import LEVEL1, GoalLevel1
from .goal import GoalEnv
from .layout import LayoutSampler, ResamplingError
from .lidar import pseudo_lidar
from .robots import ROBOTS, Robot
from .torchrl_env import NavigationEnv
from .tasks import NAVIGATION_TASKS, NavigationTask, make_navigation_env

__all__ = ["GoalEnv", "GoalLevel1", "LEVEL1", "LayoutSampler", "NAVIGATION_TASKS", "NavigationEnv", "NavigationTask",
           "ROBOTS", "ResamplingError", "Robot", "make_navigation_env", "pseudo_lidar"]
