"""Aggregate training runs into the paper's tables and figures, beside the paper's own numbers.

Runs are grouped by task and method (algorithm and constraint handling, then whatever the runs differ in:
rho0, frames per update, the lr-schedule horizon, cost limit, lambda0, beta1, batched envs). A finished run
contributes its final evaluation (``eval.json``); an unfinished one (``progress.json`` and ``config.yaml``,
as the campaign runner leaves them) its latest evaluation, and the tables say so. Random-policy evaluations
(``sota-implementations/random_baseline.py``, the trained runs' evaluation protocol) are a row per task.

Each cell: mean +- std over seeds of TAR and episode cost; the paper's value beside it (from
``data/paper_results.json``, a byte copy of the project's ``shared/paper/results.json``: the paper's Tables
2-8 as printed); the env steps reached and the gradient updates reached (:func:`gradient_updates`, from the
run's ``config.yaml``), each as a share of the paper's; and the horizon the lr schedules decayed over
(``schedule_frames``, or ``total_frames`` when unset). Written: the per-task table (the layout of the paper's
Tables 6 and 7), the mean over tasks (Table 2), the ablations when runs of them exist (Tables 3, 4 and 5, on
Walker2d), the TAR-cost plane (Fig. 5) and learning curves with a +-std band over seeds against env steps
(Fig. 7) and against gradient updates.

Modules: ``runs`` (what a report reads, method names), ``paper`` (the paper's numbers), ``tables``,
``ablations``, ``replay_ratio``, ``harmonic``, ``binding`` (sections of report.md) and ``figures``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from .ablations import ablations  # noqa: E402
from .binding import binding  # noqa: E402
from .figures import curves, plane  # noqa: E402
from .harmonic import harmonic_step  # noqa: E402
from .paper import PAPER, PAPER_FILE, PAPER_STEPS, PAPER_UPDATES, paper_value  # noqa: E402
from .replay_ratio import replay_ratio  # noqa: E402
from .runs import RANDOM, RANDOM_NAME, find_runs, gradient_updates, method_name, paper_task  # noqa: E402
from .tables import (cell_row, common_mean_table, compact_table, mean_table, method_cells, missing_cells,  # noqa: E402
                     task_table)

__all__ = ["PAPER", "PAPER_FILE", "PAPER_STEPS", "PAPER_UPDATES", "RANDOM", "find_runs", "gradient_updates",
           "method_name", "paper_value", "write_report"]


def write_report(paths, out_dir) -> dict:
    """Write report.md, report.csv, tar_cost.png, curves.png and curves_updates.png into ``out_dir`` (and
    replay_ratio.png, harmonic.png, lambda.png when runs of those exist); returns the rows."""
    runs = find_runs(paths)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cells, envs, methods = method_cells(runs)
    rows = [cell_row(env, m, cells[(env, m)], paper_task(cells[(env, m)][0]))
            for env in envs for m in methods if (env, m) in cells]
    lines = (task_table(rows, envs, methods) + mean_table(runs, rows, methods, cells)
             + common_mean_table(rows, methods) + compact_table(rows, envs, methods))
    lines += ablations(runs)
    missing = missing_cells(cells, envs, methods)
    if missing:
        lines += ["", "Missing cells (no run with an evaluation yet, on a task where its algorithm has runs; a "
                      "task with no run of an algorithm is not listed for it): " + ", ".join(missing) + "."]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
    with open(out_dir / "report.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    trained = [m for m in methods if m != RANDOM_NAME]
    plane([r for r in rows if r["method"] != RANDOM_NAME], trained, out_dir / "tar_cost.png")
    curves(cells, envs, methods, out_dir / "curves.png", by_updates=False)
    curves(cells, envs, methods, out_dir / "curves_updates.png", by_updates=True)
    extra = (replay_ratio(runs, out_dir / "replay_ratio.png") + harmonic_step(runs, rows, out_dir / "harmonic.png")
             + binding(runs, out_dir / "lambda.png"))
    if extra:
        with open(out_dir / "report.md", "a") as f:
            f.write("\n".join(extra) + "\n")
    return {"methods": methods, "envs": envs, "rows": rows, "missing": missing}
