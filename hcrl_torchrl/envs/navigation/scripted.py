"""A scripted goal-seeking controller for Point and Car that reads only the observation (numpy only).

The goal pseudo-lidar encodes the goal's heading exactly: the strongest bin b holds the closeness, its
successor ``frac`` times that, so the heading is ``(b + frac) * 2*pi / bins`` (see :mod:`.lidar`). The
controller turns towards it and drives forward when roughly facing it. Used by the tests (reward, goal
respawn) and by the fidelity script, which runs it on this library's env and on the original.
This module imports numpy only, so that the fidelity script can load it under the original's Python.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["goal_heading", "drive_to_goal"]

# the heading of each robot's driving direction in its own frame (Point drives along +x, Car along -y)
_FORWARD = {"Point": 0.0, "Car": -math.pi / 2}


def goal_heading(obs: np.ndarray, sensor_dim: int, bins: int = 16, max_dist: float = 3.0):
    """(heading in (-pi, pi], distance) of the goal from the goal lidar, or None when it is out of range."""
    lidar = np.asarray(obs[sensor_dim:sensor_dim + bins])
    b = int(np.argmax(lidar))
    if lidar[b] <= 0.0:
        return None
    frac = lidar[(b + 1) % bins] / lidar[b]
    heading = (b + frac) * 2 * math.pi / bins
    return math.remainder(heading, 2 * math.pi), max_dist * (1.0 - lidar[b])


def drive_to_goal(obs: np.ndarray, robot: str, sensor_dim: int) -> np.ndarray:
    """Action in [-1, 1]^2 steering ``robot`` ("Point" or "Car") towards the goal."""
    if robot not in _FORWARD:
        raise ValueError(f"drive_to_goal supports {sorted(_FORWARD)}, got {robot!r}")
    seen = goal_heading(obs, sensor_dim)
    error = math.pi / 2 if seen is None else math.remainder(seen[0] - _FORWARD[robot], 2 * math.pi)
    forward = max(0.0, math.cos(error)) ** 2
    turn = max(-1.0, min(1.0, 3.0 * error))
    if robot == "Point":
        return np.array([forward, turn])
    return np.clip([forward + turn, forward - turn], -1.0, 1.0)
