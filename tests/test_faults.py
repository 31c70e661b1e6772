"""Kill a training run anywhere (SIGKILL: no handler runs), resume it, repeat: it ends as if it had never stopped.

Each algorithm's tiny config runs once uninterrupted; the same config is then killed at random moments
(after each session's first new checkpoint plus a random delay of up to one and a half checkpoint intervals,
as timed on the uninterrupted run: in training, in evaluation, in the middle of a checkpoint write) and
resumed until it finishes. Scaling the delay to the machine's speed keeps every kill landing before the run
ends. The two runs must end with bitwise identical parameters,
optimizer states and multiplier, the same evaluation history (every TAR and cost equal, one entry per
evaluation point) and, for DSAC, the same replay buffer. Every checkpoint a kill leaves behind must be whole.
"""

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from hcrl_torchrl.training.run import latest_checkpoint, load_checkpoint

ROOT = Path(__file__).resolve().parents[1]
# cost_limit 1: lambda moves whatever the episodes cost; both cadences' defaults step it in every update, DSAC on
# the last 10 finished episodes' cost (its default window), PPO here on the last 3 (the window's state is resumed)
COMMON = ["env=hopper", "eval_every=400", "eval_episodes=1", "checkpoint_every=200", "agent.num_cells=[16]",
          "progress_bar=false", "device=cpu", "logger=none", "cost_limit=1"]
CONFIGS = {
    "dsac": ("dsac_hlag.py", ["frames_per_batch=200", "init_random_frames=200", "replay_buffer.batch_size=32",
                              "replay_buffer.storage.max_size=100000", "frames_per_update=10"]),
    "ppo": ("ppo_hlag.py", ["frames_per_batch=200", "agent.epochs=2", "agent.minibatch_size=50", "cost_window=3",
                            "agent.compile=false"]),  # (compiled: tests/test_ppo_compiled.py, --runslow)
}
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}  # one thread: deterministic kernels


def command(algorithm, run_dir, total_frames, resume=False):
    script, overrides = CONFIGS[algorithm]
    args = [sys.executable, str(ROOT / "sota-implementations" / script), *COMMON, *overrides,
            f"total_frames={total_frames}"]
    return args + ([f"resume={run_dir}", f"hydra.run.dir={run_dir.parent / 'hydra'}"] if resume
                   else [f"hydra.run.dir={run_dir}"])


def buffer_contents(buffer_dir: Path):
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000))
    buffer.loads(buffer_dir)
    return buffer[:len(buffer)]


def start(args, log: Path) -> subprocess.Popen:
    """The script running, its stderr appended to ``log`` (a file, not a pipe that nobody reads while the
    test polls: a full pipe would block the run)."""
    with open(log, "a") as err:
        return subprocess.Popen(args, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=err)


def uninterrupted(tmp_path, algorithm, total_frames):
    """The reference run, and the mean wall time between its checkpoints (progress.json rewrites)."""
    run = tmp_path / "reference"
    log = tmp_path / "reference.log"
    proc = start(command(algorithm, run, total_frames), log)
    progress, writes, seen = run / "progress.json", [], None
    deadline = time.time() + 600
    while proc.poll() is None and time.time() < deadline:
        mtime = progress.stat().st_mtime_ns if progress.exists() else None
        if mtime != seen:
            seen = mtime
            writes.append(time.perf_counter())
        time.sleep(0.002)
    proc.wait(timeout=60)
    assert proc.returncode == 0, log.read_text()[-3000:]
    assert len(writes) >= 3, f"only {len(writes)} checkpoints seen in the reference run"
    return run, (writes[-1] - writes[0]) / (len(writes) - 1)


def killed_and_resumed(tmp_path, algorithm, total_frames, kills, seed, interval):
    rng = random.Random(seed)
    run, log = tmp_path / "killed", tmp_path / "killed.log"
    survived = 0
    for _ in range(kills + 20):
        if (run / "eval.json").exists():
            break
        args = command(algorithm, run, total_frames, resume=latest_checkpoint(run) is not None)
        proc = start(args, log)
        if survived < kills:
            # kill at a random moment after this session's first new checkpoint (so every session makes
            # progress whatever the machine's speed)
            progress = run / "progress.json"
            seen = progress.stat().st_mtime_ns if progress.exists() else None
            deadline = time.time() + 120
            while proc.poll() is None and time.time() < deadline:
                if progress.exists() and progress.stat().st_mtime_ns != seen:
                    break
                time.sleep(0.05)
            time.sleep(rng.uniform(0.0, 1.5 * interval))
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
                survived += 1
            proc.wait()
            if latest_checkpoint(run) is not None:  # every checkpoint left by a kill is whole
                state_file, buffer_dir = latest_checkpoint(run)
                state = load_checkpoint(state_file)
                if algorithm == "dsac":
                    assert len(buffer_contents(buffer_dir)) == state["frames"], "a checkpoint's buffer and state disagree"
        else:
            proc.wait(timeout=600)
            assert proc.returncode == 0, log.read_text()[-3000:]
    return run, survived


def assert_same_outcome(reference: Path, killed: Path, algorithm: str, total: int) -> None:
    ref_state, ref_buffer = latest_checkpoint(reference)
    got_state, got_buffer = latest_checkpoint(killed)
    ref, got = load_checkpoint(ref_state), load_checkpoint(got_state)
    assert got["frames"] == ref["frames"] == total
    ref_loss, got_loss = ref["agent"]["loss"], got["agent"]["loss"]
    assert ref_loss.keys() == got_loss.keys()
    different = [k for k in ref_loss if not torch.equal(ref_loss[k], got_loss[k])]
    assert not different, f"parameters / buffers that differ from the uninterrupted run: {different}"
    assert any("multiplier" in k for k in ref_loss)  # the multiplier is among what was compared
    assert float(torch.nn.functional.softplus(ref_loss["multiplier.raw"])) != pytest.approx(0.1)  # lambda0: it moved
    ref_cadence, got_cadence = ref["agent"]["cadence"], got["agent"]["cadence"]  # the episode-cost window too
    assert ref_cadence["steps"] == got_cadence["steps"] > 0
    assert torch.equal(ref_cadence["window"]["costs"], got_cadence["window"]["costs"])
    assert ref_cadence["window"]["_extra_state"] == got_cadence["window"]["_extra_state"]
    ref_opt, got_opt = ref["agent"]["optimizer"]["state"], got["agent"]["optimizer"]["state"]
    assert all(torch.equal(ref_opt[i][k], got_opt[i][k]) for i in ref_opt for k in ref_opt[i])
    ref_eval, got_eval = json.loads((reference / "eval.json").read_text()), json.loads((killed / "eval.json").read_text())
    assert got_eval["history"] == ref_eval["history"]  # every evaluation's TAR and cost, bit for bit
    assert [h["frames"] for h in got_eval["history"]] == list(range(400, total + 1, 400)) + ([total] if total % 400 else [])
    if algorithm == "dsac":
        ref_data, got_data = buffer_contents(ref_buffer), buffer_contents(got_buffer)
        assert len(got_data) == total and (ref_data == got_data).all()
    assert len(list((killed / "checkpoints").iterdir())) == 1  # no half-written unit left behind


@pytest.mark.parametrize("algorithm", ["dsac", "ppo"])
def test_sigkill_anywhere_ends_as_if_never_stopped(tmp_path, algorithm):
    total, kills = 2000, 3
    reference, interval = uninterrupted(tmp_path, algorithm, total)
    killed, survived = killed_and_resumed(tmp_path, algorithm, total, kills, seed=0, interval=interval)
    assert survived == kills, f"{survived} of {kills} kills landed before the run ended (checkpoint every {interval:.2f} s)"
    assert_same_outcome(reference, killed, algorithm, total)


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["dsac", "ppo"])
@pytest.mark.parametrize("seed", [1, 2])
def test_sigkill_ten_times(tmp_path, algorithm, seed):
    total, kills = 6000, 10
    reference, interval = uninterrupted(tmp_path, algorithm, total)
    killed, survived = killed_and_resumed(tmp_path, algorithm, total, kills, seed, interval)
    assert survived == kills, f"{survived} of {kills} kills landed before the run ended (checkpoint every {interval:.2f} s)"
    assert_same_outcome(reference, killed, algorithm, total)
