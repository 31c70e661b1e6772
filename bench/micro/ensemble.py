"""The SAC loss's own evaluation paths against TorchRL's, side by side in one run (one torch thread, CPU).

    python -m bench.micro.ensemble [--repeats 5]

- ``linear``: one [256, 256] layer at batch 256 per net, ``F.linear`` against ``torch.vmap(F.linear)`` over
  two stacked nets (what TorchRL's vmapped critic ensembles run), 50 interleaved rounds of ``--repeats`` calls.
- ``step``: ``SACAgent.gradient_step`` on replayed SafetyHopperVelocity-v1 transitions for the twin-Q SAC at
  2x256 ReLU with one cost critic (bench.peer.vs_omnisafe's SAC-Lag) and DSAC-T at 3x256 GELU (the paper's),
  each with the loss's paths (critic ensembles through ``EnsembleLoop``, the actor's draw through
  ``tanh_normal_rsample``) against TorchRL's (vmap, ``get_dist`` + ``rsample`` + ``log_prob``), interleaved on
  the same batches (``bench.common.timing.interleave``, shuffled order each round).

The last line is a JSON object of the times and the ratios TorchRL's / ours (> 1: ours faster).
"""

from __future__ import annotations

import argparse
import json
import time

import torch
import torch.nn.functional as F

from bench.common.timing import interleave, per_call
from bench.common.workloads import SAC_2X256, config, hopper_env, replay_batches
from hcrl_torchrl.training import SACAgent

AGENTS = {
    "sac_2x256": (*SAC_2X256, "agent.num_cost_qvalue_nets=1"),
    "dsac_t_3x256": (),
}


def linear_row(repeats: int) -> dict:
    x, w, b = torch.randn(256, 256), torch.randn(2, 256, 256), torch.randn(2, 256)
    batched = torch.vmap(F.linear, (None, 0, 0))
    med = interleave({"linear": per_call(lambda: [F.linear(x, w[i], b[i]) for i in range(2)], repeats, warmup=False),
                      "vmap": per_call(lambda: batched(x, w, b), repeats, warmup=False)}, 50, warmup=1).medians()
    plain, vmapped = med["linear"] / 2, med["vmap"] / 2
    print(f"linear [256, 256] at batch 256, per net: F.linear {plain * 1e6:.0f} us, vmap {vmapped * 1e6:.0f} us "
          f"({vmapped / plain:.2f}x)")
    return {"linear_us": plain * 1e6, "vmap_linear_us": vmapped * 1e6, "vmap_over_linear": vmapped / plain}


def step_row(repeats: int) -> dict:
    env = hopper_env()
    batches = replay_batches(env)
    out = {}
    for name, overrides in AGENTS.items():
        agents = {}
        for paths in ("ours", "torchrl"):
            torch.manual_seed(0)
            agent = SACAgent.from_cfg(config("dsac_hlag", "lag", *overrides), env, torch.device("cpu"))
            if paths == "torchrl":
                agent.loss.deactivate_vmap, agent.loss._fast_actor = False, None
            for batch in batches[:4]:
                agent.gradient_step(batch)
            agents[paths] = agent
        times = interleave({paths: per_call(lambda agent=agent: [agent.gradient_step(b) for b in batches], 3)
                            for paths, agent in agents.items()}, repeats).medians()
        ours, torchrl = times["ours"] / len(batches), times["torchrl"] / len(batches)
        print(f"{name}: gradient_step ours {ours * 1e3:.2f} ms, TorchRL's paths {torchrl * 1e3:.2f} ms "
              f"({torchrl / ours:.2f}x)")
        out.update({f"{name}_ours_ms": ours * 1e3, f"{name}_torchrl_ms": torchrl * 1e3,
                    f"{name}_speedup": torchrl / ours})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    out = {**linear_row(args.repeats), **step_row(args.repeats)}
    print(f"({time.perf_counter() - start:.0f} s)")
    print(json.dumps({k: round(v, 3) for k, v in out.items()}))


if __name__ == "__main__":
    main()
