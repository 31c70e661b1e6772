"""Benchmark the harmonic gradient: closed form vs an iterative dual solve, and the wrapper's step cost.

1. Solve time against parameter count for the closed form (three float64 dot products plus scalar tensor
   arithmetic on the device) and for the way reference CAGrad code solves the same dual: the Gram matrix
   read back to the host, then a bounded scalar minimisation (scipy) of F(a) = <d(a), g_hat> + R ||d(a)||.
   Both include the Gram computation and assembling h, so the ratio is what a training step would see.
2. The solve against reading both gradients once (one float32 dot product), n = 1e5, 1e6, 1e7.
3. One HarmonicGradientOptimizerWrapper step against ``(L_r + lambda L_c).backward(); optimizer.step()`` on
   the paper's actor (3x256 GELU MLP, tanh-Gaussian head) with frozen reward and cost critics (3x256), batch
   256, Adam; the two losses share the actor forward.

    python bench/harmonic.py [--quick]

The last line printed is a JSON object with the headline figures.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics

import numpy as np
import torch
from scipy.optimize import minimize_scalar
from torch import nn

from _timing import median_time
from hcrl_torchrl import HarmonicGradientOptimizerWrapper, harmonic_gradient
from hcrl_torchrl.harmonic import gram


def iterative_harmonic(g_r, g_c, lam, rho):
    """Reference-style solve: Gram on the host, scipy bounded minimisation of the dual, h on the device."""
    g = gram(g_r, g_c).cpu().numpy()  # host synchronisation, as in reference CAGrad code
    g_rr, g_rc, g_cc = g
    radius = rho * math.sqrt(max(g_rr + 2 * lam * g_rc + lam * lam * g_cc, 0.0))

    def dual(alpha):
        d_ghat = alpha * (g_rr + lam * g_rc) + (1 - alpha) * (g_rc + lam * g_cc)
        d_sq = alpha * alpha * g_rr + 2 * alpha * (1 - alpha) * g_rc + (1 - alpha) ** 2 * g_cc
        return d_ghat + radius * math.sqrt(max(d_sq, 0.0))

    alpha = minimize_scalar(dual, bounds=(0.0, 1.0), method="bounded", options={"maxiter": 20}).x
    d = alpha * g_r + (1 - alpha) * g_c
    return g_r + lam * g_c + radius * d / d.norm()


def bench_solve(sizes, repeats):
    rows = []
    gen = torch.Generator().manual_seed(0)
    for n in sizes:
        g_r = torch.randn(n, generator=gen)
        g_c = -0.5 * g_r + torch.randn(n, generator=gen)  # conflicting gradients: an interior a*
        lam, rho = 0.8, 0.7
        h_closed = harmonic_gradient(g_r, g_c, lam, rho)
        h_iter = iterative_harmonic(g_r, g_c, lam, rho)
        agree = float((h_closed - h_iter).norm() / h_closed.norm())
        inner = max(1, int(2e6 // n))
        t_closed = median_time(lambda: harmonic_gradient(g_r, g_c, lam, rho), repeats, inner)
        t_iter = median_time(lambda: iterative_harmonic(g_r, g_c, lam, rho), repeats, inner)
        rows.append({"n": n, "closed_ms": t_closed * 1e3, "iterative_ms": t_iter * 1e3,
                     "speedup": t_iter / t_closed, "rel_diff": agree})
        print(f"n={n:>9,d}  closed {t_closed * 1e3:9.4f} ms  iterative {t_iter * 1e3:9.4f} ms  "
              f"speedup {t_iter / t_closed:6.2f}x  |h_closed - h_iter| / |h| = {agree:.1e}")
    return rows


def bench_solve_vs_read(sizes, repeats):
    """The closed-form solve (Gram scalars, weights, h) against reading both gradients once: one dot
    product <g_r, g_c> in float32, the least any method combining two gradients must pay."""
    rows = []
    gen = torch.Generator().manual_seed(1)
    for n in sizes:
        g_r = torch.randn(n, generator=gen)
        g_c = -0.5 * g_r + torch.randn(n, generator=gen)
        inner = max(1, int(2e6 // n))
        t_solve = median_time(lambda: harmonic_gradient(g_r, g_c, 0.8, 0.7), repeats, inner)
        t_read = median_time(lambda: torch.dot(g_r, g_c), repeats, inner)
        rows.append({"n": n, "solve_ms": t_solve * 1e3, "dot_ms": t_read * 1e3, "ratio": t_solve / t_read})
        print(f"n={n:>9,d}  solve {t_solve * 1e3:9.4f} ms  one dot product {t_read * 1e3:9.4f} ms  "
              f"ratio {t_solve / t_read:6.1f}x")
    return rows


def mlp(n_in, n_out, width=256, depth=3):
    layers, size = [], n_in
    for _ in range(depth):
        layers += [nn.Linear(size, width), nn.GELU()]
        size = width
    return nn.Sequential(*layers, nn.Linear(size, n_out))


def sac_actor_step(obs_dim=17, act_dim=6, batch=256):
    """(actor, losses, lambda): the paper's actor with frozen 3x256 reward and cost critics; ``losses()`` gives
    SAC's reward and cost actor losses on one reparametrised action (the two losses share the forward)."""
    torch.manual_seed(0)
    actor = mlp(obs_dim, 2 * act_dim)
    q_r, q_c = mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
    for p in [*q_r.parameters(), *q_c.parameters()]:
        p.requires_grad_(False)  # the critics are frozen during the actor update, as in SAC
    obs = torch.randn(batch, obs_dim)
    lam, alpha = torch.tensor(0.5), 0.2

    def losses():
        loc, log_std = actor(obs).chunk(2, -1)
        std = log_std.clamp(-20, 0.5).exp()
        pre = loc + std * torch.randn_like(loc)
        act = torch.tanh(pre)
        log_prob = (torch.distributions.Normal(loc, std).log_prob(pre) - torch.log1p(-act.pow(2) + 1e-6)).sum(-1)
        sa = torch.cat([obs, act], -1)
        return (alpha * log_prob - q_r(sa).squeeze(-1)).mean(), q_c(sa).squeeze(-1).mean()

    return actor, losses, lam


def bench_wrapper(repeats, batch=256):
    actor, losses, lam = sac_actor_step(batch=batch)
    plain_opt = torch.optim.Adam(actor.parameters(), lr=1e-4)

    def plain_step():
        loss_r, loss_c = losses()
        plain_opt.zero_grad()
        (loss_r + lam * loss_c).backward()
        plain_opt.step()

    results = {}
    wrappers = {mode: HarmonicGradientOptimizerWrapper(torch.optim.Adam(actor.parameters(), lr=1e-4), backward=mode)
                for mode in ("auto", "batched")}

    def harmonic_step(mode):
        loss_r, loss_c = losses()
        wrappers[mode].zero_grad()  # the wrapper adds h to .grad, as backward() does: zeroed like the plain step
        wrappers[mode].step({"loss_actor": loss_r, "loss_actor_cost": loss_c, "lagrange": lam})

    # interleave the three so that machine noise hits all of them alike
    samples = {"plain": [], "auto": [], "batched": []}
    for _ in range(repeats):
        samples["plain"].append(median_time(plain_step, 1, 20))
        samples["auto"].append(median_time(lambda: harmonic_step("auto"), 1, 20))
        samples["batched"].append(median_time(lambda: harmonic_step("batched"), 1, 20))
    for key, values in samples.items():
        results[key] = statistics.median(values)
    n_params = sum(p.numel() for p in actor.parameters())
    print(f"actor {n_params:,d} params, batch {batch}: plain {results['plain'] * 1e3:.3f} ms, "
          f"harmonic (default backward='auto', sequential on CPU) {results['auto'] * 1e3:.3f} ms "
          f"({results['auto'] / results['plain']:.3f}x), batched {results['batched'] * 1e3:.3f} ms "
          f"({results['batched'] / results['plain']:.3f}x)")
    return results


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats (a smoke run)")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, numpy {np.__version__}")
    sizes = [10**3, 10**4, 10**5, 10**6] + ([] if args.quick else [10**7])
    solve = bench_solve(sizes, repeats=3 if args.quick else 7)
    read = bench_solve_vs_read([10**5, 10**6] + ([] if args.quick else [10**7]), repeats=3 if args.quick else 7)
    step = bench_wrapper(repeats=3 if args.quick else 15)
    by_n = {row["n"]: row for row in solve}
    print(json.dumps({
        "solve_speedup_vs_iterative_1e6": round(by_n[10**6]["speedup"], 3),
        "solve_speedup_vs_iterative_1e3": round(by_n[10**3]["speedup"], 3),
        "wrapper_step_ratio": round(step["auto"] / step["plain"], 3),
        "wrapper_step_ratio_batched": round(step["batched"] / step["plain"], 3),
        "solve_over_one_dot": {f"{row['n']:.0e}": round(row["ratio"], 2) for row in read},
    }))


if __name__ == "__main__":
    main()
