"""Does a change alter any number a run produces? Ten tiny runs under a git revision and under the working tree.

Every method of both scripts (DSAC lag, pid, hlag; PPO none, lag, pid, hlag, rcpo, ipo, cpo) trains 1,200 env
steps on SafetyHopperVelocity-v1 (16-unit networks, one torch thread, evaluations and a checkpoint at 600 and
1,200; PPO on its eager step, ``agent.compile=false``: the compiled step equals it to 1e-5, not bit for bit,
tests/test_ppo_compiled.py) in each tree; the final checkpoint's every tensor and value (the loss module's parameters and buffers, the
optimizer state, the replay buffer, the RNG and simulator states, the evaluation history; not the wall-clock
time) is hashed. The revision is checked out into a temporary git worktree and imported from there.

    python tools/same_results.py --baseline REV [--out /tmp/same_results]

Prints a line per run (digests, equal or not) and, last, a JSON object ``{"equal": n, "runs": 10, ...}``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
COMMON = ["env=hopper", "seed=0", "total_frames=1200", "frames_per_batch=200", "eval_every=600", "eval_episodes=1",
          "checkpoint_every=600", "agent.num_cells=[16]", "logger=none", "device=cpu"]
RUNS = {**{f"dsac_{c}": ("dsac_hlag", [f"constraint={c}", "init_random_frames=400", "frames_per_update=10",
                                       "replay_buffer.batch_size=32", "replay_buffer.storage.max_size=2000"])
           for c in ("lag", "pid", "hlag")},
        **{f"ppo_{c}": ("ppo_hlag", [f"constraint={c}", "agent.minibatch_size=50", "agent.epochs=2", "agent.compile=false"])
           for c in ("none", "lag", "pid", "hlag", "rcpo", "ipo", "cpo")}}


def _hash(value, digest) -> None:
    if isinstance(value, torch.Tensor):
        digest.update(value.detach().cpu().reshape(-1).numpy().tobytes())  # (numpy copies a strided view)
    elif isinstance(value, dict):
        for key in sorted(value, key=str):
            digest.update(str(key).encode())
            _hash(value[key], digest)
    elif isinstance(value, (list, tuple)):
        for item in value:
            _hash(item, digest)
    else:
        digest.update(repr(value).encode())


def digest(run_dir: Path) -> str:
    """The hash of the run's last checkpoint, every file of it, without the wall-clock training time."""
    last = sorted((run_dir / "checkpoints").iterdir())[-1]
    h = hashlib.sha256()
    for path in sorted(last.rglob("*.pt")):
        state = torch.load(path, weights_only=False, map_location="cpu")
        _hash({k: v for k, v in state.items() if k != "train_time_s"} if isinstance(state, dict) else state, h)
    return h.hexdigest()[:16]


def run_all(tree: Path, out: Path) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    digests = {}
    for name, (script, overrides) in RUNS.items():
        run_dir = out / name
        cmd = [sys.executable, "-m", f"hcrl_torchrl.cli.{script}", *COMMON, *overrides, f"hydra.run.dir={run_dir}"]
        proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"{name} failed in {tree}:\n{proc.stderr[-2000:]}")
        digests[name] = digest(run_dir)
    return digests


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git revision to compare the working tree with")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="same_results_"))
    worktree = out / "baseline_tree"
    subprocess.run(["git", "worktree", "add", "--detach", str(worktree), args.baseline], cwd=ROOT, check=True,
                   capture_output=True)
    try:
        old = run_all(worktree, out / "baseline")
        new = run_all(ROOT, out / "working_tree")
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=ROOT, capture_output=True)
    for name in RUNS:
        print(f"{name:10s} {old[name]} {new[name]} {'equal' if old[name] == new[name] else 'DIFFERENT'}")
    equal = sum(old[n] == new[n] for n in RUNS)
    print(json.dumps({"equal": equal, "runs": len(RUNS), "baseline": args.baseline, "different":
                      [n for n in RUNS if old[n] != new[n]]}))
    return 0 if equal == len(RUNS) else 1


if __name__ == "__main__":
    sys.exit(main())
