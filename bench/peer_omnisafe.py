"""OmniSafe's side of bench/peer.py: one PPOLag training run, timed (run by the Python 3.10 OmniSafe venv).

    <venv>/bin/python bench/peer_omnisafe.py --steps 40000 --batch 4000 --epochs 10 --minibatch 64 \
        --hidden 64 64 --activation tanh --out /tmp/omnisafe_peer

Imports only OmniSafe (and what it brings); prints one JSON line: wall time, OmniSafe's own rollout and
update times summed over its epochs (its progress.csv), env steps and minibatch updates done.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="SafetyHopperVelocity-v1")
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--batch", type=int, default=4000, help="env steps per epoch (our frames_per_batch)")
    parser.add_argument("--epochs", type=int, default=10, help="passes over each batch (OmniSafe update_iters)")
    parser.add_argument("--minibatch", type=int, default=64)
    parser.add_argument("--hidden", type=int, nargs="+", default=[64, 64])
    parser.add_argument("--activation", default="tanh")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="/tmp/omnisafe_peer")
    args = parser.parse_args()

    import omnisafe
    import torch

    torch.set_num_threads(1)
    net = {"hidden_sizes": list(args.hidden), "activation": args.activation}
    cfgs = {
        "seed": args.seed,
        "train_cfgs": {"total_steps": args.steps, "vector_env_nums": 1, "parallel": 1, "torch_threads": 1,
                       "device": "cpu"},
        # equal work: every epoch does all its minibatch updates (no KL early stop), no observation normaliser
        "algo_cfgs": {"steps_per_epoch": args.batch, "update_iters": args.epochs, "batch_size": args.minibatch,
                      "kl_early_stop": False, "obs_normalize": False},
        "model_cfgs": {"actor": net, "critic": net},
        "logger_cfgs": {"use_wandb": False, "use_tensorboard": False, "log_dir": args.out, "save_model_freq": 10 ** 9},
        "lagrange_cfgs": {"cost_limit": 0.0},
    }
    start = time.perf_counter()
    agent = omnisafe.Agent("PPOLag", args.env, custom_cfgs=cfgs)
    setup = time.perf_counter() - start
    agent.learn()
    wall = time.perf_counter() - start - setup
    progress = sorted(Path(args.out).rglob("progress.csv"), key=lambda p: p.stat().st_mtime)[-1]
    rows = list(csv.DictReader(open(progress)))
    rollout = sum(float(r["Time/Rollout"]) for r in rows)
    update = sum(float(r["Time/Update"]) for r in rows)
    steps = int(float(rows[-1]["TotalEnvSteps"]))
    minibatches = args.epochs * (-(-args.batch // args.minibatch)) * len(rows)
    print(json.dumps({"wall_s": wall, "setup_s": setup, "rollout_s": rollout, "update_s": update, "env_steps": steps,
                      "minibatch_updates": minibatches, "epochs": len(rows),
                      "final_ep_ret": float(rows[-1].get("Metrics/EpRet", "nan")),
                      "final_ep_cost": float(rows[-1].get("Metrics/EpCost", "nan"))}))


if __name__ == "__main__":
    main()
