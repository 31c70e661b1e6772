"""``LagrangianPPOLoss`` of other git revisions against this one: one PPO minibatch update each, interleaved.

Loads ``hcrl_torchrl/objectives/ppo.py`` of each revision beside the current one, builds each loss over its own
copy of the same networks (paper networks by default: 3x256 GELU; ``functional=False`` where the revision
accepts it, else TorchRL's functional default, which the label says), and times the update ``PPOAgent._fit``
makes for PPO-Lag on a minibatch of 64: the loss forward, one backward of the critics' and the Lagrangian
actor's losses, one Adam step; same minibatches for all, one untimed round, then the variants interleaved
(``bench.common.timing.interleave``, shuffled every round), medians of ``--repeats`` rounds of
``--minibatches`` updates. For "did the change make the PPO update faster?" on a noisy
machine, where runs minutes apart are not comparable.

    python -m bench.ab.ppo_loss b77e909 26fc672 [--repeats 11] [--hidden 64 64 --activation tanh]

The last line is a JSON object {variant: update time / the working tree's update time}.
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
from pathlib import Path

import torch

from bench.common.revision import module_of
from bench.common.timing import interleave, per_call
from bench.common.workloads import hopper_env, on_policy_batch
from hcrl_torchrl import LagrangeMultiplier, LagrangianPPOLoss
from hcrl_torchrl.modules import ACTIVATIONS, make_ppo_models


def build(loss_class, nets):
    """(loss, label suffix): ``functional=False`` where ``loss_class`` takes it."""
    kwargs = dict(multiplier=LagrangeMultiplier(0.5), clip_epsilon=0.2, entropy_bonus=False, normalize_advantage=True)
    try:
        return loss_class(*copy.deepcopy(nets), functional=False, **kwargs), ""
    except ValueError:  # revisions before functional=False was accepted
        return loss_class(*copy.deepcopy(nets), **kwargs), " (functional)"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revisions", nargs="*", help="git revisions to compare with the working tree")
    parser.add_argument("--repeats", type=int, default=11)
    parser.add_argument("--minibatches", type=int, default=16, help="updates per variant and round")
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256, 256])
    parser.add_argument("--activation", default="gelu", choices=sorted(ACTIVATIONS))
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    env = hopper_env()
    nets = make_ppo_models(11, 3, num_cells=args.hidden, activation=ACTIVATIONS[args.activation])
    with tempfile.TemporaryDirectory() as tmp:
        classes = {rev: module_of(rev, "hcrl_torchrl/objectives/ppo.py", Path(tmp)).LagrangianPPOLoss
                   for rev in args.revisions}
    classes["working tree"] = LagrangianPPOLoss
    variants = {}
    for rev, cls in classes.items():
        loss, suffix = build(cls, nets)
        loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        variants[rev + suffix] = (loss, torch.optim.Adam(loss.parameters(), lr=1e-4))
    reference = variants["working tree"][0]
    data = on_policy_batch(env, reference.actor_network)  # [4, 512]: 2,048 frames
    flat = reference.compute_advantages(data).reshape(-1)  # the same advantages for every variant
    gen = torch.Generator().manual_seed(1)
    minibatches = [flat[torch.randperm(flat.shape[0], generator=gen)[:64]] for _ in range(args.minibatches)]

    def updates(loss, optimizer):
        for batch in minibatches:
            optimizer.zero_grad(set_to_none=True)
            out = loss(batch)
            (out["loss_critic"] + out["loss_critic_cost"] + out["loss_objective"]
             + out["lagrange"] * out["loss_objective_cost"]).backward()
            optimizer.step()

    timed = {name: per_call(lambda v=v: updates(*v), warmup=False) for name, v in variants.items()}
    medians = {name: value / len(minibatches)
               for name, value in interleave(timed, args.repeats, warmup=1).medians().items()}
    base = medians["working tree"]
    for name, value in medians.items():
        print(f"{name:24s} {value * 1e3:8.3f} ms per minibatch update  {value / base:.3f}x the working tree's")
    print(json.dumps({name: round(value / base, 3) for name, value in medians.items()}))


if __name__ == "__main__":
    main()
