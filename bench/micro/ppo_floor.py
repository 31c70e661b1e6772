"""One PPO minibatch update against its arithmetic floor: the bare GEMMs of the update, the eager step and the
compiled step (``agent.compile=true``), PPO-Lag and PPO-HLag, at the paper's and at OmniSafe's network sizes.

``<rule>_compiled`` is the whole minibatch step as one graph (:class:`~hcrl_torchrl.training.ppo_step.CompiledPPOStep`:
forward, backward, HLag's harmonic solve); ``<rule>_compiled_fwd`` the loss forward compiled alone (what
``agent.compile=true`` did before, and what it still does where the whole step declines: built here inside
``hcrl_torchrl.fastpath.declining()``).

The floor is the update's matrix products alone, in a loop of plain ``torch.mm`` calls on tensors of the same
shapes: for each of the three networks (actor, critic, cost critic) one product per layer forward, and backward
one for each weight gradient plus one for each hidden input gradient (the input's own is not needed); GELU,
the losses, the tanh-Gaussian log-probability and Adam are left out. The steps are
:meth:`~hcrl_torchrl.training.PPOAgent.minibatch_step` (the one the scripts run) on the same minibatches of 64
drawn from one on-policy Hopper batch with its advantages; the compiled agents are warmed up (compiled) before
timing and the compile time is printed. All variants of a size are interleaved in shuffled rounds
(``bench.common.timing.interleave``), one thread; medians.

    OMP_NUM_THREADS=1 python -m bench.micro.ppo_floor [--repeats 5] [--minibatches 64] [--no-compile]
    OMP_NUM_THREADS=1 python -m bench.micro.ppo_floor --e2e 2 [--base-root DIR] [--num-envs 16]

``--e2e N``: end to end instead, at the paper's settings (conf/ppo_hlag.yaml: 3x256 GELU, 20,000-step batches
of the one-env Hopper, 10 epochs of minibatches of 64): per variant, in a fresh process (so that compiling is
paid and counted, as in a run), N batches of collection (TorchRL's Collector, the scripts' exploration policy)
and ``train_on_batch``; env steps per second over all N batches (compile included) and over the batches after
the first. Variants: PPO-Lag and PPO-HLag, eager and ``agent.compile=true``, and with ``--base-root`` (a tree
of an earlier commit, e.g. ``git archive <commit> | tar -x -C DIR``) eager on that code; rounds alternate the
variants' order. Collection runs the same code in every variant. ``--num-envs W`` adds the compiled step with
``env.num_envs=W`` (W worlds stepped as one batched env, the same 20,000-step batches and updates).

``adam`` is the agents' own grouped fused Adam step alone (on zero gradients), ``floor_adam`` the floor plus it:
the GEMMs and the optimizer step no implementation of the update avoids.

The last line is a JSON object: per size, ms per minibatch of each variant and each step's ratio to the floor
(and the compiled steps' to ``floor_adam``), HLag's to Lag's.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch
import torch._dynamo.utils

from hcrl_torchrl import fastpath
from bench.common.timing import interleave, per_call
from bench.common.workloads import config, hopper_env, on_policy_batch
from hcrl_torchrl.training import PPOAgent

SIZES = {"paper": ("[256,256,256]", "gelu"), "omnisafe": ("[64,64]", "tanh")}
MINIBATCH = 64


def floor(obs_dim: int, act_dim: int, hidden: list[int], batch: int = MINIBATCH):
    """A callable doing the GEMMs of one minibatch update of the three networks (see the module docstring)."""
    gen = torch.Generator().manual_seed(0)
    nets = []
    for out in (2 * act_dim, 1, 1):  # actor (loc and scale), critic, cost critic
        dims = [obs_dim, *hidden, out]
        weights = [torch.randn(a, b, generator=gen) for a, b in zip(dims[:-1], dims[1:])]
        acts = [torch.randn(batch, a, generator=gen) for a in dims[:-1]]
        grads = [torch.randn(batch, b, generator=gen) for b in dims[1:]]
        nets.append((weights, acts, grads))

    def step():
        for weights, acts, grads in nets:
            for w, x in zip(weights, acts):
                torch.mm(x, w)  # forward
            for i, (w, x, g) in enumerate(zip(weights, acts, grads)):
                torch.mm(x.t(), g)  # weight gradient
                if i:
                    torch.mm(g, w.t())  # input gradient of a hidden layer
    return step


def agents(size: str, compile_: bool):
    cells, activation = SIZES[size]
    out = {}
    for constraint in ("lag", "hlag"):
        # (a declined HLag step runs eager, not the forward-only compiled loss: no hlag_compiled_fwd)
        for compiled in ((False, "fwd", True) if constraint == "lag" else (False, True)) if compile_ else (False,):
            cfg = config("ppo_hlag", constraint, f"agent.num_cells={cells}", f"agent.activation={activation}",
                         f"agent.compile={str(bool(compiled)).lower()}")
            out[(constraint, compiled)] = cfg
    return out


def end_to_end_child(constraint: str, compiled: bool, batches: int, num_envs: int = 1) -> dict:
    """One variant's end-to-end run in this process (see the module docstring)."""
    from hcrl_torchrl.training import make_collector, make_agent
    from hcrl_torchrl.training.components import make_training_env

    torch.set_num_threads(1)
    cfg = config("ppo_hlag", constraint, f"agent.compile={str(compiled).lower()}", f"env.num_envs={num_envs}")
    torch.manual_seed(0)
    env = make_training_env(cfg, 0, torch.device("cpu"))
    agent = make_agent(cfg, "ppo", env, torch.device("cpu"))
    frames = cfg.frames_per_batch
    collector = make_collector(cfg, env, agent.exploration_policy, frames * batches, torch.device("cpu"))
    collect, update, done = [], [], 0
    start = time.perf_counter()
    for data in collector:
        collect.append(time.perf_counter() - start)
        start = time.perf_counter()
        agent.train_on_batch(data, done + data.numel())
        done += data.numel()
        update.append(time.perf_counter() - start)
        start = time.perf_counter()
        if len(update) == batches:
            break
    collector.shutdown()
    total = [c + u for c, u in zip(collect, update)]
    return {"collect_s": [round(x, 2) for x in collect], "update_s": [round(x, 2) for x in update],
            "steps_per_s": round(frames * batches / sum(total), 1),
            "steps_per_s_after_first": round(frames * (batches - 1) / sum(total[1:]), 1) if batches > 1 else None}


def end_to_end(batches: int, rounds: int, base_root: str | None, num_envs: int = 1) -> dict:
    root = Path(__file__).resolve().parents[2]
    variants = [(c, comp, None, 1) for c in ("lag", "hlag") for comp in (False, True)]
    if base_root:
        variants += [(c, False, base_root, 1) for c in ("lag", "hlag")]
    if num_envs > 1:
        variants += [(c, True, None, num_envs) for c in ("lag", "hlag")]

    def run(constraint, compiled, code, envs):
        def sample():
            env = {**os.environ, "OMP_NUM_THREADS": "1",
                   "PYTHONPATH": os.pathsep.join([code, str(root)] if code else [str(root)])}
            child = (f"import json, bench.micro.ppo_floor as m; "
                     f"print(json.dumps(m.end_to_end_child({constraint!r}, {compiled}, {batches}"
                     f"{f', {envs}' if envs > 1 else ''})))")
            out = subprocess.run([sys.executable, "-c", child], cwd=code or root, env=env, capture_output=True,
                                 text=True, check=True)
            return json.loads(out.stdout.strip().splitlines()[-1])
        return sample

    named = {f"{c}_{'compiled' if comp else 'eager'}{'_base' if code else ''}{f'_{envs}envs' if envs > 1 else ''}":
             run(c, comp, code, envs) for c, comp, code, envs in variants}
    # each sample is a fresh process (compile counted); the sides alternate, reversed every other round
    samples = interleave(named, rounds, order="alternate",
                         on_sample=lambda name, r, sample: print(name, sample, flush=True))
    result = {name: {"steps_per_s": statistics.median(s["steps_per_s"] for s in runs),
                     "steps_per_s_after_first": statistics.median(s["steps_per_s_after_first"] or 0 for s in runs),
                     "runs": runs} for name, runs in samples.items()}
    for rule in ("lag", "hlag"):
        result[f"{rule}_compiled_over_eager"] = round(result[f"{rule}_compiled"]["steps_per_s"]
                                                      / result[f"{rule}_eager"]["steps_per_s"], 3)
        if f"{rule}_eager_base" in result:
            for name in [k for k in result if k.startswith(f"{rule}_compiled") and not k.endswith("_over_eager")]:
                result[f"{name}_over_base"] = round(result[name]["steps_per_s"]
                                                    / result[f"{rule}_eager_base"]["steps_per_s"], 3)
    return result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--e2e", type=int, default=0, help="end to end: this many 20,000-step batches per variant")
    parser.add_argument("--rounds", type=int, default=1, help="--e2e: rounds of all variants")
    parser.add_argument("--base-root", default=None, help="--e2e: the tree of an earlier commit, timed eager")
    parser.add_argument("--num-envs", type=int, default=1,
                        help="--e2e: also the compiled step with this many worlds in the training env (env.num_envs)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--minibatches", type=int, default=64, help="updates per variant and round")
    parser.add_argument("--no-compile", action="store_true", help="leave out the compiled steps")
    args = parser.parse_args()
    if args.e2e:
        print(json.dumps(end_to_end(args.e2e, args.rounds, args.base_root, args.num_envs)))
        return
    torch.set_num_threads(1)
    env = hopper_env()
    obs_dim, act_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    result = {}
    for size, (cells, _) in SIZES.items():
        variants, compile_s, graphs_of = {}, {}, {}
        data = None
        for (constraint, compiled), cfg in agents(size, not args.no_compile).items():
            torch.manual_seed(0)
            with fastpath.declining() if compiled == "fwd" else contextlib.nullcontext():
                agent = PPOAgent.from_cfg(cfg, env, "cpu")
            if data is None:
                data = on_policy_batch(env, agent.loss.actor_network)
                flat = agent.loss.compute_advantages(data).reshape(-1)
                gen = torch.Generator().manual_seed(1)
                batches = [flat[torch.randperm(flat.shape[0], generator=gen)[:MINIBATCH]]
                           for _ in range(args.minibatches)]
            name = f"{constraint}_{'eager' if not compiled else 'compiled_fwd' if compiled == 'fwd' else 'compiled'}"
            if compiled:
                graphs = torch._dynamo.utils.counters["stats"]["unique_graphs"]
                breaks = sum(torch._dynamo.utils.counters["graph_break"].values())
                start = time.perf_counter()
                agent.minibatch_step(batches[0])  # compiles the graphs
                compile_s[name] = round(time.perf_counter() - start, 1)
                step = agent._compiled_step
                graphs_of[name] = {"graphs": torch._dynamo.utils.counters["stats"]["unique_graphs"] - graphs,
                                   "graph_breaks": sum(torch._dynamo.utils.counters["graph_break"].values()) - breaks,
                                   "whole_step": bool(step is not None and step.active)}

            def updates(agent=agent):
                for batch in batches:
                    agent.minibatch_step(batch)
            variants[name] = per_call(updates)
        hidden = json.loads(cells)
        gemms = floor(obs_dim, act_dim, hidden)
        variants["floor"] = per_call(lambda: [gemms() for _ in range(args.minibatches)])
        # the update's optimizer step alone: the agents' own grouped (fused) Adam over every parameter, on zero
        # gradients (Adam moves nothing on them, and does the same memory-bound work)
        optimizer = agent.optimizer
        for group in optimizer.param_groups:
            for p in group["params"]:
                p.grad = torch.zeros_like(p)
        variants["adam"] = per_call(lambda: [optimizer.step() for _ in range(args.minibatches)])
        ms = {k: round(v / args.minibatches * 1e3, 3)
              for k, v in interleave(variants, args.repeats, warmup=1).medians().items()}
        ms["floor_adam"] = round(ms["floor"] + ms["adam"], 3)  # what no implementation of the update can skip
        ratios = {f"{k}_over_floor": round(v / ms["floor"], 3) for k, v in ms.items()
                  if k not in ("floor", "adam", "floor_adam")}
        ratios |= {f"{k}_over_floor_adam": round(v / ms["floor_adam"], 3) for k, v in ms.items()
                   if k.endswith("_compiled")}
        ratios["hlag_over_lag_eager"] = round(ms["hlag_eager"] / ms["lag_eager"], 3)
        if "lag_compiled" in ms:
            ratios["hlag_over_lag_compiled"] = round(ms["hlag_compiled"] / ms["lag_compiled"], 3)
            for rule in ("lag", "hlag"):
                ratios[f"{rule}_eager_over_compiled"] = round(ms[f"{rule}_eager"] / ms[f"{rule}_compiled"], 3)
                if f"{rule}_compiled_fwd" in ms:
                    ratios[f"{rule}_compiled_fwd_over_compiled"] = round(ms[f"{rule}_compiled_fwd"] / ms[f"{rule}_compiled"], 3)
        for k, v in ms.items():
            print(f"{size:9s} {k:15s} {v:8.3f} ms per minibatch of {MINIBATCH}")
        print(f"{size:9s} " + "  ".join(f"{k} {v}" for k, v in ratios.items()),
              f"(compile: {compile_s} s; {graphs_of})" if compile_s else "")
        result[size] = {"ms": ms, **ratios, "compile_s": compile_s, "graphs": graphs_of}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
