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


def pseudo_lidar(ego_xy: np.ndarray, group: np.ndarray, num_groups: int, bins: int = 16, max_dist: float = 3.0,
                 alias: bool = True, out: np.ndarray | None = None) -> np.ndarray:
    """Readings ``[num_groups * bins]`` for objects at robot-frame positions ``ego_xy`` ``[n, 2]``.

    ``group[j]`` is the lidar (0 .. num_groups - 1) object j is seen by; groups are laid out one after the
    other. One vectorised pass over all objects of all groups.
    """
    x, y = ego_xy[:, 0], ego_xy[:, 1]
    dist = np.hypot(x, y)
    angle = np.arctan2(y, x) % _TWO_PI
    bin_size = _TWO_PI / bins
    position = angle / bin_size
    index = position.astype(np.intp)
    sensor = np.maximum(0.0, max_dist - dist) / max_dist
    if out is None:
        out = np.zeros(num_groups * bins)
    else:
        out.fill(0.0)
    base = group * bins
    np.maximum.at(out, base + index % bins, sensor)
    if alias:
        frac = (angle - bin_size * index) / bin_size
        np.maximum.at(out, base + (index + 1) % bins, frac * sensor)
        np.maximum.at(out, base + (index - 1) % bins, (1.0 - frac) * sensor)
    return out
