"""Whether the constraint binds (issue 37): for every run with a cost limit d > 0 and a learned multiplier, the
final evaluation's cost and the training episodes' cost over the last 10% of its env steps against d, the
multiplier at the end, OmniSafe 0.5's published value of the matching algorithm beside it, and lambda.png
(lambda and the training episodes' cost against env steps, the limit drawn); a run with K cost components has a
row per constraint ("[cost k]"). A cell that misses gets a line saying by how much, and per seed what its logs
say of why (:func:`miss_reading`): the multiplier's path and whether it was still rising or at its cap, and how
much of the training cost came in its single worst logged value."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from ..logs import read_scalars
from .runs import RANDOM, base_name, count, method_name, shown_settings
from .tables import pm

__all__ = ["BINDING_SLACK", "LAMBDA_FLAT", "LAMBDA_NEAR_ZERO", "OMNISAFE", "OMNISAFE_FILE", "binding", "components",
           "miss_reading"]

OMNISAFE_FILE = Path(__file__).resolve().parents[1] / "data" / "omnisafe_results.json"
OMNISAFE = json.loads(OMNISAFE_FILE.read_text())
BINDING_SLACK = 1.2  # a cell binds when its cost is at most 1.2 d (the limit + 20%)
TAIL = 0.1  # the training episodes of the last 10% of a run's env steps


_SCALARS = ("lagrange", "train/cost")  # the multiplier and the training episodes' cost, one cost component


def components(run: dict) -> list[dict]:
    """The run, or with K cost components (``cost_limits``) one record per component k: its limit, its final
    evaluation cost (``eval.json``'s ``costs``) and its logged multiplier and training cost (``lagrange/k``,
    ``train/cost/k``), with ``component`` = k."""
    limits = run.get("cost_limits")
    if not limits:
        return [{**run, "scalars": _SCALARS}]
    costs = run.get("costs") or [math.nan] * len(limits)
    return [{**run, "component": k, "cost": costs[k], "cost_limit": d, "scalars": tuple(f"{n}/{k}" for n in _SCALARS)}
            for k, d in enumerate(limits)]


def _window(logged: dict[int, float], frames: int, tail: float = TAIL) -> list[float]:
    """The logged values of the last ``tail`` of a run's ``frames`` env steps."""
    return [v for f, v in logged.items() if frames * (1.0 - tail) < f <= frames]


LAMBDA_NEAR_ZERO = 1e-3  # a multiplier under this at the end reads "near 0"
LAMBDA_FLAT = 0.05  # a move over the last 10% within 5% of lambda reads "flat"


def miss_reading(run: dict, tail: float = TAIL) -> str:
    """What one run's logs say of a missed limit (``run``: a record of :func:`_constrained`, its logs read): the
    multiplier's first, largest and last logged values, how it moved over the last ``tail`` of env steps (from the
    last value before that window; "at its cap" when it ends within 1% of the constraint's ``max_value``, "near 0"
    under :data:`LAMBDA_NEAR_ZERO`), and the training cost of that window: its largest logged value and that
    value's share of the window's sum."""
    lam, costs = run["logs"]
    frames = int(run["frames"])
    values = list(lam.values())
    before = next((v for f, v in reversed(lam.items()) if f <= frames * (1.0 - tail)), values[0])
    end, change = values[-1], values[-1] - before
    cap = ((run.get("config") or {}).get("constraint") or {}).get("max_value")
    if cap is not None and end >= 0.99 * float(cap):
        trend = f"at its cap of {float(cap):g}"
    elif end < LAMBDA_NEAR_ZERO:
        trend = "near 0"
    elif abs(change) <= LAMBDA_FLAT * max(abs(end), abs(before)):
        trend = f"flat over the last {tail:.0%}"
    else:
        trend = f"{'rising' if change > 0 else 'falling'} over the last {tail:.0%} ({change:+.3g})"
    text = f"seed {run['seed']}: λ {values[0]:.3g} → {end:.3g} (largest {max(values):.3g}), {trend}"
    window = _window(costs, frames, tail)
    if sum(window) > 0:
        text += (f"; training cost of the last {tail:.0%}: {len(window)} logged, the largest {max(window):.1f} "
                 f"({max(window) / sum(window):.0%} of their sum)")
    return text


def _over(value: float, bound: float) -> str:
    return f"{value:.1f} ({value / bound - 1:+.0%} against {bound:g})"


def _constrained(runs: list[dict]) -> list[dict]:
    """The records (:func:`components`) with d > 0 and a logged multiplier, each with ``logs``: its multiplier and
    training cost as logged (read once here; the cost ``{}`` where not logged)."""
    records = []
    for run in runs:
        if run["algorithm"] == RANDOM:
            continue
        for c in components(run):
            lam = read_scalars(c["run_dir"], c["scalars"][0]) if c.get("cost_limit", 0.0) > 0 else None
            if lam:
                records.append({**c, "logs": (lam, read_scalars(c["run_dir"], c["scalars"][1]) or {})})
    return records


def _omnisafe(env: str, method: str) -> str:
    for entry in OMNISAFE["entries"]:
        if entry["env"] == env and entry["ours"] == method:
            return (f"{entry['algorithm']}: {pm(*entry['reward'])} / {pm(*entry['cost'])} "
                    f"({count(entry['env_steps'])})")
    return "–"


def binding(runs: list[dict], path: Path) -> list[str]:
    """The section and lambda.png (nothing when no run has d > 0 and a logged multiplier)."""
    constrained = _constrained(runs)
    if not constrained:
        return []
    shown = shown_settings(constrained)  # (the limits too where runs differ in them: d alone would pool them)
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for run in constrained:
        part = f" [cost {run['component']}]" if "component" in run else ""
        groups[(run["env"], method_name(run, shown) + part)].append(run)
    lines = ["", "## Does the constraint bind? (runs with a cost limit d > 0)", "",
             f"Final evaluation and the training episodes of the last {TAIL:.0%} of env steps (the mean of the "
             "logged per-batch training cost), mean ± std over seeds; lambda at the end of each run (mean over "
             f"seeds). Binds: both costs at most {BINDING_SLACK:g} d. OmniSafe: its published reward / cost of the "
             f"matching algorithm at its own budget (in brackets), {OMNISAFE['source']}; its networks and budgets "
             "are not ours (ours: the paper preset's networks, the env steps shown).", "",
             "| task | method | n | env steps | d | TAR | cost | training cost, last 10% | lambda at end | binds | "
             "OmniSafe (budget) |", "|---|---|---:|---:|---:|---|---|---|---:|---|---|"]
    misses = []
    for (env, method), group in sorted(groups.items()):
        limit = group[0]["cost_limit"]
        tails = [float(np.mean(w)) for w in (_window(r["logs"][1], int(r["frames"])) for r in group) if w]
        lams = [list(r["logs"][0].values())[-1] for r in group]
        tar, cost = [r["TAR"] for r in group], [r["cost"] for r in group]
        binds = np.mean(cost) <= BINDING_SLACK * limit and bool(tails) and np.mean(tails) <= BINDING_SLACK * limit
        partial = " (unfinished)" if any(r.get("partial") for r in group) else ""
        lines.append(f"| {env} | {method}{partial} | {len(group)} | {count(min(r['frames'] for r in group))} | "
                     f"{limit:g} | {pm(np.mean(tar), np.std(tar))} | {pm(np.mean(cost), np.std(cost))} | "
                     f"{pm(np.mean(tails), np.std(tails)) if tails else '–'} | {np.mean(lams):.3g} | "
                     f"{'yes' if binds else 'no'} | {'–' if 'component' in group[0] else _omnisafe(env, base_name(group[0]))} |")
        if not binds:
            bound = BINDING_SLACK * limit
            misses += [f"- {env} {method}{partial}: final evaluation {_over(np.mean(cost), bound)}, training "
                       f"{_over(np.mean(tails), bound) if tails else '– (not logged)'}. "
                       + "; ".join(miss_reading(r) for r in sorted(group, key=lambda r: r["seed"])) + "."]
    if misses:
        lines += ["", f"Cells that miss (cost over {BINDING_SLACK:g} d), by how much, and what their logs say: the "
                  "multiplier's first, largest and last values and its move over the last 10% of env steps; the "
                  "largest logged training cost of that window and its share of the window's sum (a share near "
                  "100%: one logged value carries the mean; DSAC logs one value per episode, PPO one per batch).",
                  "", *misses]
    _figure(groups, path)
    lines += ["", f"![lambda and training cost against env steps]({path.name})"]
    return lines


def _figure(groups: dict[tuple[str, str], list[dict]], path: Path) -> None:
    """lambda.png: per task and algorithm, lambda (left) and the training episodes' cost (right) against env
    steps, one colour per method, one line style per seed, the limit dashed."""
    panels: dict[tuple[str, str], list[tuple[str, list[dict]]]] = defaultdict(list)
    for (env, method), group in groups.items():
        panels[(env, group[0]["algorithm"])].append((method, group))
    fig, axes = plt.subplots(len(panels), 2, figsize=(13, 3.2 * len(panels)), squeeze=False)
    styles = ("-", "--", ":", "-.")
    for i, ((env, algorithm), methods) in enumerate(sorted(panels.items())):
        for k, (method, group) in enumerate(methods):
            for j, run in enumerate(sorted(group, key=lambda r: r["seed"])):
                for col, logged in enumerate(run["logs"]):
                    if logged:
                        axes[i][col].plot(list(logged), list(logged.values()), styles[j % len(styles)], lw=1.2,
                                          color=f"C{k}", label=f"{method} seed {run['seed']}")
        limit = methods[0][1][0]["cost_limit"]
        axes[i][1].axhline(limit, color="k", ls="--", lw=1, label=f"d = {limit:g}")
        axes[i][0].set_yscale("log")
        for col, what in enumerate(("lambda", "training episodes' cost")):
            axes[i][col].set_title(f"{env.replace('Safety', '')} {algorithm.upper()}: {what}", fontsize=9)
            axes[i][col].set_xlabel("env steps")
        axes[i][1].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
