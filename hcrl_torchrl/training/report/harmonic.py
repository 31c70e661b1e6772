"""The harmonic step of the runs that logged it (hcrl_torchrl.training.mechanism): what it reduced to per task
and HLag method, the statistics per run, and harmonic.png."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from ..mechanism import harmonic_trace, harmonic_trace_k, pool, reconstruct, step_regime, summarise, summarise_k
from .runs import method_name, shown_settings
from .tables import n_cell

__all__ = ["harmonic_step"]


def _per_task(by_cell: dict[tuple[str, str], dict], traced: list, shown: set[str]) -> list[str]:
    """One row per task and HLag method (its seeds' logged batches pooled): what the step reduced to, beside
    the method's final TAR / cost and its Lagrangian twin's (the same method with constraint lag)."""
    groups: dict[tuple[str, str], list] = {}
    for run, trace, rec, _ in traced:
        groups.setdefault((run["env"], method_name(run, shown)), []).append((run, trace, rec))
    lines = ["", "## What the harmonic step reduced to, per task", "",
             "Each HLag method's seeds on a task, their logged batches pooled (the per-run table below has each "
             "run). h = g_hat + rho ||g_hat|| d / ||d|| with d = a* g_r + (1 - a*) g_c: a batch pushes along g_c "
             "when d is g_c's but for 5% of it ((1 - a*) ||g_c|| against a* ||g_r||: a* = 0, or near it with a "
             "comparable g_c), whatever ||g_c|| is; along g_r likewise; else the push is balanced (a* interior: "
             "both first-order improvements equal). λ_eff / λ is the cost weight of h's direction against the "
             "multiplier the run learned. Beside it, the final TAR / cost (mean over seeds) of the method and of "
             "its Lagrangian twin (same algorithm and settings, constraint lag).", "",
             "| task | method | seeds | the step reduced to | push along g_c | push along g_r | ‖g_c‖/‖g_r‖ | "
             "λ_eff / λ | TAR / cost | Lag twin: TAR / cost |", "|---|---|---:|---|---:|---:|---:|---:|---|---|"]
    for (env, name), members in sorted(groups.items()):
        s = summarise(pool([trace for _, trace, _ in members]), pool([rec for _, _, rec in members]))
        own = by_cell[(env, name)]
        twin = by_cell.get((env, method_name({**members[0][0], "constraint": "lag"}, shown)))
        twin_cell = "–" if twin is None else f"{twin['TAR_mean']:.1f} / {twin['cost_mean']:.1f}"
        ratio = s["lambda_eff_median"] / s["lagrange_median"] if s["lagrange_median"] > 0 else float("nan")
        lines.append(f"| {env} | {name} | {n_cell(own)} | {step_regime(s)} | {s['push_c_share']:.0%} | "
                     f"{s['push_r_share']:.0%} | {s['grad_ratio_median']:.3f} | {ratio:,.1f} | "
                     f"{own['TAR_mean']:.1f} / {own['cost_mean']:.1f} | {twin_cell} |")
    return lines


def harmonic_step(runs: list[dict], rows: list[dict], path: Path) -> list[str]:
    """The harmonic step of each run that logged its statistics (hcrl_torchrl.training.mechanism): a table and
    harmonic.png (a*, cos(g_r, g_c), rho, ||g_c|| / ||g_r|| and the effective multiplier against env steps);
    ``rows``: the report's cells (:func:`~.tables.cell_row`), for each method's and its twin's TAR / cost."""
    traced = []
    for run in runs:
        trace = harmonic_trace(run["run_dir"])
        if trace is not None:
            rec = reconstruct(trace)
            traced.append((run, trace, rec, summarise(trace, rec)))
    several = _several_constraints(runs)
    if not traced:
        return several
    shown = shown_settings(runs)
    lines = _per_task({(r["task"], r["method"]): r for r in rows}, traced, shown) + ["", "## The harmonic step (runs that logged it)", "",
             "Per logged batch (means over its updates): a* = 0 means the cost objective binds and h = g_hat + "
             "rho ||g_hat|| g_c / ||g_c||. ||g_c|| / ||g_r|| is reconstructed from the logged dot products "
             "(fit: the logged ||h|| / ||g_hat||, median error shown); lambda_eff = w_c / w_r is the multiplier of the "
             "Lagrangian step with h's direction, beside the multiplier lambda the run learned.", "",
             "| task | run | batches | a* = 0 | a* = 1 | cos(g_r, g_c) median [min, max] | rho | "
             "‖g_c‖/‖g_r‖ | λ | λ_eff | fit error |", "|---|---|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
    for run, _, _, s in traced:
        lines.append(f"| {run['env']} | {Path(run['run_dir']).name} | {s['batches']} | {s['alpha0_share']:.0%} | "
                     f"{s['alpha1_share']:.0%} | {s['cos_median']:.2f} [{s['cos_min']:.2f}, {s['cos_max']:.2f}] | "
                     f"{s['rho_median']:.2f} | {s['grad_ratio_median']:.3f} | {s['lagrange_median']:.3f} | "
                     f"{s['lambda_eff_median']:.1f} | {s['fit_error_median']:.1%} |")
    _figure(traced, shown, path)
    return lines + several


def _several_constraints(runs: list[dict]) -> list[str]:
    """The harmonic step of the runs with K >= 2 cost components (:func:`~..mechanism.summarise_k`): per
    objective, its mean share of the push direction, how often it was among the worst-improved objectives and how
    often it led, and per cost the learned and the effective multiplier."""
    lines = []
    for run in runs:
        trace = harmonic_trace_k(run["run_dir"])
        if trace is None:
            continue
        s = summarise_k(trace)
        slash = lambda values, fmt: " / ".join("0" if 0 <= v < 1e-6 else format(v, fmt) for v in values)  # noqa: E731
        lines.append(f"| {run['env']} | {Path(run['run_dir']).name} | {s['batches']} | {slash(s['alpha_mean'], '.2f')} | "
                     f"{slash(s['active_share'], '.0%')} | {slash(s['lead_share'], '.0%')} | "
                     f"{slash(s['cos_median'], '.2f')} | {slash(s['improvement_median'], '.2f')} | "
                     f"{slash(s['lagrange_median'], '.3g')} | {slash(s['lambda_eff_median'], '.3g')} |")
    if not lines:
        return []
    return ["", "## The harmonic step with several constraints (K ≥ 2)", "",
            "Per run, over its logged batches (means over each batch's updates). The push direction is d = Σ_i a*_i "
            "g_i over the objectives (reward, cost 0, cost 1, ...): a*_i > 0 when objective i is among the "
            "worst-improved ones the push serves. Listed in the objectives' order: the mean a*_i, the share of "
            "batches with a*_i > 0 and the share in which objective i has the largest a*; per cost k, the medians "
            "of cos(g_r, g_k), of <g_k, h> / <g_r, h>, of the learned λ_k and of the effective multiplier w_k / w_r "
            "of h.", "",
            "| task | run | batches | mean a* (r / costs) | a* > 0 | largest a* | cos(g_r, g_k) | "
            "<g_k, h> / <g_r, h> | λ_k | λ_eff,k |", "|---|---|---:|---|---|---|---|---|---|---|", *lines]


_PANELS = (("alpha", "a*"), ("cos", "cos(g_r, g_c)"), ("rho", "rho (adaptive: rho0 sin(phi / 2))"),
           ("grad_ratio", "‖g_c‖ / ‖g_r‖"), ("lambda_eff", "λ_eff = w_c / w_r (dotted: the learned λ)"))


def _figure(traced: list, shown: set[str], path: Path) -> None:
    """harmonic.png: one row per task, one panel per statistic against env steps; a colour per method, a line
    style per seed."""
    envs = sorted({run["env"] for run, *_ in traced})
    names = sorted({method_name(run, shown) for run, *_ in traced})
    colour = {name: f"C{i % 10}" for i, name in enumerate(names)}
    styles = ("-", "--", "-.", (0, (6, 2, 1, 2, 1, 2)))  # no dotted style: dotted is the learned λ
    fig, axes = plt.subplots(len(envs), len(_PANELS), figsize=(20, 2.3 * len(envs) + 0.6), squeeze=False)
    for run, trace, rec, _ in traced:
        row, name = envs.index(run["env"]), method_name(run, shown)
        values = {**trace, **rec}
        for ax, (key, _) in zip(axes[row], _PANELS):
            ax.plot(trace["frames"], values[key], lw=1, color=colour[name], ls=styles[int(run["seed"]) % len(styles)],
                    label=f"{name}, seed {run['seed']}")
        axes[row][-1].plot(trace["frames"], trace["lagrange"], lw=0.8, color=colour[name], ls=":")
    for row, env in enumerate(envs):
        for col, (key, title) in enumerate(_PANELS):
            ax = axes[row][col]
            ax.set_title(f"{env.removeprefix('Safety')}: {title}" if col == 0 else title, fontsize=8)
            ax.tick_params(labelsize=7)
            if key in ("grad_ratio", "lambda_eff"):
                ax.set_yscale("log")
        axes[row][0].legend(fontsize=6, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("env steps", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)

