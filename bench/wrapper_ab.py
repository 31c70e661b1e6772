"""The harmonic wrapper of other git revisions against this one, interleaved in one process.

Loads ``hcrl_torchrl/optim.py`` of each revision (``git show REV:...``) as a module beside the current one
and times bench/harmonic.py's SAC-style actor step (paper actor, frozen critics, batch 256, Adam) with each,
and the plain Lagrangian step, interleaved: medians of ``--repeats`` batches of 20 steps. For "did the change
make the step slower?" on a noisy machine, where runs minutes apart are not comparable.

    python bench/wrapper_ab.py 610d4ab HEAD~1 [--repeats 15]

The last line is a JSON object {revision: step time / plain step time}.
"""

from __future__ import annotations

import argparse
import json
import random
import statistics
import tempfile
from pathlib import Path

import torch

from _revision import module_of
from _timing import median_time
from harmonic import sac_actor_step
from hcrl_torchrl import HarmonicGradientOptimizerWrapper


def wrapper_of(revision: str, workdir: Path):
    """HarmonicGradientOptimizerWrapper as ``optim.py`` of ``revision`` defines it."""
    return module_of(revision, "hcrl_torchrl/optim.py", workdir).HarmonicGradientOptimizerWrapper


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revisions", nargs="+", help="git revisions to compare with the working tree")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    actor, losses, lam = sac_actor_step()

    plain = torch.optim.Adam(actor.parameters(), lr=1e-4)

    def plain_step():
        loss_r, loss_c = losses()
        plain.zero_grad()
        (loss_r + lam * loss_c).backward()
        plain.step()

    with tempfile.TemporaryDirectory() as tmp:
        classes = {rev: wrapper_of(rev, Path(tmp)) for rev in args.revisions}
        classes["working tree"] = HarmonicGradientOptimizerWrapper
        wrappers = {rev: cls(torch.optim.Adam(actor.parameters(), lr=1e-4)) for rev, cls in classes.items()}

        def step(wrapper):
            loss_r, loss_c = losses()
            wrapper.zero_grad()  # newer wrappers add to .grad; older ones replaced it: the same step either way
            wrapper.step({"loss_actor": loss_r, "loss_actor_cost": loss_c, "lagrange": lam})

        samples = {name: [] for name in ["plain", *wrappers]}
        runs = [("plain", plain_step)] + [(name, (lambda w: lambda: step(w))(w)) for name, w in wrappers.items()]
        order = random.Random(0)
        for _ in range(args.repeats):
            order.shuffle(runs)  # no variant always runs first or last in a round
            for name, fn in runs:
                samples[name].append(median_time(fn, 1, 20))
    medians = {name: statistics.median(values) for name, values in samples.items()}
    for name, value in medians.items():
        print(f"{name:14s} {value * 1e3:8.3f} ms  {value / medians['plain']:.3f}x the plain step")
    print(json.dumps({name: round(medians[name] / medians["plain"], 3) for name in wrappers}))


if __name__ == "__main__":
    main()
