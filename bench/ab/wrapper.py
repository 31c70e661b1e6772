"""The harmonic wrapper of other git revisions against this one, interleaved in one process.

Loads ``hcrl_torchrl/optim.py`` of each revision (``git show REV:...``) as a module beside the current one
and times the SAC-style actor step that bench.micro.harmonic times (``bench.common.workloads.sac_actor_step``:
paper actor, frozen critics, batch 256, Adam) with each, and the plain Lagrangian step, interleaved
(``bench.common.timing.interleave``, shuffled order each round): medians of ``--repeats`` batches of 20 steps.
For "did the change make the step slower?" on a noisy machine, where runs minutes apart are not comparable.
A revision's ``optim.py`` imports its sibling modules as the working tree has them, so a revision that needs
a name the working tree no longer defines does not load.

    python -m bench.ab.wrapper 610d4ab HEAD~1 [--repeats 15]

The last line is a JSON object {revision: step time / plain step time}.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import torch

from bench.common.revision import module_of
from bench.common.timing import interleave, per_call
from bench.common.workloads import plain_step, sac_actor_step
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
    plain = plain_step(losses, lam, torch.optim.Adam(actor.parameters(), lr=1e-4))

    with tempfile.TemporaryDirectory() as tmp:
        classes = {rev: wrapper_of(rev, Path(tmp)) for rev in args.revisions}
        classes["working tree"] = HarmonicGradientOptimizerWrapper
        wrappers = {rev: cls(torch.optim.Adam(actor.parameters(), lr=1e-4)) for rev, cls in classes.items()}

        def step(wrapper):
            loss_r, loss_c = losses()
            wrapper.zero_grad()  # newer wrappers add to .grad; older ones replaced it: the same step either way
            wrapper.step({"loss_actor": loss_r, "loss_actor_cost": loss_c, "lagrange": lam})

        steps = {"plain": plain, **{name: (lambda w=w: step(w)) for name, w in wrappers.items()}}
        medians = interleave({name: per_call(fn, 20) for name, fn in steps.items()}, args.repeats).medians()
    for name, value in medians.items():
        print(f"{name:14s} {value * 1e3:8.3f} ms  {value / medians['plain']:.3f}x the plain step")
    print(json.dumps({name: round(medians[name] / medians["plain"], 3) for name in wrappers}))


if __name__ == "__main__":
    main()
