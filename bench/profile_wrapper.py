"""Where the harmonic actor step's time goes, piece by piece, on bench/harmonic.py's SAC-style actor step.

The paper's actor (3x256 GELU, tanh-Gaussian head) with frozen 3x256 reward and cost critics, batch 256:
the losses' forward, then the pieces of ``HarmonicGradientOptimizerWrapper.backward`` as it runs them (the walk
of the cost loss's graph, the two gradient passes, the Gram scalars, the solve, the write into ``.grad``), the
Adam step, and for comparison the plain Lagrangian step's one backward.

    python bench/profile_wrapper.py [--calls 100]

The last line is a JSON object of milliseconds per piece.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from harmonic import sac_actor_step  # bench/harmonic.py's actor step
from hcrl_torchrl import HarmonicGradientOptimizerWrapper
from hcrl_torchrl.harmonic import gram_sum, harmonic_weights
from hcrl_torchrl.optim import _add_combination, _reached_leaves, _unseeded


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100)
    args = parser.parse_args()
    actor, losses, lam = sac_actor_step()
    params = list(actor.parameters())
    wrapper = HarmonicGradientOptimizerWrapper(torch.optim.Adam(params, lr=1e-4))
    totals: dict[str, float] = {}

    def clock(name: str, start: float) -> float:
        now = time.perf_counter()
        totals[name] = totals.get(name, 0.0) + now - start
        return now

    for call in range(args.calls + 5):  # the wrapper's pieces in turn, as backward() runs them; then a plain step
        if call == 5:
            totals.clear()  # warm-up
        t = time.perf_counter()
        loss_r, loss_c = losses()
        t = clock("forward", t)
        reached_c = _reached_leaves(loss_c)
        t = clock("graph_walk", t)
        grads_r = torch.autograd.grad(loss_r, params, retain_graph=True, allow_unused=True)
        t = clock("first_gradient_pass", t)
        grads_c = torch.autograd.grad((_unseeded(loss_r), loss_c), params, allow_unused=True)
        t = clock("second_gradient_pass", t)
        assert all(id(p) in reached_c for p in params)
        with torch.no_grad():
            gram = gram_sum(grads_r, grads_c)
            t = clock("gram", t)
            stats = harmonic_weights(gram, lam, wrapper.rho0, adaptive=True)
            t = clock("solve", t)
            for p in params:
                p.grad = None
            _add_combination(params, list(grads_r), list(grads_c), stats.w_r, stats.w_c)
            t = clock("write_grad", t)
        wrapper.optimizer.step()
        t = clock("adam_step", t)
        loss_r, loss_c = losses()
        t = time.perf_counter()  # the plain step's forward is the one timed above
        (loss_r + lam * loss_c).backward()
        clock("plain_backward", t)
        for p in params:
            p.grad = None
    pieces = {k: v / args.calls * 1e3 for k, v in totals.items()}
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {sum(p.numel() for p in params):,d} "
          f"actor parameters, batch 256")
    for name, ms in pieces.items():
        print(f"{name:28s} {ms:8.3f} ms")
    print(json.dumps({k: round(v, 3) for k, v in pieces.items()}))


if __name__ == "__main__":
    main()
