"""Kill a training run anywhere (SIGKILL: no handler runs), resume it, repeat: nothing is lost or doubled.

What is checked after the last resume finishes: the budget was reached; the evaluation history has one entry
per evaluation point, in order, none repeated; every checkpoint left behind is whole (its replay buffer holds
exactly the frames its state says were collected: a buffer and a state from different moments would not);
no half-written checkpoint is current. Bitwise equality with an uninterrupted run is not claimed: a resumed
run restarts the episode it was in (see docs/training.md).
"""

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hcrl_torchrl.training.run import latest_checkpoint, load_checkpoint

ROOT = Path(__file__).resolve().parents[1]
TINY = ["env=hopper", "frames_per_batch=200", "init_random_frames=200", "eval_every=400", "eval_episodes=1",
        "checkpoint_every=200", "agent.num_cells=[16]", "agent.batch_size=32", "agent.buffer_size=100000",
        "progress_bar=false", "device=cpu", "logger=none", "frames_per_update=10"]


def buffer_length(buffer_dir: Path) -> int:
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000))
    buffer.loads(buffer_dir)
    return len(buffer)


def killed_and_resumed(tmp_path, total_frames, kills, seed):
    rng = random.Random(seed)
    run = tmp_path / "run"
    base = [sys.executable, str(ROOT / "sota-implementations" / "dsac_hlag.py"), *TINY,
            f"total_frames={total_frames}"]
    survived = 0
    for attempt in range(kills + 20):
        if (run / "eval.json").exists():
            break
        resume = [f"resume={run}"] if latest_checkpoint(run) is not None else []
        args = base + resume + [f"hydra.run.dir={run if not resume else tmp_path / 'h'}"]
        proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if survived < kills:
            # kill at a random moment after this session's first new checkpoint (so every session makes
            # progress whatever the machine's speed): in training, evaluation or the middle of a checkpoint write
            progress = run / "progress.json"
            seen = progress.stat().st_mtime_ns if progress.exists() else None
            deadline = time.time() + 120
            while proc.poll() is None and time.time() < deadline:
                if progress.exists() and progress.stat().st_mtime_ns != seen:
                    break
                time.sleep(0.05)
            time.sleep(rng.uniform(0.0, 1.0))
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
                survived += 1
            proc.wait()
            if latest_checkpoint(run) is not None:  # every checkpoint left by a kill is whole
                state_file, buffer_dir = latest_checkpoint(run)
                state = load_checkpoint(state_file)
                assert buffer_length(buffer_dir) == state["frames"], "a checkpoint's buffer and state disagree"
        else:
            _, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, err[-3000:]
    return run, survived


@pytest.mark.parametrize("kills,seed", [(3, 0)])
def test_sigkill_anywhere_loses_nothing(tmp_path, kills, seed):
    total = 3000
    run, survived = killed_and_resumed(tmp_path, total, kills, seed)
    assert survived == kills
    result = json.loads((run / "eval.json").read_text())
    assert result["frames"] == total
    frames = [h["frames"] for h in result["history"]]
    assert frames == list(range(400, total + 1, 400)) + ([total] if total % 400 else []), frames  # one evaluation per point, in order, none twice
    state_file, buffer_dir = latest_checkpoint(run)
    assert load_checkpoint(state_file)["frames"] == total and buffer_length(buffer_dir) == total
    assert len(list((run / "checkpoints").iterdir())) == 1  # no half-written unit left behind


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_sigkill_ten_times(tmp_path, seed):
    run, survived = killed_and_resumed(tmp_path, 6000, 10, seed)
    assert survived == 10
    result = json.loads((run / "eval.json").read_text())
    assert [h["frames"] for h in result["history"]] == list(range(400, 6001, 400))
