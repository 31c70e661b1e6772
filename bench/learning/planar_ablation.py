"""Why H-Lag converges more slowly than the paper's Table 1 says: H-Lag variants on the planar protocol.

Same starts, budget, step sizes and multiplier as `sota-implementations/planar.py`; only the primal direction
of hlag changes:

- rho0 in {0.1, 0.5, 0.9} with the adaptive rho, and rho0 = 0.9 fixed;
- ``argmax``: the paper's Eq. (3) taken literally (alpha* = argmax F, an endpoint), a wrong solution of
  Eq. (1) (docs/harmonic_gradient.md) but possibly what produced the paper's numbers;
- ``violation``: the cost objective is the violation max(c, 0), so a feasible point gets the plain
  Lagrangian step (for the equality problem |c| is always positive, so this equals hlag there).

    python -m bench.learning.planar_ablation [--seeds 100] [--iterations 3000]

The last line is a JSON object {problem: {variant: [success_rate, mean_iterations]}}.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace

import torch

from hcrl_torchrl.harmonic import batched_gram, harmonic_weights
from hcrl_torchrl.planar import PROBLEMS, Protocol, certify, run_method, score, starting_points


def argmax_direction(rho0):
    """h = g_hat + R d/||d|| with d the endpoint (g_r or g_c) maximising F, adaptive rho as in hlag."""

    def direction(grad_f, grad_c, c, lam):
        g = batched_gram(grad_f, grad_c)
        g_rr, g_rc, g_cc = g.unbind(-1)
        cos = g_rc / (g_rr * g_cc).sqrt().clamp(min=1e-300)
        rho = rho0 * ((1 - cos.clamp(-1, 1)) / 2).sqrt()
        g_hat = grad_f + lam.unsqueeze(-1) * grad_c
        radius = rho * g_hat.norm(dim=-1)
        f0 = (grad_c * g_hat).sum(-1) + radius * g_cc.sqrt()  # F(0): d = g_c
        f1 = (grad_f * g_hat).sum(-1) + radius * g_rr.sqrt()  # F(1): d = g_r
        d = torch.where((f0 >= f1).unsqueeze(-1), grad_c, grad_f)
        return g_hat + radius.unsqueeze(-1) * d / d.norm(dim=-1, keepdim=True).clamp(min=1e-300)

    return direction


def violation_direction(problem, rho0):
    def direction(grad_f, grad_c, c, lam):
        active = (c > 0) if problem.kind == "ineq" else torch.ones_like(c, dtype=torch.bool)
        grad_c = grad_c * active.unsqueeze(-1)
        st = harmonic_weights(batched_gram(grad_f, grad_c), lam, rho0, adaptive=True)
        return st.w_r.unsqueeze(-1) * grad_f + st.w_c.unsqueeze(-1) * grad_c

    return direction


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--iterations", type=int, default=3000)
    args = parser.parse_args()
    base = replace(Protocol(), iterations=args.iterations)
    x0 = starting_points(args.seeds, 0, base.box)
    table = {}
    for name, problem in PROBLEMS.items():
        minimizers = certify(problem, starts_per_axis=25)["minimizers"]
        variants = {
            "lag (reference)": ("lag", base, None),
            "hlag rho0=0.1": ("hlag", replace(base, rho0=0.1), None),
            "hlag rho0=0.5": ("hlag", replace(base, rho0=0.5), None),
            "hlag rho0=0.9 (default)": ("hlag", base, None),
            "hlag rho0=0.9 fixed rho": ("hlag", replace(base, adaptive_rho=False), None),
            "hlag argmax (paper Eq. 3 literal)": ("hlag", base, argmax_direction(base.rho0)),
            "hlag violation-only cost": ("hlag", base, violation_direction(problem, base.rho0)),
        }
        table[name] = {}
        for label, (method, protocol, direction) in variants.items():
            out = run_method(problem, method, x0, protocol, direction=direction)
            s = score(problem, out["path"], minimizers, protocol)
            ratio = out.get("norm_ratio")
            tail = max(1, args.iterations // 10)
            final_ratio = float(torch.nanmedian(ratio[-tail:])) if ratio is not None and direction is None else math.nan
            table[name][label] = [round(s["success_rate"], 3), round(s["mean_iterations"], 1)]
            print(f"{name:11s} {label:36s} success {100 * s['success_rate']:5.1f}%  "
                  f"iterations {s['mean_iterations']:7.1f}  median final ||h||/||g_hat|| {final_ratio:.3f}")
    print(json.dumps(table))


if __name__ == "__main__":
    main()
