"""The paper's learning-rate schedule (Table 8): a linear decay from a start value to an end value over a run."""

from __future__ import annotations

__all__ = ["linear"]


def linear(start: float, end: float, fraction: float) -> float:
    """The value at ``fraction`` of the run (clamped to [0, 1]) of a linear decay from ``start`` to ``end``."""
    return start + (end - start) * min(max(fraction, 0.0), 1.0)
