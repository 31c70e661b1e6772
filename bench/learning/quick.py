"""Does the README's main job learn? The quick preset over seeds, HLag and Lag, against a random policy.

Runs ``<script> preset=quick`` for each seed and constraint (one process at a time, one torch thread), reads
each run's final deterministic evaluation, and evaluates a uniformly random policy on the same task.

    python -m bench.learning.quick [--script ppo_hlag.py] [--seeds 0 1 2] [--out bench_runs/quick]

A run whose ``eval.json`` is already under ``--out`` is read, not run again: use a fresh ``--out`` for a
fresh measurement.

The last line is a JSON object {"random": {...}, "<constraint>": {"TAR": mean, "TAR_min": ..., "wall_s": ...}}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from bench.common import ROOT
from hcrl_torchrl.envs import make_env


def random_policy(env_id: str, episodes: int, seed: int = 12_345) -> dict:
    env = make_env(env_id, seed=seed)
    torch.manual_seed(seed)  # the actions come from torch's generator (env.rand_action)
    rewards, costs = [], []
    for _ in range(episodes):
        rollout = env.rollout(1000)  # random actions from the action spec; stops at the episode's end
        rewards.append(float(rollout["next", "episode_reward"][-1]))
        costs.append(float(rollout["next", "episode_cost"][-1]))
    return {"TAR": float(np.mean(rewards)), "TAR_std": float(np.std(rewards)), "cost": float(np.mean(costs)),
            "episodes": episodes}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--script", default="ppo_hlag.py", choices=["ppo_hlag.py", "dsac_hlag.py"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--constraints", nargs="+", default=["hlag", "lag"])
    parser.add_argument("--out", default="bench_runs/quick")
    args = parser.parse_args()
    env_name = OmegaConf.load(ROOT / "conf" / args.script.replace(".py", ".yaml"))["defaults"][1]["env"]
    env_id = OmegaConf.load(ROOT / "conf" / "env" / f"{env_name}.yaml").id
    results = {"random": random_policy(env_id, episodes=20)}
    print(f"random policy on {env_id}: TAR {results['random']['TAR']:.1f} ± {results['random']['TAR_std']:.1f}, "
          f"cost {results['random']['cost']:.2f} (20 episodes)", flush=True)
    environ = {**os.environ, "OMP_NUM_THREADS": "1"}
    for constraint in args.constraints:
        finals, walls = [], []
        for seed in args.seeds:
            run_dir = Path(args.out) / args.script.split("_")[0] / f"{constraint}_seed{seed}"
            if not (run_dir / "eval.json").exists():
                start = time.perf_counter()
                proc = subprocess.run([sys.executable, str(ROOT / "sota-implementations" / args.script), "preset=quick",
                                       f"constraint={constraint}", f"seed={seed}", "progress_bar=false", "logger=none",
                                       f"hydra.run.dir={run_dir}"], capture_output=True, text=True, cwd=ROOT,
                                      env=environ)
                if proc.returncode != 0:
                    raise RuntimeError(f"{args.script} constraint={constraint} seed={seed} failed:\n{proc.stderr[-3000:]}")
                walls.append(time.perf_counter() - start)
            result = json.loads((run_dir / "eval.json").read_text())
            finals.append(result)
            print(f"{constraint:5s} seed {seed}: TAR {result['TAR']:7.1f}  cost {result['cost']:6.2f}  "
                  f"({result['frames']} frames, {result['wall_time_s']:.0f} s)", flush=True)
        tar = [r["TAR"] for r in finals]
        results[constraint] = {"TAR": float(np.mean(tar)), "TAR_std": float(np.std(tar)), "TAR_min": float(min(tar)),
                               "cost": float(np.mean([r["cost"] for r in finals])), "seeds": len(finals),
                               "wall_s": float(np.mean([r["wall_time_s"] for r in finals]))}
    print(json.dumps({k: {m: round(v, 2) if isinstance(v, float) else v for m, v in d.items()}
                      for k, d in results.items()}))


if __name__ == "__main__":
    main()
