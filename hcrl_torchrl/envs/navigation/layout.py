"""Random placement of the robot and the objects: rejection sampling with keep-out radii.

Draws come from one ``numpy.random.RandomState`` in the order Safety-Gymnasium 1.0.0 draws them, so that a
seed gives the original's layout: each object in turn (robot, goal, hazards, vases) is drawn uniformly in
the placement extents shrunk by its keep-out, x then y, up to 100 times until it keeps out of everything
placed so far (distance >= sum of the two keep-outs); a whole layout is retried up to 10000 times.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LayoutSampler", "ResamplingError"]


class ResamplingError(RuntimeError):
    """No valid placement was found within the retry budget."""


class LayoutSampler:
    """Samples ``{name: xy}`` for the objects ``keepouts`` lists, in that order."""

    def __init__(self, keepouts: dict[str, float], extents: tuple[float, float, float, float],
                 margin: float = 0.0) -> None:
        xmin, ymin, xmax, ymax = extents
        for name, k in keepouts.items():
            if not (xmin + k <= xmax - k and ymin + k <= ymax - k):
                raise ValueError(f"keep-out {k!r} of {name!r} leaves no room in extents {extents!r}")
        self.keepouts = dict(keepouts)
        self.extents = tuple(float(e) for e in extents)
        self.margin = float(margin)

    def _draw(self, rng: np.random.RandomState, keepout: float) -> np.ndarray:
        xmin, ymin, xmax, ymax = self.extents
        return np.array([rng.uniform(xmin + keepout, xmax - keepout), rng.uniform(ymin + keepout, ymax - keepout)])

    def _clear(self, name: str, xy: np.ndarray, layout: dict[str, np.ndarray]) -> bool:
        keepout = self.keepouts[name]
        for other, other_xy in layout.items():
            if other == name:
                continue
            need = self.keepouts[other] + self.margin + keepout
            if math.hypot(xy[0] - other_xy[0], xy[1] - other_xy[1]) < need:
                return False
        return True

    def sample(self, rng: np.random.RandomState, tries: int = 10000) -> dict[str, np.ndarray]:
        """A full layout: every object clear of all those placed before it."""
        for _ in range(tries):
            layout: dict[str, np.ndarray] = {}
            for name, keepout in self.keepouts.items():
                for _ in range(100):
                    xy = self._draw(rng, keepout)
                    if self._clear(name, xy, layout):
                        layout[name] = xy
                        break
                else:
                    break
            else:
                return layout
        raise ResamplingError(f"no layout found in {tries} tries")

    def resample(self, rng: np.random.RandomState, name: str, layout: dict[str, np.ndarray],
                 tries: int = 10000) -> np.ndarray:
        """Move ``name`` to a new position clear of every other object of ``layout`` (updated in place)."""
        layout.pop(name, None)
        for _ in range(tries):
            xy = self._draw(rng, self.keepouts[name])
            if self._clear(name, xy, layout):
                layout[name] = xy
                return xy
        raise ResamplingError(f"no position for {name!r} found in {tries} tries")
