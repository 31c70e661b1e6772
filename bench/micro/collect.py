"""Collection throughput of the training scripts' collector: the actor against TanhNormalSampler, 1 env against
a batch of envs, side by side in one run.

    python -m bench.micro.collect [--frames 8000] [--num-envs 16] [--repeats 3]
                                  [--hidden 256 256 256 --activation gelu]
    python -m bench.micro.collect --baseline REV [...]
    python -m bench.micro.collect --parallel 2 [...]
    python -m bench.micro.collect --physics [--repeats 5]

For each policy (the ``ProbabilisticActor`` the losses use, and ``TanhNormalSampler``, the collector's) and
each env count (``env.num_envs`` 1 and ``--num-envs``): TorchRL's Collector over SafetyHopperVelocity-v1 with
``frames_per_batch`` 1,000 x envs, exploration RANDOM, one torch thread; env steps/s over all envs (the
first batch, which includes the collector's set-up, is not timed). Medians over repeats, configurations
interleaved (``bench.common.timing.interleave``, the order reversed every other repeat). The last line is a
JSON object with the rates and the ratios.

With ``--parallel W``: also the sampler over TorchRL's ``ParallelEnv`` of W worker processes of
``num_envs / W`` worlds each (after the interleaved configurations, ``--repeats`` times).

With ``--physics``: only one Hopper world's step, in microseconds: MuJoCo's physics alone, ``lean_step`` and
Gymnasium's ``TimeLimit.step``, interleaved.

With ``--baseline REV``: the same collector with git revision REV's sampler and env (``hcrl_torchrl/modules.py``
and ``hcrl_torchrl/envs/worlds.py`` as REV has them, loaded beside the working tree's) against the working
tree's, 1 env and ``--num-envs``, interleaved in one process; the ratios are working tree / REV.
"""

from __future__ import annotations

import argparse
import functools
import inspect
import json
import statistics
import tempfile
import time
from pathlib import Path
from unittest import mock

import torch
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv

from bench.common.revision import module_of
from bench.common.timing import interleave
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
    """(sampler, env maker) of ``revision``: its TanhNormalSampler on ``actor``, and ``make_env``'s Hopper built
    with its WorldsEnv."""
    from hcrl_torchrl.envs import velocity

    sampler = module_of(revision, "hcrl_torchrl/modules.py", workdir).TanhNormalSampler(actor)
    worlds = module_of(revision, "hcrl_torchrl/envs/worlds.py", workdir)

    accepted = inspect.signature(worlds.WorldsEnv.__init__).parameters

    def old_env(*args, **kwargs):  # arguments the revision's WorldsEnv does not know yet are dropped
        return worlds.WorldsEnv(*args, **{k: v for k, v in kwargs.items() if k in accepted})

    def make(num_envs: int):
        with mock.patch.object(velocity, "WorldsEnv", old_env):
            return make_env("SafetyHopperVelocity-v1", seed=0, num_envs=num_envs)

    return sampler, make


def world_step_us(repeats: int, steps: int = 2000) -> dict:
    """Microseconds per step of one Hopper world: MuJoCo's physics alone (``mj_step`` over the frame skip),
    the world's step through ``lean_step`` and through Gymnasium (``TimeLimit.step``), interleaved, random
    actions, resets outside the timed calls."""
    import mujoco
    import numpy as np

    from hcrl_torchrl.envs.lean_step import lean_step

    world = make_env("SafetyHopperVelocity-v1", seed=0).worlds[0]
    env, lean = world.unwrapped, lean_step(world)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 3)).astype(np.float32)
    ways = {"physics": lambda a: mujoco.mj_step(env.model, env.data, nstep=env.frame_skip),
            "lean_step": lean, "gymnasium_step": world.step}

    def us_per_step(step) -> float:
        world.reset(seed=0)
        total = 0.0
        for a in actions:
            start = time.perf_counter()
            out = step(a)
            total += time.perf_counter() - start
            if out is not None and (out[2] or out[3]) or env.data.qpos[1] < 0.7:
                world.reset()
        return total / steps * 1e6

    samples = interleave({name: lambda step=step: us_per_step(step) for name, step in ways.items()}, repeats)
    return {name: round(v, 1) for name, v in samples.medians().items()}


def interleaved_medians(sides: dict, args) -> dict:
    """Median env steps/s of each side ``name: (policy, env maker or None)`` at 1 env and ``args.num_envs``,
    the configurations interleaved (reversed every other repeat); keyed ``(name, num_envs)``."""

    def run(name: str, n: int) -> float:
        policy, make = sides[name]
        return rate(policy, n, max(args.frames, 1000 * n), make)

    configs = {(name, n): functools.partial(run, name, n) for n in (1, args.num_envs) for name in sides}

    def progress(config, i, value):
        print(f"repeat {i}: {config[0]:12s} x{config[1]:<3d} {value:8.0f} env steps/s", flush=True)

    rates = interleave(configs, args.repeats, order="alternate", on_sample=progress)
    return {c: round(v, 1) for c, v in rates.medians().items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=8000, help="timed env steps per configuration and repeat")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--hidden", type=int, nargs="+", default=[256, 256, 256])
    parser.add_argument("--activation", default="gelu", choices=sorted(ACTIVATIONS))
    parser.add_argument("--baseline", metavar="REV", help="compare with this git revision's sampler and env")
    parser.add_argument("--physics", action="store_true",
                        help="only time one Hopper world's step: MuJoCo's physics, lean_step, Gymnasium's step")
    parser.add_argument("--parallel", type=int, metavar="W", default=0,
                        help="also time the sampler over TorchRL's ParallelEnv of W processes of num_envs / W worlds")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.physics:
        print(json.dumps({"world_step_us": world_step_us(args.repeats)}))
        return
    actor = make_ppo_models(11, 3, num_cells=args.hidden, activation=ACTIVATIONS[args.activation])[0]
    n, net = args.num_envs, {"hidden": args.hidden, "activation": args.activation}
    if args.baseline:
        with tempfile.TemporaryDirectory() as tmp:
            sides = {args.baseline: old_sides(args.baseline, actor, Path(tmp)),
                     "working tree": (TanhNormalSampler(actor), None)}
            med = {f"{name} x{k}": v for (name, k), v in interleaved_medians(sides, args).items()}
        ratios = {f"ratio_x{k}": round(med[f"working tree x{k}"] / med[f"{args.baseline} x{k}"], 3) for k in (1, n)}
        print(json.dumps({**med, **ratios, **net}))
        return
    sides = {"actor": (actor, None), "sampler": (TanhNormalSampler(actor), None)}
    med = {f"{name}_x{k}": v for (name, k), v in interleaved_medians(sides, args).items()}
    extra = {}
    if args.parallel:
        if n % args.parallel:
            raise SystemExit(f"--num-envs {n} is not a multiple of --parallel {args.parallel}")

        def parallel(num_envs: int):
            return ParallelEnv(args.parallel, functools.partial(make_env, "SafetyHopperVelocity-v1", seed=0,
                                                                num_envs=num_envs // args.parallel))

        rates = [rate(TanhNormalSampler(actor), n, max(args.frames, 1000 * n), parallel) for _ in range(args.repeats)]
        med[f"sampler_parallel{args.parallel}_x{n}"] = round(statistics.median(rates), 1)
        extra[f"sampler_parallel{args.parallel}_x{n}_over_sampler_x1"] = round(
            med[f"sampler_parallel{args.parallel}_x{n}"] / med["sampler_x1"], 3)
    for key, value in med.items():
        print(f"{key:12s} median {value:8.0f} env steps/s")
    print(json.dumps({**med, "sampler_over_actor_x1": round(med["sampler_x1"] / med["actor_x1"], 3),
                      f"sampler_x{n}_over_sampler_x1": round(med[f"sampler_x{n}"] / med["sampler_x1"], 3), **extra,
                      **net}))


if __name__ == "__main__":
    main()
