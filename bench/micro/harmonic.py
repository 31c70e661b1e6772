"""Benchmark the harmonic gradient: closed form vs an iterative dual solve, and the wrapper's step cost.

1. Solve time against parameter count for the closed form (three float64 dot products plus scalar tensor
   arithmetic on the device) and for the way reference CAGrad code solves the same dual: the Gram matrix
   read back to the host, then a bounded scalar minimisation (scipy) of F(a) = <d(a), g_hat> + R ||d(a)||.
   Both include the Gram computation and assembling h, so the ratio is what a training step would see.
2. The solve (Gram scalars and weights) against reading both gradients once (one float32 dot product),
   and assembling h against assembling g_r + lambda g_c, n = 1e5, 1e6, 1e7.
3. Both gradients of the actor by two backward passes against one batched (vmap) backward, batch 64 to 2,048.
4. One HarmonicGradientOptimizerWrapper step against ``(L_r + lambda L_c).backward(); optimizer.step()`` on
   the paper's actor (3x256 GELU MLP, tanh-Gaussian head) with frozen reward and cost critics (3x256), batch
   256, Adam; the two losses share the actor forward. Beside them the floor of any step that needs both
   gradients apart: the two gradient passes and ``g_r + lambda g_c`` into ``.grad``, without the harmonic work.

Within each row the variants run interleaved (``bench.common.timing.interleave``: every variant once per
round, in a shuffled order); each figure is the median over the rounds.

    python -m bench.micro.harmonic [--quick]

The last line printed is a JSON object with the headline figures.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import torch
from scipy.optimize import minimize_scalar

from bench.common.timing import interleave, per_call
from bench.common.workloads import mlp, plain_step, sac_actor_step
from hcrl_torchrl import HarmonicGradientOptimizerWrapper, harmonic_gradient
from hcrl_torchrl.harmonic import combine, gram, harmonic_weights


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
        med = interleave({"closed": per_call(lambda: harmonic_gradient(g_r, g_c, lam, rho), inner, warmup=False),
                          "iterative": per_call(lambda: iterative_harmonic(g_r, g_c, lam, rho), inner, warmup=False)},
                         repeats, warmup=1).medians()
        t_closed, t_iter = med["closed"], med["iterative"]
        rows.append({"n": n, "closed_ms": t_closed * 1e3, "iterative_ms": t_iter * 1e3,
                     "speedup": t_iter / t_closed, "rel_diff": agree})
        print(f"n={n:>9,d}  closed {t_closed * 1e3:9.4f} ms  iterative {t_iter * 1e3:9.4f} ms  "
              f"speedup {t_iter / t_closed:6.2f}x  |h_closed - h_iter| / |h| = {agree:.1e}")
    return rows


def bench_solve_vs_read(sizes, repeats):
    """The harmonic solve against reading both gradients once (one float32 dot product <g_r, g_c>, the least
    any method combining two gradients must pay), and assembling h against assembling the Lagrangian
    direction g_r + lambda g_c (which every Lagrangian step writes too)."""
    rows = []
    gen = torch.Generator().manual_seed(1)
    for n in sizes:
        g_r = torch.randn(n, generator=gen)
        g_c = -0.5 * g_r + torch.randn(n, generator=gen)
        inner = max(1, int(2e6 // n))
        stats = harmonic_weights(gram(g_r, g_c), 0.8, 0.7)
        calls = {"solve": lambda: harmonic_weights(gram(g_r, g_c), 0.8, 0.7), "dot": lambda: torch.dot(g_r, g_c),
                 "h": lambda: combine(stats.w_r, stats.w_c, g_r, g_c),
                 "ghat": lambda: torch.add(g_r, g_c, alpha=0.8),
                 "all": lambda: harmonic_gradient(g_r, g_c, 0.8, 0.7)}
        med = interleave({k: per_call(fn, inner, warmup=False) for k, fn in calls.items()}, repeats,
                         warmup=1).medians()
        t_solve, t_read, t_h, t_ghat, t_all = (med[k] for k in calls)
        rows.append({"n": n, "solve_ms": t_solve * 1e3, "dot_ms": t_read * 1e3, "ratio": t_solve / t_read,
                     "assemble_h_ms": t_h * 1e3, "assemble_ghat_ms": t_ghat * 1e3, "harmonic_gradient_ms": t_all * 1e3})
        print(f"n={n:>9,d}  solve (Gram + weights) {t_solve * 1e3:8.4f} ms  one dot product {t_read * 1e3:8.4f} ms  "
              f"ratio {t_solve / t_read:5.1f}x | h {t_h * 1e3:8.4f} ms  g_r + lambda g_c {t_ghat * 1e3:8.4f} ms | "
              f"harmonic_gradient {t_all * 1e3:8.4f} ms")
    return rows


def bench_backward_modes(batches, repeats):
    """Both gradients of the paper's actor (3x256 GELU) by two backward passes against one vmap'd batched
    backward, by batch size (PPO's minibatch 64, SAC's batch 256, a 2,048 full batch): the measurement behind
    the wrapper's ``backward="auto"`` choice on this device."""
    torch.manual_seed(2)
    actor = mlp(17, 12)
    params = list(actor.parameters())
    rows = []
    for batch in batches:
        obs, cot = torch.randn(batch, 17), torch.randn(2, batch, 12)

        def two_passes():
            out = actor(obs)
            torch.autograd.grad(out, params, cot[0], retain_graph=True)
            torch.autograd.grad(out, params, cot[1])

        def batched():
            torch.autograd.grad(actor(obs), params, cot, is_grads_batched=True)

        med = interleave({"two_passes": per_call(two_passes, 10), "batched": per_call(batched, 10)}, repeats).medians()
        seq, vmap = med["two_passes"], med["batched"]
        rows.append({"batch": batch, "two_passes_ms": seq * 1e3, "batched_ms": vmap * 1e3, "batched_over_two": vmap / seq})
        print(f"batch {batch:5d}: forward + two backward passes {seq * 1e3:8.3f} ms, forward + one batched (vmap) "
              f"backward {vmap * 1e3:8.3f} ms ({vmap / seq:.2f}x)")
    return rows


def bench_wrapper(repeats, batch=256):
    actor, losses, lam = sac_actor_step(batch=batch)
    plain_opt = torch.optim.Adam(actor.parameters(), lr=1e-4)
    wrappers = {mode: HarmonicGradientOptimizerWrapper(torch.optim.Adam(actor.parameters(), lr=1e-4), backward=mode)
                for mode in ("auto", "batched")}

    params = list(actor.parameters())

    def floor_step():
        """The least any step that needs g_r and g_c apart pays here: both gradient passes (as the wrapper's
        sequential mode makes them), then g_r + lambda g_c into .grad with no Gram, solve or graph walk."""
        loss_r, loss_c = losses()
        plain_opt.zero_grad()
        g_r = torch.autograd.grad(loss_r, params, retain_graph=True)
        g_c = torch.autograd.grad(loss_c, params)
        torch._foreach_add_(list(g_r), list(g_c), alpha=float(lam))
        for p, g in zip(params, g_r):
            p.grad = g
        plain_opt.step()

    def harmonic_step(mode):
        loss_r, loss_c = losses()
        wrappers[mode].zero_grad()  # the wrapper adds h to .grad, as backward() does: zeroed like the plain step
        wrappers[mode].step({"loss_actor": loss_r, "loss_actor_cost": loss_c, "lagrange": lam})

    # interleaved, so that machine noise hits all four alike
    results = interleave({"plain": per_call(plain_step(losses, lam, plain_opt), 20),
                          "floor": per_call(floor_step, 20), "auto": per_call(lambda: harmonic_step("auto"), 20),
                          "batched": per_call(lambda: harmonic_step("batched"), 20)}, repeats).medians()
    n_params = sum(p.numel() for p in actor.parameters())
    print(f"actor {n_params:,d} params, batch {batch}: plain {results['plain'] * 1e3:.3f} ms, "
          f"harmonic (default backward='auto', sequential on CPU) {results['auto'] * 1e3:.3f} ms "
          f"({results['auto'] / results['plain']:.3f}x), batched {results['batched'] * 1e3:.3f} ms "
          f"({results['batched'] / results['plain']:.3f}x); two gradient passes and no harmonic work "
          f"{results['floor'] * 1e3:.3f} ms ({results['floor'] / results['plain']:.3f}x, the floor of the two-pass step)")
    return results


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats (a smoke run)")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, numpy {np.__version__}")
    sizes = [10**3, 10**4, 10**5, 10**6] + ([] if args.quick else [10**7])
    solve = bench_solve(sizes, repeats=3 if args.quick else 7)
    read = bench_solve_vs_read([10**5, 10**6] + ([] if args.quick else [10**7]), repeats=3 if args.quick else 7)
    modes = bench_backward_modes([64, 256, 2048], repeats=3 if args.quick else 7)
    step = bench_wrapper(repeats=3 if args.quick else 15)
    by_n = {row["n"]: row for row in solve}
    print(json.dumps({
        "solve_speedup_vs_iterative_1e6": round(by_n[10**6]["speedup"], 3),
        "solve_speedup_vs_iterative_1e3": round(by_n[10**3]["speedup"], 3),
        "wrapper_step_ratio": round(step["auto"] / step["plain"], 3),
        "wrapper_step_ratio_batched": round(step["batched"] / step["plain"], 3),
        "two_pass_floor_ratio": round(step["floor"] / step["plain"], 3),
        "solve_over_one_dot": {f"{row['n']:.0e}": round(row["ratio"], 2) for row in read},
        "h_over_ghat": {f"{row['n']:.0e}": round(row["assemble_h_ms"] / row["assemble_ghat_ms"], 2) for row in read},
        "batched_over_two_passes": {str(row["batch"]): round(row["batched_over_two"], 2) for row in modes},
    }))


if __name__ == "__main__":
    main()
