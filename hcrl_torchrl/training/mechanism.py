"""What the harmonic step reduced to in a run, from the statistics the wrapper logs (issue 26, item 5).

Per logged batch the runs record the means of the wrapper's ``alpha`` (a*), ``cos`` (cos(g_r, g_c)), ``rho``,
``norm_ratio`` (||h|| / ||g_hat||), ``dot_r`` (<g_r, h>) and ``dot_c`` (<g_c, h>), and the multiplier
``lagrange``. The step is h = g_hat + R d / ||d||, d = a* g_r + (1 - a*) g_c, R = rho ||g_hat||, g_hat = g_r +
lambda g_c; as a weighted sum, h = w_r g_r + w_c g_c with w_r = 1 + R a* / ||d|| and w_c = lambda + R (1 - a*) /
||d||, so the harmonic actor moves as a Lagrangian one would with the multiplier ``lambda_eff = w_c / w_r``.
The gradients' norm ratio x = ||g_c|| / ||g_r|| is not logged; it is the x for which these formulas give the
logged dot_c / dot_r (found on a log grid), and the logged norm_ratio checks the fit (``fit_error``: batch means
of non-linear statistics, so a few per cent is expected).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .logs import SCALARS, read_scalars

__all__ = ["STATS", "STATS_K", "harmonic_trace", "harmonic_trace_k", "pool", "reconstruct", "step_regime", "summarise",
           "summarise_k"]

STATS = ("alpha", "cos", "rho", "norm_ratio", "dot_r", "dot_c")
_GRID = np.logspace(-4, 4, 4001)
# a batch whose push direction d is g_c's (or g_r's) but for this share stepped along g_c (or g_r)
NEAR_END = 0.05
# a regime is named when this share of the logged batches is in it; below, the batches are called mixed
BINDING_SHARE = 0.9


def harmonic_trace(run_dir) -> dict[str, np.ndarray] | None:
    """The run's logged harmonic statistics and multiplier at the frames all of them were logged (arrays keyed
    ``frames``, :data:`STATS` and ``lagrange``), or None for a run without them (not HLag, or no logs)."""
    series = {k: read_scalars(run_dir, f"harmonic/{k}") for k in STATS} | {"lagrange": read_scalars(run_dir, "lagrange")}
    return _aligned(series)


def _aligned(series: dict) -> dict[str, np.ndarray] | None:
    """``series`` (name -> {frames: value}, or None where a scalar was not logged) at the frames all of them were
    logged: ``frames`` and one array per name; None when one is missing or they share no frame."""
    if any(s is None for s in series.values()):
        return None
    frames = sorted(set.intersection(*(set(s) for s in series.values())))
    if not frames:
        return None
    return {"frames": np.array(frames), **{k: np.array([s[f] for f in frames]) for k, s in series.items()}}


def _model(x: np.ndarray, alpha: float, cos: float, rho: float, lam: float) -> dict[str, np.ndarray]:
    """With ||g_r|| = 1 and ||g_c|| = x: dot_r, dot_c, norm_ratio, w_r, w_c of the step."""
    g_hat = np.sqrt(np.maximum(1 + 2 * lam * x * cos + lam ** 2 * x ** 2, 0.0))
    d = np.sqrt(np.maximum(alpha ** 2 + 2 * alpha * (1 - alpha) * x * cos + (1 - alpha) ** 2 * x ** 2, 1e-300))
    r = rho * g_hat
    w_r, w_c = 1 + r * alpha / d, lam + r * (1 - alpha) / d
    dot_r = w_r + w_c * x * cos  # <g_r, h> with h = w_r g_r + w_c g_c
    dot_c = w_r * x * cos + w_c * x ** 2
    norm = np.sqrt(np.maximum(w_r ** 2 + 2 * w_r * w_c * x * cos + w_c ** 2 * x ** 2, 0.0))
    return {"dot_r": dot_r, "dot_c": dot_c, "norm_ratio": norm / np.maximum(g_hat, 1e-300), "w_r": w_r, "w_c": w_c}


def reconstruct(trace: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per logged batch: ``grad_ratio`` (||g_c|| / ||g_r||), ``lambda_eff`` (w_c / w_r), ``push`` (R (1 - a*) /
    ||d|| / lambda_eff: the share of the cost weight that the trust region adds), ``cost_share`` ((1 - a*)
    ||g_c|| / (a* ||g_r|| + (1 - a*) ||g_c||): how much of the push's direction d is g_c's; a* = 0.01 with
    ||g_c|| = 0.4 ||g_r|| is still a push along g_c) and ``fit_error`` (relative error of the reconstructed
    norm_ratio against the logged one)."""
    out = {k: np.full(len(trace["frames"]), math.nan)
           for k in ("grad_ratio", "lambda_eff", "push", "cost_share", "fit_error")}
    for i in range(len(trace["frames"])):
        alpha, cos, rho, lam = (float(trace[k][i]) for k in ("alpha", "cos", "rho", "lagrange"))
        dot_r, dot_c = float(trace["dot_r"][i]), float(trace["dot_c"][i])
        if not all(map(math.isfinite, (alpha, cos, rho, lam, dot_r, dot_c))) or dot_r == 0:
            continue
        model = _model(_GRID, alpha, cos, rho, lam)
        # the ratio dot_c / dot_r is free of the gradients' common scale: match it
        with np.errstate(divide="ignore", invalid="ignore"):
            mismatch = np.abs(model["dot_c"] / model["dot_r"] - dot_c / dot_r)
        j = int(np.nanargmin(mismatch))
        out["grad_ratio"][i] = _GRID[j]
        out["cost_share"][i] = (1 - alpha) * _GRID[j] / (alpha + (1 - alpha) * _GRID[j])
        out["lambda_eff"][i] = model["w_c"][j] / model["w_r"][j]
        out["push"][i] = (model["w_c"][j] - lam) / model["w_c"][j] if model["w_c"][j] > 0 else math.nan
        logged = float(trace["norm_ratio"][i])
        out["fit_error"][i] = abs(model["norm_ratio"][j] - logged) / logged if logged > 0 else math.nan
    return out


def summarise(trace: dict[str, np.ndarray], rec: dict[str, np.ndarray] | None = None) -> dict[str, float]:
    """The run's step in a few numbers: the share of logged batches at a* = 0 (the cost binding), at a* = 1 (the
    reward binding) and in between; medians (and ranges) of cos, rho, the norm ratio and the multiplier; and the
    median effective multiplier against the logged one. ``rec``: the trace's :func:`reconstruct`, when already
    computed."""
    rec = reconstruct(trace) if rec is None else rec
    alpha = trace["alpha"]
    n = len(alpha)
    med = lambda v: float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan  # noqa: E731
    known = np.isfinite(rec["cost_share"])  # the batches whose ||g_c|| / ||g_r|| was reconstructed
    share = lambda hit: float(np.mean(hit[known])) if known.any() else math.nan  # noqa: E731
    return {
        "batches": n, "alpha0_share": float(np.mean(alpha <= 1e-6)), "alpha1_share": float(np.mean(alpha >= 1 - 1e-6)),
        "push_c_share": share(rec["cost_share"] >= 1 - NEAR_END), "push_r_share": share(rec["cost_share"] <= NEAR_END),
        "cos_median": med(trace["cos"]), "cos_min": float(np.min(trace["cos"])), "cos_max": float(np.max(trace["cos"])),
        "rho_median": med(trace["rho"]), "grad_ratio_median": med(rec["grad_ratio"]),
        "lagrange_median": med(trace["lagrange"]), "lambda_eff_median": med(rec["lambda_eff"]),
        "push_median": med(rec["push"]), "fit_error_median": med(rec["fit_error"]),
    }


def pool(traces: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The logged batches of several runs (a method's seeds on one task) as one trace, for :func:`summarise`."""
    return {k: np.concatenate([t[k] for t in traces]) for k in traces[0]}


# ||g_c|| / ||g_r|| below this: the cost gradient says next to nothing (a cost critic near zero)
VANISHING_RATIO = 0.01


def step_regime(summary: dict[str, float]) -> str:
    """What the harmonic step reduced to, in words, from :func:`summarise`'s figures: the direction of its push
    (h = g_hat + rho ||g_hat|| d / ||d||, d = a* g_r + (1 - a*) g_c; along g_c, whatever ||g_c|| is, when d is
    g_c's but for :data:`NEAR_END` of it, along g_r likewise, else a balanced push: a* interior, both
    first-order improvements equal), the effective multiplier against the learned one (λ_eff ≈ λ: h along
    g_hat, the Lagrangian step lengthened), and whether the cost gradient vanishes."""
    c, r = summary["push_c_share"], summary["push_r_share"]
    if not (math.isfinite(c) and math.isfinite(r)):
        direction = "direction unknown (no batch reconstructed)"
    elif c >= BINDING_SHARE:
        direction = "fixed-size push along g_c"
    elif r >= BINDING_SHARE:
        direction = "fixed-size push along g_r"
    elif c + r <= 1 - BINDING_SHARE:
        direction = "balanced push (a* interior)"
    else:
        shares = [f"along {g} in {share:.0%}" for g, share in (("g_c", c), ("g_r", r)) if share > 0]
        direction = f"mixed (push {', '.join(shares)} of batches, else balanced)"
    lam, lam_eff = summary["lagrange_median"], summary["lambda_eff_median"]
    if not (math.isfinite(lam) and math.isfinite(lam_eff)) or lam <= 0:
        weight = "λ_eff unknown"
    elif 2 / 3 <= lam_eff / lam < 3 / 2:
        weight = "λ_eff ≈ λ (h along g_hat)"
    else:
        k = lam_eff / lam
        weight = f"λ_eff ≈ {k:,.0f}× λ" if k >= 10 else f"λ_eff ≈ {k:.2g}× λ"
    ratio = summary["grad_ratio_median"]
    vanishing = f", ‖g_c‖ < {VANISHING_RATIO:g} ‖g_r‖" if math.isfinite(ratio) and ratio < VANISHING_RATIO else ""
    return f"{direction}, {weight}{vanishing}"


# --- K >= 2 cost components ---------------------------------------------------------------------------------
#: what a K-cost run logs per batch (hcrl_torchrl.backward.STAT_NAMES_K): ``alpha`` (a* over the K + 1
#: objectives, reward first) under ``harmonic/alpha/<i>``, ``cos`` (cos(g_r, g_k)), ``dot_c`` (<g_k, h>) and
#: ``lambda_eff`` (w_k / w_r, logged: nothing to reconstruct) under ``harmonic/<name>/<k>``, ``dot_r`` as one
#: file, the multipliers under ``lagrange/<k>``
STATS_K = ("alpha", "cos", "dot_c", "lambda_eff")
#: a* of an objective above this: the objective is among the worst-improved ones the push serves
ACTIVE = 1e-6


def harmonic_trace_k(run_dir) -> dict[str, np.ndarray] | None:
    """A K-cost run's logged harmonic statistics at the frames all of them were logged: ``frames`` [n],
    ``alpha`` [n, K + 1] (reward first), ``cos``, ``dot_c``, ``lambda_eff``, ``lagrange`` [n, K], ``dot_r`` [n];
    None for a run without them (K = 1, not HLag, or no logs)."""
    base = Path(run_dir) / SCALARS
    k = len(list((base / "harmonic" / "alpha").glob("*.csv"))) - 1
    if k < 2:
        return None
    names = {f"alpha/{i}": f"harmonic/alpha/{i}" for i in range(k + 1)}
    names |= {f"{s}/{i}": f"harmonic/{s}/{i}" for s in STATS_K[1:] for i in range(k)}
    names |= {f"lagrange/{i}": f"lagrange/{i}" for i in range(k)} | {"dot_r": "harmonic/dot_r"}
    flat = _aligned({key: read_scalars(run_dir, name) for key, name in names.items()})
    if flat is None:
        return None
    out = {"frames": flat["frames"], "dot_r": flat["dot_r"]}
    for stat, width in (("alpha", k + 1), *((s, k) for s in (*STATS_K[1:], "lagrange"))):
        out[stat] = np.stack([flat[f"{stat}/{i}"] for i in range(width)], axis=1)
    return out


def summarise_k(trace: dict[str, np.ndarray]) -> dict[str, object]:
    """A K-cost run's step in a few numbers, per objective (lists, reward first where K + 1 long): ``alpha_mean``
    (the mean share of each objective in the push direction d = sum_i a*_i g_i), ``active_share`` (the share of
    batches whose a*_i > 0: the objective was among the worst-improved ones the push serves), ``lead_share``
    (the share of batches in which it has the largest a*); per cost, medians of cos(g_r, g_k), of the learned
    multiplier and of the effective one w_k / w_r, and ``improvement`` (median <g_k, h> / <g_r, h>)."""
    alpha, n = trace["alpha"], len(trace["frames"])
    lead = np.argmax(alpha, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        improvement = trace["dot_c"] / trace["dot_r"][:, None]
    med = lambda v: [float(np.nanmedian(c)) if np.isfinite(c).any() else math.nan for c in v.T]  # noqa: E731
    return {"batches": n, "alpha_mean": [float(a) for a in np.nanmean(alpha, axis=0)],
            "active_share": [float(a) for a in np.mean(alpha > ACTIVE, axis=0)],
            "lead_share": [float(np.mean(lead == i)) for i in range(alpha.shape[1])],
            "cos_median": med(trace["cos"]), "lagrange_median": med(trace["lagrange"]),
            "lambda_eff_median": med(trace["lambda_eff"]), "improvement_median": med(improvement)}
