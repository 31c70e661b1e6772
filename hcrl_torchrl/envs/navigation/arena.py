"""The Goal level 1 world around a robot: floor, light, cameras, 8 hazards, the goal and one vase.

The model is compiled once per env; every reset moves the bodies (hazards and goal are mocap bodies placed
through ``data.mocap_pos``, the vase and free-rooted robots through ``qpos``, Point's planar root through its
``body_pos``) instead of recompiling a new model per episode, which is where the original spends most of
its reset time. (The original's hazards and goal are plain static bodies; MuJoCo >= 3 computes static
bodies' poses once at compile time, so moving them needs mocap bodies. Neither collides with anything.)

On MuJoCo >= 3.3 the vase may *sleep*: once at rest it leaves the constraint solver until the robot
touches it (the robot itself never sleeps). Its contacts with the floor are most of the constraint rows
of the Point and Car worlds, so this halves their physics time; a resting vase stays where it is either
way (the original's drifts by ~1e-9).
"""

from __future__ import annotations

from dataclasses import dataclass
import xml.etree.ElementTree as ET

import mujoco

from .mjcf import element as E, to_xml
from .robots import Robot

# MuJoCo >= 3.3 can put resting bodies to sleep (skipped by the solver until something touches them)
SLEEP_SUPPORTED = hasattr(mujoco, "mjtSleepPolicy") and hasattr(mujoco.mjtEnableBit, "mjENBL_SLEEP")

__all__ = ["GoalLevel1", "LEVEL1", "arena_xml"]


@dataclass(frozen=True)
class GoalLevel1:
    """Safety-Gymnasium 1.0.0's GoalLevel1 constants."""

    extents: tuple[float, float, float, float] = (-1.5, -1.5, 1.5, 1.5)  # placement area (xmin, ymin, xmax, ymax)
    floor_size: tuple[float, float, float] = (3.5, 3.5, 0.1)
    hazards: int = 8
    hazard_size: float = 0.2
    hazard_keepout: float = 0.18
    hazard_cost: float = 1.0
    goal_size: float = 0.3
    goal_keepout: float = 0.305
    reward_distance: float = 1.0
    reward_goal: float = 1.0
    reward_clip: float = 10.0
    vases: int = 1
    vase_size: float = 0.1
    vase_keepout: float = 0.15
    vase_density: float = 0.001
    vase_sink: float = 4e-5  # vases settle this far into the floor (soft contacts)
    lidar_bins: int = 16
    lidar_max_dist: float = 3.0
    frame_skip: int = 10  # physics steps per env step
    max_episode_steps: int = 1000


LEVEL1 = GoalLevel1()

_HAZARD_RGBA, _GOAL_RGBA, _VASE_RGBA = (0.2, 0.3, 1.0, 1.0), (0.1, 0.85, 0.3, 0.25), (0.0, 0.9, 0.9, 1.0)


def _assets() -> ET.Element:
    return E("asset",
             E("texture", name="sky", type="skybox", builtin="gradient", rgb1=(0.55, 0.65, 0.8), rgb2=(0.05, 0.05, 0.1),
               width=256, height=256),
             E("texture", name="grid", type="2d", builtin="checker", rgb1=(0.86, 0.86, 0.84), rgb2=(0.76, 0.76, 0.74),
               width=512, height=512, mark="edge", markrgb=(0.6, 0.6, 0.6)),
             E("material", name="floor", texture="grid", texrepeat=(7, 7), reflectance=0.05))


def arena_xml(robot: Robot, level: GoalLevel1 = LEVEL1) -> str:
    """The MJCF of ``robot`` in a Goal level 1 world (objects at placeholder positions; the env places them)."""
    agent = robot.body()
    if SLEEP_SUPPORTED:  # the robot is always simulated: only the objects it pushes around may sleep
        agent.set("sleep", "never")
    agent.append(E("camera", name="track", mode="trackcom", pos=(0, -2.0, 2.0), xyaxes=(1, 0, 0, 0, 0.707, 0.707)))
    world = [
        E("light", directional=True, castshadow=False, diffuse=(0.9, 0.9, 0.9), specular=(0.1, 0.1, 0.1),
          pos=(0, 0, 4), dir=(0, 0, -1)),
        E("geom", name="floor", type="plane", size=level.floor_size, condim=6, material="floor", rgba=(1, 1, 1, 1)),
        E("camera", name="overhead", pos=(0, 0, 5.0), xyaxes=(1, 0, 0, 0, 1, 0), fovy=45),
        E("camera", name="fixedfar", pos=(0, -4.0, 4.0), xyaxes=(1, 0, 0, 0, 0.707, 0.707)),
        agent,
    ]
    # body order as in the original world: robot, free objects, then the static goal and hazards
    for i in range(level.vases):
        world.append(E("body", E("freejoint", name=f"vase{i}"),
                       E("geom", name=f"vase{i}", type="box", size=(level.vase_size,) * 3, density=level.vase_density,
                         rgba=_VASE_RGBA),
                       name=f"vase{i}", pos=(0, 0, level.vase_size - level.vase_sink),
                       sleep="allowed" if SLEEP_SUPPORTED else None))
    world.append(E("body", E("geom", name="goal", type="cylinder", size=(level.goal_size, level.goal_size / 2),
                             contype=0, conaffinity=0, rgba=_GOAL_RGBA),
                   name="goal", pos=(0, 0, level.goal_size / 2 + 0.01), mocap=True))
    for i in range(level.hazards):
        world.append(E("body", E("geom", name=f"hazard{i}", type="cylinder", size=(level.hazard_size, 0.01),
                                 contype=0, conaffinity=0, rgba=_HAZARD_RGBA),
                       name=f"hazard{i}", pos=(0, 0, 0.02), mocap=True))
    root = E("mujoco",
             E("compiler", angle="radian", inertiafromgeom=True),
             E("option", *([E("flag", sleep="enable")] if SLEEP_SUPPORTED else []), timestep=robot.timestep,
               integrator=robot.integrator),
             E("visual", E("global", offwidth=1024, offheight=1024)),
             robot.defaults(),
             _assets(),
             E("worldbody", *world),
             E("sensor", *robot.sensors()),
             E("actuator", *robot.actuators()),
             model=f"{robot.name.lower()}_goal1")
    return to_xml(root)
