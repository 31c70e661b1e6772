"""A run's logged scalars as the CSV logger (``logger=csv``, TorchRL's ``CSVLogger``) writes them: one file per
scalar under ``logs/scalars``, each row ``step,value`` with the step in env steps."""

from __future__ import annotations

import csv
from pathlib import Path

__all__ = ["SCALARS", "read_scalars", "scalar_file"]

SCALARS = Path("logs") / "scalars"


def scalar_file(name: str) -> Path:
    """The path, relative to a run directory, of the scalar ``name`` (e.g. ``"harmonic/alpha"``, ``"train/TAR"``)."""
    return SCALARS / f"{name}.csv"


def read_scalars(run_dir, name: str) -> dict[int, float] | None:
    """The scalar ``name`` the run logged, ``{env steps: value}``, or None when the run has no such file."""
    path = Path(run_dir) / scalar_file(name)
    if not path.exists():
        return None
    with open(path) as f:
        return {int(float(row[0])): float(row[1]) for row in csv.reader(f) if row}
