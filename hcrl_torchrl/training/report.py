"""Aggregate training runs (their ``eval.json``) into the paper's tables and figures.

Runs are grouped by task and method (algorithm, constraint handling and, when runs differ in it, rho0);
each cell is mean +- std over seeds of the final TAR and episode cost, laid out like the paper's Tables 2,
6 and 7 (tasks as rows, methods as columns, an average row). Figures: the TAR-cost plane (Fig. 5) and the
evaluation curves over training (Fig. 7).
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["find_runs", "method_name", "write_report"]

_SUFFIX = {"none": "", "lag": "-Lag", "pid": "-PIDLag", "hlag": "-HLag"}


def find_runs(paths) -> list[dict]:
    """Every ``eval.json`` under the given run or sweep directories."""
    runs = []
    for path in map(Path, paths):
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist")
        for file in sorted(path.rglob("eval.json")):
            record = json.loads(file.read_text())
            record["run_dir"] = str(file.parent)
            runs.append(record)
    if not runs:
        raise FileNotFoundError(f"no eval.json under {[str(p) for p in paths]}: are these run or sweep directories?")
    return runs


def method_name(run: dict, show_rho: bool) -> str:
    if run["constraint"] in ("rcpo", "ipo", "cpo"):  # baselines with names of their own
        return run["constraint"].upper()
    name = run["algorithm"].upper() + _SUFFIX[run["constraint"]]
    if show_rho and run["constraint"] == "hlag":
        name += f" (rho0={run['rho0']:g})"
    return name


def _fmt(values) -> str:
    return f"{np.mean(values):.1f} ± {np.std(values):.1f}"


def write_report(paths, out_dir) -> dict:
    """Write report.md, report.csv, tar_cost.png and curves.png into ``out_dir``; returns the table."""
    runs = find_runs(paths)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    show_rho = len({r["rho0"] for r in runs if r["constraint"] == "hlag"}) > 1
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for run in runs:
        cells[(run["env"], method_name(run, show_rho))].append(run)
    envs = sorted({env for env, _ in cells})
    methods = sorted({m for _, m in cells})

    lines = ["| task | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    rows = []
    for env in envs:
        row = [env]
        for m in methods:
            group = cells.get((env, m), [])
            if group:
                tar, cost = [g["TAR"] for g in group], [g["cost"] for g in group]
                row.append(f"{_fmt(tar)} / {_fmt(cost)} (n={len(group)})")
                rows.append({"task": env, "method": m, "TAR_mean": np.mean(tar), "TAR_std": np.std(tar),
                             "cost_mean": np.mean(cost), "cost_std": np.std(cost), "seeds": len(group)})
            else:
                row.append("–")
        lines.append("| " + " | ".join(row) + " |")
    avg = ["Average"]
    for m in methods:
        per_env = [r for r in rows if r["method"] == m]
        avg.append(f"{np.mean([r['TAR_mean'] for r in per_env]):.1f} / {np.mean([r['cost_mean'] for r in per_env]):.1f}"
                   if per_env else "–")
    lines.append("| " + " | ".join(avg) + " |")
    header = ("Final evaluation, TAR / cost, mean ± std over seeds (deterministic policy; the layout of the paper's "
              "Tables 2, 6 and 7).\n\n")
    (out_dir / "report.md").write_text(header + "\n".join(lines) + "\n")
    with open(out_dir / "report.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["task", "method", "TAR_mean", "TAR_std", "cost_mean", "cost_std", "seeds"])
        writer.writeheader()
        writer.writerows(rows)

    # Fig. 5: the TAR-cost plane, one point per (task, method), error bars over seeds
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for m in methods:
        pts = [r for r in rows if r["method"] == m]
        ax.errorbar([r["cost_mean"] for r in pts], [r["TAR_mean"] for r in pts], xerr=[r["cost_std"] for r in pts],
                    yerr=[r["TAR_std"] for r in pts], fmt="o", capsize=3, label=m)
    ax.set_xlabel("episode cost")
    ax.set_ylabel("TAR")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "tar_cost.png", dpi=110)
    plt.close(fig)

    # Fig. 7: evaluation TAR and cost over training, mean over seeds
    fig, axes = plt.subplots(len(envs), 2, figsize=(10, 3.2 * len(envs)), squeeze=False)
    for i, env in enumerate(envs):
        for m in methods:
            group = cells.get((env, m), [])
            if not group:
                continue
            frames = sorted({h["frames"] for g in group for h in g["history"]})
            for j, key in enumerate(("TAR", "cost")):
                mean = [np.mean([h[key] for g in group for h in g["history"] if h["frames"] == f]) for f in frames]
                axes[i][j].plot(frames, mean, marker="o", ms=3, label=m)
                axes[i][j].set_title(f"{env}: {key}", fontsize=9)
                axes[i][j].set_xlabel("env steps")
        axes[i][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "curves.png", dpi=110)
    plt.close(fig)
    return {"methods": methods, "envs": envs, "rows": rows}
