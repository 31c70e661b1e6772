"""Where the harmonic actor step's time goes, piece by piece, on bench/harmonic.py's SAC-style actor step.

The paper's actor (3x256 GELU, tanh-Gaussian head) with frozen 3x256 reward and cost critics, batch 256:
the losses' forward, ``HarmonicGradientOptimizerWrapper.backward`` as a whole and its pieces, timed where the
wrapper calls them (the walk of the cost loss's graph, the two gradient passes, the Gram scalars, the solve,
the write into ``.grad``), the Adam step, and for comparison the plain Lagrangian step's one backward.

    python bench/profile_wrapper.py [--calls 100]

The last line is a JSON object of milliseconds per piece.
"""

from __future__ import annotations

import argparse
import json

import torch

from _timing import Clock
from harmonic import sac_actor_step  # bench/harmonic.py's actor step
from hcrl_torchrl import HarmonicGradientOptimizerWrapper, optim


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100)
    args = parser.parse_args()
    actor, losses, lam = sac_actor_step()
    params = list(actor.parameters())
    wrapper = HarmonicGradientOptimizerWrapper(torch.optim.Adam(params, lr=1e-4))
    clock = Clock()
    # the wrapper's own code, timed where it calls its pieces (nothing re-implemented here)
    restores = [clock.wrap(torch.autograd, "grad", ("first_gradient_pass", "second_gradient_pass")),
                *(clock.wrap(optim, attribute, name) for attribute, name in (
                    ("_reached_leaves", "graph_walk"), ("gram_sum", "gram"), ("harmonic_weights", "solve"),
                    ("_add_combination", "write_grad")))]
    try:
        for call in range(args.calls + 5):
            if call == 5:
                clock.totals.clear()  # warm-up
            with clock.piece("forward"):
                loss_r, loss_c = losses()
            wrapper.zero_grad()
            with clock.piece("harmonic_backward"):
                wrapper.backward({"loss_actor": loss_r, "loss_actor_cost": loss_c, "lagrange": lam})
            with clock.piece("adam_step"):
                wrapper.optimizer.step()
            loss_r, loss_c = losses()  # the plain Lagrangian step's backward, on a forward like the one above
            wrapper.zero_grad()
            with clock.piece("plain_backward"):
                (loss_r + lam * loss_c).backward()
    finally:
        for restore in restores:
            restore()
    pieces = clock.per_call_ms(args.calls)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {sum(p.numel() for p in params):,d} "
          f"actor parameters, batch 256")
    for name, ms in pieces.items():
        print(f"{name:28s} {ms:8.3f} ms")
    print(json.dumps(pieces))


if __name__ == "__main__":
    main()
