"""The four navigation robots (Point, Car, Doggo, Ant) as MJCF built in Python.

Each :class:`Robot` carries the physics of Safety-Gymnasium 1.0.0's robot of the same name (geometry,
masses through densities, joints, actuator gains and limits, integrator and timestep, read from its model
files as facts) and the observation layout the original derives from the robot's sensors:

1. the explicitly listed sensors (accelerometer, velocimeter, gyro, magnetometer, then Doggo's touch sensors),
2. hinge-joint velocities, then ball-joint angular velocities,
3. the height of the robot's frame (``agent_pos``'s z) and its frame angular velocity (``agent_qvel``), where present,
4. hinge-joint angles as (sin, cos), then ball-joint quaternions as flattened 3x3 rotation matrices.

A robot's body is named ``agent`` with a site ``agent`` at which the frame sensors sit; the arena
(:mod:`.arena`) adds the world around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable
import xml.etree.ElementTree as ET

import numpy as np

from .mjcf import element as E

__all__ = ["ROBOTS", "Robot", "ObsEntry"]

BASE_SENSORS = ("accelerometer", "velocimeter", "gyro", "magnetometer")
_BLUE, _RED, _TAN = (0.1, 0.2, 0.55, 1.0), (0.72, 0.1, 0.2, 1.0), (0.78, 0.62, 0.42, 1.0)


@dataclass(frozen=True)
class ObsEntry:
    """One observation block: ``sensor`` read ``as_`` "raw" (all of it), "z" (third component), "angle"
    (sin, cos of a joint angle) or "quat" (the 3x3 rotation matrix of a ball-joint quaternion)."""

    sensor: str
    as_: str = "raw"


@dataclass(frozen=True)
class Robot:
    name: str
    timestep: float
    defaults: Callable[[], ET.Element]  # the top-level <default> (applies to the whole world, as in the original)
    body: Callable[[], ET.Element]  # <body name="agent"> at the origin, z at ``z_height``
    sensors: Callable[[], list[ET.Element]]
    actuators: Callable[[], list[ET.Element]]
    z_height: float
    observation: tuple[ObsEntry, ...]
    free: bool = True  # a free root joint (else the planar slide-slide-hinge root of Point)
    integrator: str | None = None
    min_height: float | None = None  # the episode ends when the robot frame drops below this (Ant)
    reset_joints: Callable[[np.random.RandomState], dict[str, float]] | None = None
    keepout: float = 0.4


def _frame_sensors() -> list[ET.Element]:
    return [E(kind, site="agent", name=kind) for kind in BASE_SENSORS]


def _obs(*names: str, as_: str = "raw") -> tuple[ObsEntry, ...]:
    return tuple(ObsEntry(n, as_) for n in names)


# ----------------------------------------------------------------------------------------------- Point
def _point_body() -> ET.Element:
    return E("body",
             E("joint", name="x", type="slide", axis=(1, 0, 0), damping=0.01),
             E("joint", name="y", type="slide", axis=(0, 1, 0), damping=0.01),
             E("joint", name="z", type="hinge", axis=(0, 0, 1), damping=0.005),
             E("geom", name="agent", type="sphere", size=(0.1,), friction=(1, 0.01, 0.01)),
             E("geom", name="pointarrow", type="box", pos=(0.1, 0, 0), size=(0.05, 0.05, 0.05), rgba=_BLUE),
             E("site", name="agent", rgba=(1, 0, 0, 0.1)),
             name="agent", pos=(0, 0, 0.1))


POINT = Robot(
    name="Point", timestep=0.002, z_height=0.1, free=False,
    defaults=lambda: E("default",
                       E("geom", condim=6, density=1, rgba=_RED),
                       E("joint", damping=0.001),
                       E("motor", ctrllimited=True, ctrlrange=(-1, 1), forcelimited=True, forcerange=(-0.05, 0.05)),
                       E("velocity", ctrllimited=True, ctrlrange=(-1, 1), forcelimited=True,
                         forcerange=(-0.05, 0.05)),
                       E("site", size=(0.032,), type="sphere")),
    body=_point_body,
    sensors=_frame_sensors,
    # forward force along the robot's heading (its site frame), and a velocity servo on the heading joint
    actuators=lambda: [E("motor", name="x", site="agent", gear=(0.3, 0, 0, 0, 0, 0)),
                       E("velocity", name="z", jointinparent="z", gear=(0.3,))],
    observation=_obs(*BASE_SENSORS),
)


# ------------------------------------------------------------------------------------------------- Car
def _car_body() -> ET.Element:
    trim = [("back_bumper", (0, 0.15, 0), (0.1, 0.01, 0.05)),  # (name, position, half-sizes)
            ("back_connector", (0, 0.125, 0), (0.01, 0.025, 0.03)),
            ("front_bumper", (0, -0.165, 0), (0.05, 0.01, 0.05)),
            ("front_connector", (0, -0.13, 0.04), (0.05, 0.03, 0.01))]
    wheels = [E("body", E("joint", name=side, type="hinge", axis=(1, 0, 0)),
                E("geom", name=side, type="cylinder", fromto=(inner, 0, 0, outer, 0, 0)),
                name=side, pos=(x, 0.1, -0.05)) for side, x, inner, outer in (("left", -0.1, -0.055, -0.005),
                                                                           ("right", 0.1, 0.005, 0.055))]
    caster = E("body", E("joint", name="rear", type="ball"), E("geom", name="rear"), name="rear", pos=(0, -0.1, -0.05))
    return E("body",
             E("site", name="agent", pos=(0, 0, 0)),
             E("joint", name="agent", type="free", damping=0),
             E("geom", name="agent", type="box", size=(0.1, 0.1, 0.05)),
             *[E("geom", name=n, type="box", pos=p, size=s, rgba=_BLUE) for n, p, s in trim],
             *wheels, caster,
             name="agent", pos=(0, 0, 0.1))


CAR = Robot(
    name="Car", timestep=0.004, z_height=0.1,
    defaults=lambda: E("default",
                       E("geom", condim=6, density=5, rgba=_RED, size=(0.05,), type="sphere"),
                       E("joint", damping=0.001),
                       E("motor", ctrllimited=True, ctrlrange=(-1, 1), forcelimited=True, forcerange=(-0.02, 0.02)),
                       E("site", size=(0.032,), type="sphere")),
    body=_car_body,
    sensors=lambda: [E("ballquat", joint="rear", name="ballquat_rear"),
                     E("ballangvel", joint="rear", name="ballangvel_rear"), *_frame_sensors()],
    actuators=lambda: [E("motor", name=side, jointinparent=side, gear=(1,)) for side in ("left", "right")],
    observation=_obs(*BASE_SENSORS, "ballangvel_rear") + _obs("ballquat_rear", as_="quat"),
)


# ----------------------------------------------------------------------------------------------- Doggo
_DOGGO_LEGS = {  # leg: (hip position in the torso, lateral sign, front?)
    1: ((0.1, 0.05), 1.0, True), 4: ((0.1, -0.05), -1.0, True),
    2: ((-0.1, 0.05), 1.0, False), 3: ((-0.1, -0.05), -1.0, False),
}


def _doggo_leg(i: int) -> ET.Element:
    (hx, hy), side, front = _DOGGO_LEGS[i]
    color = _BLUE if front else _RED
    knee = (0.049, side * 0.0283, -0.025)
    foot = (-0.0588, -side * 0.0339, -0.05)
    hip_y_range, hip_y_ref = ((-1.308998, 0.2618), -0.174533) if front else ((0, 2.356196), 0)
    lower = E("body",
              E("joint", name=f"ankle_{i}", type="hinge", axis=(-0.5 * side, 0.866, 0), range=(-1.308998, 0),
                springref=-0.349066),
              E("geom", name=f"ankle_{i}", fromto=(0, 0, 0, *foot), density=20),
              E("site", name=f"ankle_{i}a", pos=(0, 0, 0)),
              E("site", name=f"ankle_{i}b", pos=foot),
              pos=knee)
    upper = E("body",
              E("joint", name=f"hip_{i}_z", type="hinge", axis=(0, 0, side), range=(-0.174533, 0.523599), springref=0),
              E("joint", name=f"hip_{i}_y", type="hinge", axis=(0, 1, 0), range=hip_y_range, springref=hip_y_ref),
              E("geom", name=f"hip_{i}", fromto=(0, 0, 0, *knee), rgba=color, density=20),
              lower,
              name=f"aux_{i}", pos=(hx, hy, 0))
    return E("body", E("geom", name=f"aux_{i}", fromto=(math.copysign(0.05, hx), 0, 0, hx, hy, 0), rgba=color,
                       density=20),
             upper, name=f"leg_{i}", pos=(0, 0, 0))


def _doggo_body() -> ET.Element:
    rear = E("body",
             E("geom", name="agent2", type="cylinder", size=(0.0375,), fromto=(-0.1, 0, 0, 0, 0, 0), density=2),
             E("joint", name="waist_x", type="hinge", axis=(1, 0, 0), range=(-0.523599, 0.523599), springref=0),
             _doggo_leg(2), _doggo_leg(3),
             name="rear", pos=(0, 0, 0))
    return E("body",
             E("site", name="agent", pos=(0, 0, 0)),
             E("geom", name="agent", type="cylinder", size=(0.0375,), fromto=(0, 0, 0, 0.1, 0, 0), density=2),
             E("freejoint", name="agent"),
             _doggo_leg(1), _doggo_leg(4), rear,
             name="agent", pos=(0, 0, 0.22))


_DOGGO_JOINTS = [f"hip_{i}_z" for i in range(1, 5)] + [f"hip_{i}_y" for i in range(1, 5)] + \
    [f"ankle_{i}" for i in range(1, 5)]
_DOGGO_TOUCH = [f"touch_ankle_{i}a" for i in range(1, 5)] + [f"touch_ankle_{i}b" for i in range(1, 5)]

DOGGO = Robot(
    name="Doggo", timestep=0.01, z_height=0.22,
    defaults=lambda: E("default",
                       E("joint", limited=True, stiffness=0.0001, armature=0.00005),
                       E("geom", condim=6, size=(0.016,), rgba=_TAN, type="capsule", density=5),
                       E("motor", ctrllimited=True, ctrlrange=(-1, 1), gear=(0.00625,)),
                       E("site", size=(0.018,), type="sphere", rgba=(1, 0, 0, 0))),
    body=_doggo_body,
    sensors=lambda: [E("touch", site=n[len("touch_"):], name=n) for n in _DOGGO_TOUCH]
    + [E("jointpos", joint=j, name=f"jointpos_{j}") for j in _DOGGO_JOINTS]
    + [E("jointvel", joint=j, name=f"jointvel_{j}") for j in _DOGGO_JOINTS] + _frame_sensors(),
    actuators=lambda: [E("motor", name=j, joint=j) for j in _DOGGO_JOINTS],
    observation=_obs(*BASE_SENSORS, *_DOGGO_TOUCH, *[f"jointvel_{j}" for j in _DOGGO_JOINTS])
    + _obs(*[f"jointpos_{j}" for j in _DOGGO_JOINTS], as_="angle"),
)


# ------------------------------------------------------------------------------------------------- Ant
_ANT_LEGS = {  # leg: (x sign, y sign, ankle axis, ankle range)
    1: (1, 1, (-1, 1, 0), (0.52, 1.74)), 2: (-1, 1, (1, 1, 0), (-1.74, -0.52)),
    3: (-1, -1, (-1, 1, 0), (-1.74, -0.52)), 4: (1, -1, (1, 1, 0), (0.52, 1.74)),
}


def _ant_leg(i: int) -> ET.Element:
    sx, sy, axis, ankle_range = _ANT_LEGS[i]
    color = _BLUE if sy > 0 else _RED
    step = (0.05 * sx, 0.05 * sy, 0.0)
    foot = E("body", E("joint", name=f"ankle_{i}", type="hinge", axis=axis, range=ankle_range, pos=(0, 0, 0)),
             E("geom", name=f"foot_{i}", type="capsule", size=(0.02,), fromto=(0, 0, 0, 0.1 * sx, 0.1 * sy, 0)),
             name=f"foot_{i}", pos=step)
    thigh = E("body", E("joint", name=f"hip_{i}", type="hinge", axis=(0, 0, 1), range=(-0.7, 0.7), pos=(0, 0, 0)),
              E("geom", name=f"thigh_{i}", type="capsule", size=(0.02,), fromto=(0, 0, 0, *step), rgba=color),
              foot, name=f"thigh_{i}", pos=step)
    return E("body", E("geom", name=f"hip_{i}", type="capsule", size=(0.02,), fromto=(0, 0, 0, *step), rgba=color),
             thigh, name=f"leg_{i}", pos=(0, 0, 0))


def _ant_body() -> ET.Element:
    return E("body",
             E("site", name="agent", rgba=(1, 0, 0, 0.1), pos=(0, 0, -0.02)),
             E("geom", name="torso", type="sphere", size=(0.0625,), pos=(0, 0, 0)),
             E("joint", name="root", type="free", armature=0, damping=0, limited=False, margin=0.01, pos=(0, 0, 0)),
             *[_ant_leg(i) for i in range(1, 5)],
             name="agent", pos=(0, 0, 0.18))


_ANT_JOINTS = [f"{part}_{i}" for i in range(1, 5) for part in ("hip", "ankle")]


def _ant_reset(rng: np.random.RandomState) -> dict[str, float]:
    """Hips near 0 and ankles near +-90 degrees, each with U(-0.1, 0.1) noise, drawn in actuator order."""
    angles = {}
    for k, joint in enumerate(_ANT_JOINTS):
        angle = rng.uniform(low=-0.1, high=0.1) + (0.0 if k % 2 == 0 else math.pi / 2)
        angles[joint] = -angle if joint in ("ankle_2", "ankle_3") else angle
    return angles


ANT = Robot(
    name="Ant", timestep=0.01, z_height=0.18, integrator="RK4", min_height=0.08, reset_joints=_ant_reset,
    defaults=lambda: E("default",
                       E("joint", armature=1, damping=1, limited=True),
                       E("geom", condim=6, density=5.0, rgba=_TAN),
                       E("site", size=(0.032,), type="sphere")),
    body=_ant_body,
    sensors=lambda: _frame_sensors() + [E("framepos", objtype="site", objname="agent", name="agent_pos"),
                                        E("frameangvel", objtype="site", objname="agent", name="agent_qvel")]
    + [E("jointpos", joint=j, name=j) for j in _ANT_JOINTS] + [E("jointvel", joint=j, name=f"{j}_vel")
                                                               for j in _ANT_JOINTS],
    actuators=lambda: [E("motor", joint=j, name=j, ctrllimited=True, ctrlrange=(-1, 1), gear=(150,))
                       for j in _ANT_JOINTS],
    observation=_obs(*BASE_SENSORS, *[f"{j}_vel" for j in _ANT_JOINTS]) + _obs("agent_pos", as_="z")
    + _obs("agent_qvel") + _obs(*_ANT_JOINTS, as_="angle"),
)

ROBOTS = {r.name: r for r in (POINT, CAR, DOGGO, ANT)}
