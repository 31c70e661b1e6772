"""The CPU Gram (``hcrl_torchrl.harmonic.gram_sum``) of this tree against a git revision's, side by side.

    python -m bench.ab.gram --baseline REV [--repeats 5]

Hot: both sides on the same gradients, in cache, for the paper's actor (8 tensors, 139k parameters), a 64x64
actor (6 tensors, 5k), and flat vectors of 1e6 and 1e7 entries, rounds interleaved. Cold: the two gradient
passes of the SAC-style actor step (``bench.common.workloads.sac_actor_step``, the step bench.micro.harmonic
times) before each call, as the wrapper meets them (the first call after the passes is the cold one; a second
call on the same gradients is the hot one). Both sides interleaved by ``bench.common.timing.interleave``
(shuffled order each round). The last line is a JSON object of microseconds,
``{case: {REV: ..., "working tree": ...}}``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from bench.common.revision import module_of
from bench.common.timing import interleave, per_call
from bench.common.workloads import sac_actor_step
from hcrl_torchrl import harmonic

ACTOR = [(256, 17), (256,), (256, 256), (256,), (256, 256), (256,), (12, 256), (12,)]
SMALL = [(64, 11), (64,), (64, 64), (64,), (6, 64), (6,)]


def hot(sides: dict, repeats: int) -> dict:
    gen = torch.Generator().manual_seed(0)
    out = {}
    for case, shapes in (("actor_139k", ACTOR), ("mlp_5k", SMALL), ("flat_1e6", [(10**6,)]), ("flat_1e7", [(10**7,)])):
        grads_r = [torch.randn(s, generator=gen) for s in shapes]
        grads_c = [torch.randn(s, generator=gen) for s in shapes]
        inner = max(1, int(3e6 // sum(g.numel() for g in grads_r)))
        samples = interleave({name: per_call(lambda gram_sum=gram_sum: gram_sum(grads_r, grads_c), inner)
                              for name, gram_sum in sides.items()}, repeats)
        out[case] = {name: round(v * 1e6, 1) for name, v in samples.medians().items()}
        print(case, out[case], flush=True)
    return out


def cold(sides: dict, steps: int) -> dict:
    actor, losses, _ = sac_actor_step()
    params = list(actor.parameters())

    def after_backward(gram_sum):
        """(seconds of the first call right after the two gradient passes, of a second call on the same)."""
        loss_r, loss_c = losses()
        g_r = torch.autograd.grad(loss_r, params, retain_graph=True)
        g_c = torch.autograd.grad(loss_c, params)
        start = time.perf_counter()
        gram_sum(g_r, g_c)
        middle = time.perf_counter()
        gram_sum(g_r, g_c)
        return middle - start, time.perf_counter() - middle

    samples = interleave({name: lambda gram_sum=gram_sum: after_backward(gram_sum) for name, gram_sum in sides.items()},
                         steps)
    out = {"actor_139k_after_backward": {n: round(v * 1e6, 1) for n, v in samples.medians(lambda s: s[0]).items()},
           "actor_139k_again": {n: round(v * 1e6, 1) for n, v in samples.medians(lambda s: s[1]).items()}}
    print(out, flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", metavar="REV", required=True)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        old = module_of(args.baseline, "hcrl_torchrl/harmonic.py", Path(tmp))
        sides = {args.baseline: old.gram_sum, "working tree": harmonic.gram_sum}
        g = torch.randn(1000)
        assert torch.allclose(old.gram_sum([g], [g + 1]), harmonic.gram_sum([g], [g + 1]), rtol=1e-12, atol=0)
        print(json.dumps({**hot(sides, args.repeats), **cold(sides, 20 * args.repeats)}))


if __name__ == "__main__":
    main()
