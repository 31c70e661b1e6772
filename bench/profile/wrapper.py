"""Where the harmonic actor step's time goes, piece by piece, on the SAC-style actor step bench.micro.harmonic
times (``bench.common.workloads.sac_actor_step``).

The paper's actor (3x256 GELU, tanh-Gaussian head) with frozen 3x256 reward and cost critics, batch 256:
the losses' forward, ``HarmonicGradientOptimizerWrapper.backward`` as a whole and its pieces, timed where
``hcrl_torchrl.backward`` calls them (the walk of the cost loss's graph ``_reached_leaves``, the two gradient
passes ``torch.autograd.grad``, the write step ``_write_combined`` and inside it the Gram scalars ``gram_sum``,
the solve ``harmonic_weights`` and the write into ``.grad`` ``_add_combination``), the Adam step, and for
comparison the plain Lagrangian step's one backward. The harmonic and the plain step alternate
(``bench.common.timing.interleave``), 5 untimed rounds first. It refuses to run (AttributeError) when one of
those names is missing from ``hcrl_torchrl.backward``, and fails (RuntimeError) when one was never called
there: a piece that reads zero because the code moved is not a measurement.

    python -m bench.profile.wrapper [--calls 100] [--costs 2]

``--costs 2``: the K = 2 step bench.micro.harmonic_k times (the same actor with a (2,) vector of cost losses and
multipliers), its pieces the K-cost ones (``_write_combined_k``, ``gram_matrix_lists``, ``harmonic_weights_k``,
``_add_combination_k``) and its three gradient passes (no graph walk: the first cost pass tells the costs' reach).

The last line is a JSON object of milliseconds per piece.
"""

from __future__ import annotations

import argparse
import json

import torch

from bench.common.timing import Clock, interleave, mean_ms, require_attributes
from bench.common.workloads import sac_actor_step
import hcrl_torchrl.backward as backward
from hcrl_torchrl import HarmonicGradientOptimizerWrapper

#: the functions of hcrl_torchrl.backward timed where it calls them, and their pieces' names
PIECES = (("_reached_leaves", "graph_walk"), ("_write_combined", "write_step"), ("gram_sum", "gram"),
          ("harmonic_weights", "solve"), ("_add_combination", "write_grad"))
#: the same for K >= 2 cost losses
PIECES_K = (("_write_combined_k", "write_step"), ("gram_matrix_lists", "gram"),
            ("harmonic_weights_k", "solve"), ("_add_combination_k", "write_grad"))
PASSES = ("first_gradient_pass", "second_gradient_pass", "third_gradient_pass")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100)
    parser.add_argument("--costs", type=int, default=1, choices=[1, 2], help="cost losses K (2: bench.micro.harmonic_k's)")
    args = parser.parse_args()
    pieces_of = PIECES if args.costs == 1 else PIECES_K
    require_attributes(backward, ["harmonic_backward", *(name for name, _ in pieces_of)],
                       "bench.profile.wrapper times the harmonic step's pieces where hcrl_torchrl.backward calls them")
    if args.costs == 1:
        actor, losses, lam = sac_actor_step()
    else:
        actor, _, losses, lam = sac_actor_step(two_costs=True)
    params = list(actor.parameters())
    wrapper = HarmonicGradientOptimizerWrapper(torch.optim.Adam(params, lr=1e-4))
    clock = Clock()
    # the library's own code, timed where it calls its pieces (nothing re-implemented here)
    restores = [clock.wrap(torch.autograd, "grad", PASSES[:args.costs + 1]),
                *(clock.wrap(backward, attribute, name) for attribute, name in pieces_of)]

    def harmonic_step():
        with clock.piece("forward"):
            loss_r, loss_c = losses()
        wrapper.zero_grad()
        with clock.piece("harmonic_backward"):
            wrapper.backward({"loss_actor": loss_r, "loss_actor_cost": loss_c, "lagrange": lam})
        with clock.piece("adam_step"):
            wrapper.optimizer.step()

    def plain_backward():
        loss_r, loss_c = losses()  # the plain Lagrangian step's backward, on a forward like the harmonic one's
        wrapper.zero_grad()
        with clock.piece("plain_backward"):
            (loss_r + (lam * loss_c).sum()).backward()

    try:
        samples = interleave({"harmonic": clock.sampler(harmonic_step), "plain": clock.sampler(plain_backward)},
                             args.calls, order="alternate", warmup=5)
        clock.require_called()
    finally:
        for restore in restores:
            restore()
    pieces = mean_ms([s for values in samples.values() for s in values], args.calls)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {sum(p.numel() for p in params):,d} "
          f"actor parameters, batch 256, {args.costs} cost loss{'es' if args.costs > 1 else ''}")
    for name, ms in pieces.items():
        print(f"{name:28s} {ms:8.3f} ms")
    print(json.dumps(pieces))


if __name__ == "__main__":
    main()
