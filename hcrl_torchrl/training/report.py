"""Aggregate training runs into the paper's tables and figures, beside the paper's own numbers.

Runs are grouped by task and method (algorithm, constraint handling and, when runs differ in it, rho0).
A finished run contributes its final evaluation (``eval.json``); an unfinished one (``progress.json`` and
``config.yaml``, as the campaign runner leaves them) its latest evaluation, and the tables say so. Each cell
is mean +- std over seeds of TAR and episode cost, with the env steps reached and their fraction of the
paper's budget (1M off-policy, 10M on-policy). Written: the per-task table (the layout of the paper's Tables
6 and 7), the mean over tasks (Table 2) with the paper's values beside ours (``data/paper_results.json``,
typed once; '-' where the paper's value is not in our sources), the TAR-cost plane (Fig. 5) and learning
curves with a +-std band over seeds (Fig. 7).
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
from omegaconf import OmegaConf  # noqa: E402

from ..constraints import constraint_spec  # noqa: E402

__all__ = ["PAPER", "find_runs", "method_name", "write_report"]

PAPER = json.loads((Path(__file__).parent / "data" / "paper_results.json").read_text())


def _from_progress(run_dir: Path) -> dict | None:
    """The record of an unfinished run: its config and the latest evaluation of its history."""
    progress = json.loads((run_dir / "progress.json").read_text())
    if not progress["history"] or not (run_dir / "config.yaml").exists():
        return None
    cfg = OmegaConf.load(run_dir / "config.yaml")
    last = progress["history"][-1]
    return {**last, "algorithm": cfg.algorithm.name, "constraint": cfg.constraint.name, "env": cfg.env.id,
            "num_envs": cfg.env.get("num_envs", 1), "seed": cfg.seed, "rho0": cfg.rho0, "cost_limit": cfg.cost_limit,
            "history": progress["history"], "total_frames": progress["total_frames"], "partial": True}


def find_runs(paths) -> list[dict]:
    """Every run under the given run, sweep or results directories (finished: eval.json; unfinished:
    progress.json with at least one evaluation)."""
    runs = []
    for path in map(Path, paths):
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist")
        dirs = {p.parent for p in path.rglob("eval.json")} | {p.parent for p in path.rglob("progress.json")}
        for run_dir in sorted(dirs):
            if (run_dir / "eval.json").exists():
                record = json.loads((run_dir / "eval.json").read_text())
                record["partial"] = False
            else:
                record = _from_progress(run_dir)
                if record is None:
                    continue
            record["run_dir"] = str(run_dir)
            runs.append(record)
    if not runs:
        raise FileNotFoundError(f"no eval.json or progress.json under {[str(p) for p in paths]}: are these run, "
                                "sweep or results directories?")
    return runs


def method_name(run: dict, show_rho: bool) -> str:
    spec = constraint_spec(run["constraint"])
    name = spec.display(run["algorithm"])
    if show_rho and spec.harmonic:
        name += f" (rho0={run['rho0']:g})"
    if run.get("num_envs", 1) > 1:  # batched collection sees other data per update: a method of its own
        name += f" ({run['num_envs']} envs)"
    return name


def _pm(mean, std) -> str:
    return f"{mean:.1f} ± {std:.1f}"


def _paper_cell(method: str) -> str:
    # the paper's HLag rows are at its default rho0 = 0.9, which the name shows when the runs differ in rho0
    value = PAPER["table2"].get(method.removesuffix(" (rho0=0.9)"))
    if value is None:
        return "–"
    tar = f"{value['TAR']}" + (f" ± {value['TAR_std']}" if "TAR_std" in value else "")
    cost = f"{value['cost']}" + (f" ± {value['cost_std']}" if "cost_std" in value else "")
    return f"{tar} / {cost}"


def _cells(runs: list[dict]) -> tuple[dict, list[str], list[str]]:
    show_rho = len({r["rho0"] for r in runs if constraint_spec(r["constraint"]).harmonic}) > 1
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for run in runs:
        cells[(run["env"], method_name(run, show_rho))].append(run)
    return cells, sorted({env for env, _ in cells}), sorted({m for _, m in cells})


def _row(env: str, method: str, group: list[dict]) -> dict:
    tar, cost = [g["TAR"] for g in group], [g["cost"] for g in group]
    frames = min(g["frames"] for g in group)
    budget = PAPER["budget_frames"].get(group[0]["algorithm"])
    return {"task": env, "method": method, "TAR_mean": float(np.mean(tar)), "TAR_std": float(np.std(tar)),
            "cost_mean": float(np.mean(cost)), "cost_std": float(np.std(cost)), "seeds": len(group),
            "frames": frames, "budget_fraction": frames / budget if budget else None,
            "partial": sum(g["partial"] for g in group)}


def _budget(row: dict) -> str:
    fraction = f", {100 * row['budget_fraction']:.0f}% of the paper's" if row["budget_fraction"] else ""
    partial = f", {row['partial']} unfinished" if row["partial"] else ""
    return f"{row['frames'] / 1e3:.0f}k steps{fraction}{partial}"


def write_report(paths, out_dir) -> dict:
    """Write report.md, report.csv, tar_cost.png and curves.png into ``out_dir``; returns the rows."""
    runs = find_runs(paths)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cells, envs, methods = _cells(runs)
    rows = [_row(env, m, cells[(env, m)]) for env in envs for m in methods if (env, m) in cells]
    lines = _task_table(rows, envs, methods) + _mean_table(rows, methods)
    missing = [f"{env} × {m}" for env in envs for m in methods if (env, m) not in cells]
    if missing:
        lines += ["", "Missing cells (no run with an evaluation yet): " + ", ".join(missing) + "."]
    (out_dir / "report.md").write_text("\n".join(lines) + "\n")
    with open(out_dir / "report.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    _plane(rows, methods, out_dir / "tar_cost.png")
    _curves(cells, envs, methods, out_dir / "curves.png")
    return {"methods": methods, "envs": envs, "rows": rows, "missing": missing}


def _task_table(rows: list[dict], envs: list[str], methods: list[str]) -> list[str]:
    by_cell = {(r["task"], r["method"]): r for r in rows}
    lines = ["## Per task (layout of the paper's Tables 6 and 7)", "",
             "TAR / episode cost, mean ± std over seeds, deterministic policy; under each cell the seeds, the "
             "env steps reached (the smallest over seeds) and their share of the paper's budget. The paper's "
             "per-task values are not in our sources (`hcrl_torchrl/training/data/paper_results.json`).", "",
             "| task | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for env in envs:
        row = [env]
        for m in methods:
            r = by_cell.get((env, m))
            row.append("–" if r is None else f"{_pm(r['TAR_mean'], r['TAR_std'])} / {_pm(r['cost_mean'], r['cost_std'])}"
                       f"<br>n={r['seeds']}, {_budget(r)}")
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _mean_table(rows: list[dict], methods: list[str]) -> list[str]:
    lines = ["", "## Mean over tasks (layout of the paper's Table 2)", "",
              "Ours: the mean over the tasks we ran of the per-task means (tasks listed); paper: its mean over "
              "its 10 tasks at its full budget, 5 seeds ('–': not in our sources).", "",
              "| method | ours: TAR / cost | tasks | budget | paper: TAR / cost |", "|---|---|---|---|---|"]
    for m in methods:
        per_env = [r for r in rows if r["method"] == m]
        tar = np.mean([r["TAR_mean"] for r in per_env])
        cost = np.mean([r["cost_mean"] for r in per_env])
        budget = min(per_env, key=lambda r: r["frames"])
        lines.append(f"| {m} | {tar:.1f} / {cost:.1f} | {len(per_env)} | {_budget(budget)} | {_paper_cell(m)} |")
    return lines


def _plane(rows, methods, path) -> None:
    """Fig. 5: the TAR-cost plane, one point per (task, method), error bars over seeds."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for k, m in enumerate(methods):
        pts = [r for r in rows if r["method"] == m]
        ax.errorbar([r["cost_mean"] for r in pts], [r["TAR_mean"] for r in pts], xerr=[r["cost_std"] for r in pts],
                    yerr=[r["TAR_std"] for r in pts], fmt="o", capsize=3, color=f"C{k % 10}", label=m)
    ax.set_xlabel("episode cost")
    ax.set_ylabel("TAR")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _curves(cells, envs, methods, path) -> None:
    """Fig. 7: evaluation TAR and cost against env steps, mean ± std over the seeds evaluated at each step."""
    fig, axes = plt.subplots(len(envs), 2, figsize=(10, 3.2 * len(envs)), squeeze=False)
    colors = {m: f"C{k % 10}" for k, m in enumerate(methods)}  # one colour per method across the panels
    for i, env in enumerate(envs):
        for m in methods:
            group = cells.get((env, m), [])
            if not group:
                continue
            frames = sorted({h["frames"] for g in group for h in g["history"]})
            for j, key in enumerate(("TAR", "cost")):
                values = [[h[key] for g in group for h in g["history"] if h["frames"] == f] for f in frames]
                mean, std = np.array([np.mean(v) for v in values]), np.array([np.std(v) for v in values])
                axes[i][j].plot(frames, mean, lw=1.5, color=colors[m], label=f"{m} (n={len(group)})")
                axes[i][j].fill_between(frames, mean - std, mean + std, color=colors[m], alpha=0.2)
                axes[i][j].set_title(f"{env}: {key}", fontsize=9)
                axes[i][j].set_xlabel("env steps")
        axes[i][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
