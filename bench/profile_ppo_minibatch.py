"""Where one PPO-HLag minibatch update's time goes, against PPO-Lag's, on the same minibatches.

Both agents (paper networks, 3x256 GELU) on one 2,048-frame on-policy batch of SafetyHopperVelocity-v1
(GAE computed once), minibatches of 64, in the order ``PPOAgent._fit`` runs them: the loss forward, the
critics' backward, the actor's backward (the Lagrangian total, or ``HarmonicGradientOptimizerWrapper.backward``)
and the grouped Adam step, each timed cumulatively (ms per minibatch). For HLag the actor's backward is split
further into the wrapper's pieces: reading the losses, the walk of the cost loss's graph, the two gradient
passes (``torch.autograd.grad``), the Gram scalars, the solve and the write into ``.grad``.

    python bench/profile_ppo_minibatch.py [--minibatches 128]

The last line is a JSON object of milliseconds per minibatch, per agent and piece.
"""

from __future__ import annotations

import argparse
import json

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

import hcrl_torchrl.optim as optim_module
from hcrl_torchrl.envs import make_env
from hcrl_torchrl.training import PPOAgent
from _timing import Clock
from train_step import config


def minibatch_pieces(agent: PPOAgent, flat, batches, clock: Clock) -> None:
    """``PPOAgent._fit``'s minibatch loop, one timed piece per stage."""
    for idx in batches:
        agent.optimizer.zero_grad(set_to_none=True)
        with clock.piece("loss_forward"):
            out = agent.loss(flat[idx])
        with clock.piece("critic_backward"):
            (out["loss_critic"] + out["loss_critic_cost"]).backward()
        with clock.piece("actor_backward"):
            agent._actor_backward(out)
        with clock.piece("adam_step"):
            agent.optimizer.step()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minibatches", type=int, default=128)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=4)
    agents = {}
    for constraint in ("lag", "hlag"):
        torch.manual_seed(0)
        agents[constraint] = PPOAgent.from_cfg(config("ppo_hlag", constraint), env, torch.device("cpu"))
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        data = env.rollout(512, agents["lag"].policy, break_when_any_done=False)  # [4, 512]: 2,048 frames
    for agent in agents.values():
        agent._advantages(data)
    flat = data.reshape(-1)
    clocks = {name: Clock() for name in agents}
    harmonic = clocks["hlag"]
    wrapper = agents["hlag"].harmonic
    harmonic.wrap(wrapper, "_read", "read_losses")
    harmonic.wrap(wrapper, "_write_grads", "write_step")
    for attribute, name in (("_reached_leaves", "graph_walk"), ("gram_sum", "gram"), ("harmonic_weights", "solve"),
                            ("_add_combination", "write_grad")):
        harmonic.wrap(optim_module, attribute, name)
    restore = harmonic.wrap(torch.autograd, "grad", "gradient_passes")
    try:
        counted = -1  # the first pass over the batch is a warm-up
        while counted < args.minibatches:
            batches = torch.randperm(flat.shape[0]).split(64)
            for name, agent in agents.items():  # the same minibatches for both, in turn
                minibatch_pieces(agent, flat, batches, clocks[name])
            if counted < 0:
                counted = 0
                for clock in clocks.values():
                    clock.totals.clear()
            else:
                counted += len(batches)
    finally:
        restore()
    result = {name: clock.per_call_ms(counted) for name, clock in clocks.items()}
    for name, pieces in result.items():
        print(name, "  ".join(f"{k} {v:.3f}" for k, v in pieces.items()), "(ms per minibatch of 64)")
    total = {name: sum(result[name][k] for k in ("loss_forward", "critic_backward", "actor_backward", "adam_step"))
             for name in result}
    print(f"minibatch update: Lag {total['lag']:.2f} ms, HLag {total['hlag']:.2f} ms "
          f"({total['hlag'] / total['lag']:.3f}x)")
    print(json.dumps({**result, "hlag_over_lag": round(total["hlag"] / total["lag"], 3)}))


if __name__ == "__main__":
    main()
