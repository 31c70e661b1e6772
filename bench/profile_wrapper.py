"""Where the harmonic actor step's time goes, piece by piece, on bench/harmonic.py's SAC-style actor step.

The paper's actor (3x256 GELU, tanh-Gaussian head) with frozen 3x256 reward and cost critics, batch 256:
the losses' forward, forward + one backward (the plain Lagrangian step before the optimizer), forward + the
wrapper's two gradients, the wrapper's Gram / solve / write into ``.grad``, and the Adam step.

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


def per_call_ms(fn, calls: int) -> float:
    for _ in range(5):
        fn()
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e3


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=100)
    args = parser.parse_args()
    actor, losses, lam = sac_actor_step()

    wrapper = HarmonicGradientOptimizerWrapper(torch.optim.Adam(actor.parameters(), lr=1e-4))
    params = list(actor.parameters())

    def plain_backward():
        loss_r, loss_c = losses()
        (loss_r + lam * loss_c).backward()

    def two_gradients():
        loss_r, loss_c = losses()
        return wrapper._gradients(loss_r, loss_c, params)

    loss_r, loss_c = losses()
    grads_r, grads_c = wrapper._gradients(loss_r, loss_c, params)

    def write():
        for p in params:
            p.grad = None
        with torch.no_grad():
            wrapper._write_grads(params, loss_r, loss_c, grads_r, grads_c, lam, check=True)

    pieces = {"forward": per_call_ms(losses, args.calls),
              "forward_and_one_backward": per_call_ms(plain_backward, args.calls),
              "forward_and_two_gradients": per_call_ms(two_gradients, args.calls),
              "gram_solve_write": per_call_ms(write, args.calls),
              "adam_step": per_call_ms(wrapper.optimizer.step, args.calls)}
    pieces["second_gradient_pass"] = pieces["forward_and_two_gradients"] - pieces["forward_and_one_backward"]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {sum(p.numel() for p in params):,d} "
          f"actor parameters, batch 256")
    for name, ms in pieces.items():
        print(f"{name:28s} {ms:8.3f} ms")
    print(json.dumps({k: round(v, 3) for k, v in pieces.items()}))


if __name__ == "__main__":
    main()
