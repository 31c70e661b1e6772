"""Safety-Gymnasium's pseudo-lidar: robot-centric closeness of objects in angular bins.

Bin i covers headings [i, i+1) * 2*pi/bins in the robot frame (counter-clockwise from its x axis). An
object at distance d in bin i gives ``max(0, max_dist - d) / max_dist``; bins keep the closest object; with
aliasing the reading also spills into the two neighbouring bins, weighted by where the heading falls
inside bin i (``alias`` towards i+1, ``1 - alias`` towards i-1).
"""

from __future__ import annotations

import numpy as np

__all__ = ["pseudo_lidar"]

_TWO_PI = 2.0 * np.pi


def pseudo_lidar(ego_xy: np.ndarray, group_starts: np.ndarray, bins: int = 16, max_dist: float = 3.0,
                 alias: bool = True, out: np.ndarray | None = None) -> np.ndarray:
    """Readings ``[len(group_starts) * bins]`` for objects at robot-frame positions ``ego_xy`` ``[n, 2]``.

    Objects are sorted by lidar: group g holds objects ``group_starts[g]`` up to the next start (every group
    non-empty); the groups' readings are laid out one after the other. One vectorised pass: each object's
    (up to three) bin readings go into its own row, then each group takes the row-wise maximum.
    """
    n = len(ego_xy)
    x, y = ego_xy[:, 0], ego_xy[:, 1]
    angle = np.arctan2(y, x) % _TWO_PI
    bin_size = _TWO_PI / bins
    index = (angle / bin_size).astype(np.intp)
    sensor = np.maximum(0.0, max_dist - np.hypot(x, y)) / max_dist
    rows = np.arange(n)
    per_object = np.zeros((n, bins))
    if alias:
        frac = (angle - bin_size * index) / bin_size
        per_object[rows, (index + 1) % bins] = frac * sensor
        per_object[rows, (index - 1) % bins] = (1.0 - frac) * sensor
    per_object[rows, index % bins] = sensor  # written last: with bins < 3 the neighbours are the bin itself
    readings = np.maximum.reduceat(per_object, group_starts, axis=0).reshape(-1)
    if out is None:
        return readings
    out[:] = readings
    return out
