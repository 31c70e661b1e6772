"""Benchmark the K-constraint harmonic step: the wrapper step with K = 2 cost losses against its own floor.

1. One K-cost solve (``harmonic_weights_k`` on a [K+1, K+1] CPU Gram) on its host path, Python float64 scalars
   (what a single CPU solve takes) against the float64 tensor path (what the device and batched solves take), K = 1..4, and the
   two-objective closed form for scale.
2. One HarmonicGradientOptimizerWrapper step on bench.micro.harmonic's workload (the paper's actor, 3x256 GELU,
   tanh-Gaussian head, frozen 3x256 critics, batch 256, Adam: ``bench.common.workloads.sac_actor_step``) for K = 1
   (that workload itself) and K = 2 (on the same actor, critics and observations, its cost and a second frozen
   cost critic's plus the action energy, as one (2,) cost vector with a (2,) multiplier), each against its
   floor: the K + 1 gradient passes any step that needs the gradients apart pays, then g_r + sum_k lambda_k g_k
   into ``.grad`` and the Adam step, with no Gram, solve or graph walk. The plain Lagrangian step
   ``(L_r + lambda . L_c).backward(); step()`` beside them for reference.

All six steps run interleaved (``bench.common.timing.interleave``, shuffled order each round); each figure is the
median over the rounds, so the K = 1 and K = 2 ratios come from the same minutes of the same machine.

    python -m bench.micro.harmonic_k [--quick]

The last line printed is a JSON object with the headline figures (``k2_over_floor`` is issue 40's acceptance:
<= 1.10).
"""

from __future__ import annotations

import argparse
import json

import torch

from bench.common.timing import interleave, per_call
from bench.common.workloads import sac_actor_step
from hcrl_torchrl import HarmonicGradientOptimizerWrapper
from hcrl_torchrl.harmonic import _weights_k_tensor, gram, gram_matrix, harmonic_weights, harmonic_weights_k


def bench_solve(repeats):
    gen = torch.Generator().manual_seed(0)
    rows = {}
    for k in (1, 2, 3, 4):
        g_r = torch.randn(1000, generator=gen)
        g_c = -0.3 * g_r + torch.randn(k, 1000, generator=gen)
        mat, lam = gram_matrix(g_r, g_c), torch.rand(k, generator=gen)
        calls = {"host": lambda: harmonic_weights_k(mat, lam, 0.9, adaptive=True),
                 "tensor": lambda: _weights_k_tensor(mat, lam, 0.9, True)}
        if k == 1:
            pair = gram(g_r, g_c[0])
            calls["closed_form"] = lambda: harmonic_weights(pair, float(lam), 0.9, adaptive=True)
        med = interleave({name: per_call(fn, 50) for name, fn in calls.items()}, repeats).medians()
        rows[k] = {name: value * 1e3 for name, value in med.items()}
        extra = f", two-objective closed form {rows[k]['closed_form']:.4f} ms" if k == 1 else ""
        print(f"K={k}: one solve, host path {rows[k]['host']:.4f} ms, tensor path {rows[k]['tensor']:.4f} ms "
              f"({rows[k]['tensor'] / rows[k]['host']:.1f}x){extra}")
    return rows


def workload(batch=256):
    """(actor, losses1, losses2, lam2): ``sac_actor_step`` (``losses1()``: bench.micro.harmonic's reward and cost
    actor losses) and its ``two_costs`` variant on the same actor (``losses2()``: a (2,) vector of cost losses)."""
    return sac_actor_step(batch=batch, two_costs=True)


def bench_wrapper(repeats, batch=256):
    actor, losses1, losses2, lam2 = workload(batch)
    params = list(actor.parameters())
    lam1 = lam2[0]
    adam = lambda: torch.optim.Adam(params, lr=1e-4)  # noqa: E731
    opts = {name: adam() for name in ("plain1", "floor1", "plain2", "floor2")}
    wrappers = {k: HarmonicGradientOptimizerWrapper(adam(), cost_key="objective_cost") for k in (1, 2)}
    seeds = torch.eye(2).unbind(0)

    def plain(k):
        opt = opts[f"plain{k}"]

        def step():
            loss_r, costs = losses1() if k == 1 else losses2()
            opt.zero_grad()
            (loss_r + (lam1 * costs if k == 1 else (lam2 * costs).sum())).backward()
            opt.step()
        return step

    def floor(k):
        """The K + 1 gradient passes (the last one frees the graph), g_r + sum_k lambda_k g_k into .grad, the step."""
        opt = opts[f"floor{k}"]

        def step():
            loss_r, costs = losses1() if k == 1 else losses2()
            opt.zero_grad()
            g_r = list(torch.autograd.grad(loss_r, params, retain_graph=True))
            if k == 1:
                torch._foreach_add_(g_r, list(torch.autograd.grad(costs, params)), alpha=float(lam1))
            else:
                g_1 = torch.autograd.grad(costs, params, grad_outputs=seeds[0], retain_graph=True)
                g_2 = torch.autograd.grad(costs, params, grad_outputs=seeds[1])
                torch._foreach_add_(g_r, list(g_1), alpha=float(lam2[0]))
                torch._foreach_add_(g_r, list(g_2), alpha=float(lam2[1]))
            for p, g in zip(params, g_r):
                p.grad = g
            opt.step()
        return step

    def harmonic(k):
        wrapper = wrappers[k]

        def step():
            loss_r, costs = losses1() if k == 1 else losses2()
            wrapper.zero_grad()
            if k == 1:  # the one-cost step, a scalar cost and a scalar multiplier, as bench.micro.harmonic times it
                wrapper.step({"loss_actor": loss_r, "objective_cost": costs, "lagrange": lam1})
            else:
                wrapper.step({"loss_actor": loss_r, "objective_cost": costs, "lagrange": lam2})
        return step

    variants = {f"{kind}{k}": per_call(make(k), 20) for k in (1, 2)
                for kind, make in (("plain", plain), ("floor", floor), ("harmonic", harmonic))}
    med = interleave(variants, repeats).medians()
    n_params = sum(p.numel() for p in params)
    for k in (1, 2):
        h, f, p = med[f"harmonic{k}"], med[f"floor{k}"], med[f"plain{k}"]
        print(f"K={k} (actor {n_params:,d} params, batch {batch}): harmonic step {h * 1e3:.3f} ms, floor "
              f"({k + 1} gradient passes, no harmonic work) {f * 1e3:.3f} ms, plain Lagrangian step {p * 1e3:.3f} ms: "
              f"harmonic / floor {h / f:.3f}x, harmonic / plain {h / p:.3f}x")
    stats = wrappers[2].last_stats
    print("K=2 last stats: " + ", ".join(f"{name} {[round(x, 4) for x in v.reshape(-1).tolist()]}"
                                          for name, v in stats.items()))
    return med


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    solve = bench_solve(repeats=3 if args.quick else 9)
    med = bench_wrapper(repeats=3 if args.quick else 31)  # 31 rounds: the step ratios are medians of noisy rounds
    print(json.dumps({
        "k2_over_floor": round(med["harmonic2"] / med["floor2"], 3),
        "k1_over_floor": round(med["harmonic1"] / med["floor1"], 3),
        "k2_over_plain": round(med["harmonic2"] / med["plain2"], 3),
        "k1_over_plain": round(med["harmonic1"] / med["plain1"], 3),
        "floor2_over_floor1": round(med["floor2"] / med["floor1"], 3),
        "step_ms": {name: round(value * 1e3, 3) for name, value in med.items()},
        "solve_ms_host": {str(k): round(row["host"], 4) for k, row in solve.items()},
        "solve_ms_tensor": {str(k): round(row["tensor"], 4) for k, row in solve.items()},
        "solve_ms_closed_form_k1": round(solve[1]["closed_form"], 4),
    }))


if __name__ == "__main__":
    main()
