"""The planar benchmark (paper Sec. 5.1, Table 1, Fig. 3): certify optima, run the three methods, score.

Beside the paper's three one-constraint problems it runs the problems with several constraints
(:data:`~.problems.PROBLEMS_K`, issue 40); the paper has no figures for those (its columns show "–")."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from .certify import certify
from .problems import ALL_PROBLEMS, get_problem
from .solvers import METHODS, Protocol, run_method, score, starting_points

__all__ = ["PAPER_TABLE1", "face_shares", "markdown_table", "run_benchmark"]

# The paper's Table 1: success rate (%) and mean iterations, 100 random starts.
PAPER_TABLE1 = {
    "convex": {"lag": (100, 228.4), "pid": (100, 195.6), "hlag": (100, 102.5)},
    "nonconvex1": {"lag": (80, 909.7), "pid": (89, 785.9), "hlag": (98, 550.7)},
    "nonconvex2": {"lag": (75, 1050.2), "pid": (90, 850.3), "hlag": (95, 600.4)},
}


def run_benchmark(protocol: Protocol, *, n_starts: int = 100, seed: int = 0, problems=tuple(ALL_PROBLEMS),
                  certify_starts_per_axis: int = 25, keep_paths: bool = True) -> dict:
    """Certify every problem's optimum, run every method from the same ``n_starts`` starts, and score.

    Returns ``{"optima": ..., "results": ..., "paths": ...}``; ``optima`` and ``results`` are JSON-ready,
    ``paths`` holds the trajectories [T+1, N, 2] and distance curves [T+1, N] per problem and method. A problem
    the paper does not state an optimum for has ``"stated": None``; for a problem with K >= 2 constraints the
    hlag result also gives the shares of its harmonic solves' active faces (:func:`face_shares`).
    """
    if n_starts < 1:
        raise ValueError(f"seeds (the number of starting points) must be >= 1, got {n_starts}")
    x0 = starting_points(n_starts, seed, protocol.box)
    optima, results, paths = {}, {}, {}
    for name in problems:
        problem = get_problem(name)
        cert = certify(problem, starts_per_axis=certify_starts_per_axis)
        optima[name] = {
            "x": cert["x"], "f": cert["f"], "minimizers": cert["minimizers"],
            "stated": _stated(problem, cert, protocol),
            "certified_by": f"SLSQP from a {certify_starts_per_axis}x{certify_starts_per_axis} grid of starts in "
                            "[-4, 6]^2, keeping feasible solutions within 1e-7 of the best value",
        }
        results[name], paths[name] = {}, {}
        for method in METHODS:
            out = run_method(problem, method, x0, protocol, record_alpha=True)
            s = score(problem, out["path"], cert["minimizers"], protocol)
            results[name][method] = {"success_rate": s["success_rate"], "mean_iterations": s["mean_iterations"],
                                     **_diagnostics(out)}
            if "alpha" in out:
                results[name][method]["active_faces"] = face_shares(out["alpha"])
            if keep_paths:
                paths[name][method] = {"path": out["path"], "distance": s["distance"], "success": s["success"]}
    return {"optima": optima, "results": results, "paths": paths, "x0": x0}


def _stated(problem, cert: dict, protocol: Protocol) -> dict | None:
    """The paper's stated optimum checked against the certified one (None for a problem not in the paper)."""
    if problem.stated_optimum is None:
        return None
    stated = torch.tensor(problem.stated_optimum, dtype=torch.float64)
    stated_f, stated_viol = float(problem.f(stated)), float(problem.violation(stated))
    nearest = min(math.dist(problem.stated_optimum, m) for m in cert["minimizers"])
    return {"x": list(problem.stated_optimum), "f": stated_f, "violation": stated_viol,
            "distance_to_certified": nearest,
            "agrees": bool(nearest <= protocol.tol_x and stated_viol <= protocol.tol_c)}


def face_shares(alpha: Tensor, *, tail_fraction: float = 0.1) -> dict:
    """Where the harmonic solves' active faces lie: ``alpha`` [T, N, K+1] (index 0 the objective, 1..K the costs).

    Returns the share of (iteration, start) pairs per active face (the support of alpha, named by its members,
    ``"f"`` and ``"c1"``..``"cK"``), over all iterations (``"all"``) and over the last ``tail_fraction`` of them
    (``"tail"``), and ``"all_constraints"`` / ``"all_constraints_tail"``: the share whose face holds every
    constraint. Non-finite solves count in no face.
    """
    k = alpha.shape[-1] - 1
    labels = ["f"] + [f"c{i}" for i in range(1, k + 1)]
    active = alpha > 0  # NaN compares False
    tail = max(1, int(round(alpha.shape[0] * tail_fraction)))

    def shares(act):
        code = (act.long() << torch.arange(k + 1)).sum(-1).flatten()
        counts = code.bincount(minlength=2 ** (k + 1)).double() / code.numel()
        return {"{" + ",".join(lab for i, lab in enumerate(labels) if face >> i & 1) + "}": float(counts[face])
                for face in range(1, 2 ** (k + 1)) if counts[face] > 0}

    return {"all": shares(active), "tail": shares(active[-tail:]),
            "all_constraints": float(active[..., 1:].all(-1).double().mean()),
            "all_constraints_tail": float(active[-tail:, :, 1:].all(-1).double().mean())}


def _diagnostics(out: dict) -> dict:
    """Medians over starts and over the last 10% of iterations: where the runs settle."""
    tail = max(1, out["cos"].shape[0] // 10)
    diag = {"median_final_cos": float(torch.nanmedian(out["cos"][-tail:]))}
    if "norm_ratio" in out:
        diag["median_final_norm_ratio"] = float(torch.nanmedian(out["norm_ratio"][-tail:]))
    return diag


def _fmt_iters(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:.1f}"


def markdown_table(results: dict, optima: dict, n_starts: int) -> str:
    """Our success rates and iterations beside the paper's Table 1, plus the optimum check."""
    lines = [
        "| problem | method | success (ours) | iterations (ours) | success (paper) | iterations (paper) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for name, per_method in results.items():
        for method, r in per_method.items():
            paper = PAPER_TABLE1.get(name, {}).get(method)
            paper_cells = f"{paper[0]:.0f}% | {paper[1]:.1f}" if paper else "– | –"  # not in the paper
            lines.append(f"| {name} | {method} | {100 * r['success_rate']:.0f}% | {_fmt_iters(r['mean_iterations'])} "
                         f"| {paper_cells} |")
    lines += ["", f"{n_starts} starting points. Iterations: mean over successful runs of the first iteration "
              "after which the run stays within tolerance.", "",
              "| problem | certified optimum (x, y) | f* | paper's stated point | f there | violation there | agrees |",
              "|---|---|---:|---|---:|---:|---|"]
    for name, o in optima.items():
        xs = "; ".join(f"({m[0]:.5f}, {m[1]:.5f})" for m in o["minimizers"])
        st = o["stated"]
        if st is None:  # a problem not in the paper
            lines.append(f"| {name} | {xs} | {o['f']:.6f} | – | – | – | – |")
            continue
        lines.append(f"| {name} | {xs} | {o['f']:.6f} | ({st['x'][0]}, {st['x'][1]}) | {st['f']:.6f} | "
                     f"{st['violation']:.2e} | {'yes' if st['agrees'] else 'no'} |")
    return "\n".join(lines) + "\n"
