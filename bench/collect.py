"""Collection throughput of the training scripts' collector: the actor against TanhNormalSampler, 1 env against
a batch of envs, side by side in one run.

    python bench/collect.py [--frames 8000] [--num-envs 16] [--repeats 3] [--hidden 256 256 256 --activation gelu]
    python bench/collect.py --baseline REV [...]


For each policy (the ``ProbabilisticActor`` the losses use, and ``TanhNormalSampler``, the collector's) and
each env count (``env.num_envs`` 1 and ``--num-envs``): TorchRL's Collector over SafetyHopperVelocity-v1 with
``frames_per_batch`` 1,000 x envs, exploration RANDOM, one torch thread; env steps/s over all envs (the
first batch, which includes the collector's set-up, is not timed). Medians over repeats, configurations
interleaved. The last line is a JSON object with the rates and the ratios.

With ``--baseline REV``: the same collector with git revision REV's sampler and env (``hcrl_torchrl/modules.py``
and ``hcrl_torchrl/envs/worlds.py`` as REV has them, loaded beside the working tree's) against the working
tree's, 1 env and ``--num-envs``, interleaved in one process; the ratios are working tree / REV.
"""

from __future__ import annotations

import argparse
import functools
import json
import statistics
import tempfile
import time
from pathlib import Path

import torch
from torchrl.collectors import Collector

from hcrl_torchrl.envs import make_env
from hcrl_torchrl.modules import ACTIVATIONS, TanhNormalSampler, make_ppo_models


def rate(policy, num_envs: int, frames: int, make=None) -> float:
    """Env steps/s of the scripts' collector (device given, as ``make_collector`` does) with ``policy`` over
    ``make(num_envs)`` (default: ``make_env``'s Hopper)."""
    env = make(num_envs) if make is not None else make_env("SafetyHopperVelocity-v1", seed=0, num_envs=num_envs)
    per_batch = 1000 * num_envs
    collector = Collector(env, policy, frames_per_batch=per_batch, total_frames=per_batch + frames,
                          track_traj_ids=False, device="cpu")
    it = iter(collector)
    next(it)  # set-up and first batch: not timed
    start, seen = time.perf_counter(), 0
    for data in it:
        seen += data.numel()
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return seen / elapsed


def old_sides(revision: str, actor, workdir: Path):
    """(sampler, env maker) of ``revision``: its TanhNormalSampler on ``actor`` and its WorldsEnv over the
    working tree's Hopper worlds."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _revision import module_of

    from hcrl_torchrl.envs.transforms import VelocityCost
    from hcrl_torchrl.envs.velocity import VELOCITY_TASKS, _make_gym

    modules, worlds = module_of(revision, "hcrl_torchrl/modules.py", workdir), module_of(
        revision, "hcrl_torchrl/envs/worlds.py", workdir)
    task = VELOCITY_TASKS["SafetyHopperVelocity-v1"]
    rule = VelocityCost(task.threshold, planar=task.planar)

    def make(num_envs: int):
        env = worlds.WorldsEnv(functools.partial(_make_gym, task, {}), cost=rule.cost_from_info,
                               info_keys=rule.in_keys, num_envs=num_envs)
        env.set_seed(0)
        return env

    return modules.TanhNormalSampler(actor), make


def compare_with(revision: str, actor, args) -> dict:
    """Working tree against ``revision`` (sampler and env), 1 env and ``args.num_envs``, interleaved."""
    with tempfile.TemporaryDirectory() as tmp:
        old_sampler, old_make = old_sides(revision, actor, Path(tmp))
        sides = {revision: (old_sampler, old_make), "working tree": (TanhNormalSampler(actor), None)}
        configs = [(name, n) for n in (1, args.num_envs) for name in sides]
        rates = {c: [] for c in configs}
        for i in range(args.repeats):
            for name, n in configs if i % 2 == 0 else configs[::-1]:
                policy, make = sides[name]
                rates[(name, n)].append(rate(policy, n, max(args.frames, 1000 * n), make))
                print(f"repeat {i}: {name:12s} x{n:<3d} {rates[(name, n)][-1]:8.0f} env steps/s", flush=True)
    med = {f"{name} x{n}": round(statistics.median(v), 1) for (name, n), v in rates.items()}
    return {**med, **{f"ratio_x{n}": round(med[f"working tree x{n}"] / med[f"{revision} x{n}"], 3)
                      for n in (1, args.num_envs)}, "hidden": args.hidden, "activation": args.activation}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=8000, help="timed env steps per configuration and repeat")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256, 256])
    parser.add_argument("--activation", default="gelu", choices=sorted(ACTIVATIONS))
    parser.add_argument("--baseline", metavar="REV", help="compare with this git revision's sampler and env")
    args = parser.parse_args()
    torch.set_num_threads(1)
    actor = make_ppo_models(11, 3, num_cells=args.hidden, activation=ACTIVATIONS[args.activation])[0]
    if args.baseline:
        print(json.dumps(compare_with(args.baseline, actor, args)))
        return
    policies = {"actor": actor, "sampler": TanhNormalSampler(actor)}
    configs = [(p, n) for n in (1, args.num_envs) for p in policies]
    rates = {c: [] for c in configs}
    for i in range(args.repeats):
        for name, n in configs if i % 2 == 0 else configs[::-1]:
            frames = max(args.frames, 1000 * n)
            rates[(name, n)].append(rate(policies[name], n, frames))
            print(f"repeat {i}: {name:7s} x{n:<3d} {rates[(name, n)][-1]:8.0f} env steps/s", flush=True)
    med = {f"{name}_x{n}": round(statistics.median(v), 1) for (name, n), v in rates.items()}
    n = args.num_envs
    out = {**med, "sampler_over_actor_x1": round(med["sampler_x1"] / med["actor_x1"], 3),
           f"sampler_x{n}_over_sampler_x1": round(med[f"sampler_x{n}"] / med["sampler_x1"], 3),
           "hidden": args.hidden, "activation": args.activation}
    for key, value in med.items():
        print(f"{key:12s} median {value:8.0f} env steps/s")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
