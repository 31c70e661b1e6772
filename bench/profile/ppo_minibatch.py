"""Where one PPO-HLag minibatch update's time goes, against PPO-Lag's, on the same minibatches.

Both agents (paper networks, 3x256 GELU) on one 2,048-frame on-policy batch of SafetyHopperVelocity-v1
(GAE computed once), minibatches of 64, in the order ``PPOAgent._fit`` runs them: the loss forward, the
critics' backward, the actor's backward (the agent's ``actor_update.backward``: the Lagrangian total, or
``HarmonicGradientOptimizerWrapper.backward``) and the grouped Adam step, each timed cumulatively (ms per
minibatch). For HLag the actor's backward is split further into its pieces, timed where the wrapper and
``hcrl_torchrl.backward`` call them: reading the losses (the wrapper's ``keys.read``), the walk of the cost
loss's graph (``_reached_leaves``), the two gradient passes (``torch.autograd.grad``), the write step
(``_write_combined``) and inside it the Gram scalars (``gram_sum``), the solve (``harmonic_weights``) and the
write into ``.grad`` (``_add_combination``). One pass over the batch
per agent and round, both agents on the same minibatches in a round, alternating
(``bench.common.timing.interleave``); the first round is a warm-up. It refuses to run (AttributeError) when one
of those names is missing, and fails (RuntimeError) when one was never called where it was wrapped.

    python -m bench.profile.ppo_minibatch [--minibatches 128]

The last line is a JSON object of milliseconds per minibatch, per agent and piece.
"""

from __future__ import annotations

import argparse
import json

import torch

from bench.common.timing import Clock, interleave, mean_ms, require_attributes
from bench.common.workloads import config, hopper_env, on_policy_batch
import hcrl_torchrl.backward as backward
from hcrl_torchrl.training import PPOAgent

#: the functions of hcrl_torchrl.backward timed where it calls them, and their pieces' names
PIECES = (("_reached_leaves", "graph_walk"), ("_write_combined", "write_step"), ("gram_sum", "gram"),
          ("harmonic_weights", "solve"), ("_add_combination", "write_grad"))
MINIBATCH = 64


def minibatch_pieces(agent: PPOAgent, flat, batches, clock: Clock) -> None:
    """``PPOAgent._fit``'s minibatch loop, one timed piece per stage."""
    for idx in batches:
        agent.optimizer.zero_grad(set_to_none=True)
        with clock.piece("loss_forward"):
            out = agent.loss(flat[idx])
        with clock.piece("critic_backward"):
            (out["loss_critic"] + out["loss_critic_cost"]).backward()
        with clock.piece("actor_backward"):
            agent.actor_update.backward(out)
        with clock.piece("adam_step"):
            agent.optimizer.step()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minibatches", type=int, default=128, help="timed minibatches per agent (rounded up to "
                                                                     "whole passes over the batch)")
    args = parser.parse_args()
    require_attributes(backward, ["harmonic_backward", *(name for name, _ in PIECES)],
                       "bench.profile.ppo_minibatch times the harmonic step's pieces where hcrl_torchrl.backward "
                       "calls them")
    torch.set_num_threads(1)
    env = hopper_env()
    agents = {}
    for constraint in ("lag", "hlag"):
        torch.manual_seed(0)
        agents[constraint] = PPOAgent.from_cfg(config("ppo_hlag", constraint), env, torch.device("cpu"))
        require_attributes(agents[constraint], ["actor_update"], "bench.profile.ppo_minibatch runs the actor's "
                           "backward as PPOAgent._fit does, through agent.actor_update.backward")
    data = on_policy_batch(env, agents["lag"].policy)  # [4, 512]: 2,048 frames
    for agent in agents.values():
        agent._advantages(data)
    flat = data.reshape(-1)
    wrapper = getattr(agents["hlag"], "harmonic", None)
    if not hasattr(getattr(wrapper, "keys", None), "read"):
        raise AttributeError("PPO-HLag's agent has no harmonic wrapper with keys.read (agent.harmonic.keys.read): "
                             "bench.profile.ppo_minibatch times the wrapper's reading of the losses there")
    clocks = {name: Clock() for name in agents}
    harmonic = clocks["hlag"]
    restores = [harmonic.wrap(wrapper.keys, "read", "read_losses"),
                *(harmonic.wrap(backward, attribute, name) for attribute, name in PIECES),
                harmonic.wrap(torch.autograd, "grad", "gradient_passes")]
    per_pass = len(torch.arange(flat.shape[0]).split(MINIBATCH))
    rounds = -(-args.minibatches // per_pass)
    passes = [torch.randperm(flat.shape[0]).split(MINIBATCH) for _ in range(1 + rounds)]  # warm-up + timed
    turns = {name: iter(passes) for name in agents}  # the k-th call of each agent gets passes[k]: the same batches

    def one_pass(name):
        return clocks[name].sampler(lambda: minibatch_pieces(agents[name], flat, next(turns[name]), clocks[name]))()

    try:
        samples = interleave({name: (lambda name=name: one_pass(name)) for name in agents}, rounds,
                             order="alternate", warmup=1)
        harmonic.require_called()
    finally:
        for restore in restores:
            restore()
    counted = rounds * per_pass
    result = {name: mean_ms(values, counted) for name, values in samples.items()}
    for name, pieces in result.items():
        print(name, "  ".join(f"{k} {v:.3f}" for k, v in pieces.items()), f"(ms per minibatch of {MINIBATCH})")
    total = {name: sum(result[name][k] for k in ("loss_forward", "critic_backward", "actor_backward", "adam_step"))
             for name in result}
    print(f"minibatch update: Lag {total['lag']:.2f} ms, HLag {total['hlag']:.2f} ms "
          f"({total['hlag'] / total['lag']:.3f}x)")
    print(json.dumps({**result, "hlag_over_lag": round(total["hlag"] / total["lag"], 3)}))


if __name__ == "__main__":
    main()
