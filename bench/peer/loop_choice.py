"""Can TorchRL's Trainer be our one training loop (issue 28, item 6)? DSAC-Lag on SafetyHopperVelocity-v1 at equal
work through both: our loop (``hcrl_torchrl.training.train``) and TorchRL's Trainer (``LagrangianSACTrainer`` from
conf/torchrl_trainer/dsac_hlag.yaml, built as TorchRL's train.py builds it).

    python -m bench.peer.loop_choice                      # both measures
    python -m bench.peer.loop_choice --only resume        # exact resume only (no timing: runs beside a campaign)

resume: a run of ``--frames`` env steps, against the same run checkpointed at half way and resumed in a new
process (ours: ``resume=``; TorchRL's: ``save_trainer_file`` then ``Trainer.load_from_file``). Exact when the
resumed run ends with the same parameters, bit for bit.
speed: seconds of the training loop at equal env steps and gradient updates (one actor and critic update per
20 env steps, 64x64 networks, one thread), each side in its own process, alternating ``--repeats`` times
(``bench.common.timing.interleave``); the final evaluation is excluded from ours (the Trainer has none). Each
run's working directory is a temporary one (``cwd`` of the subprocess), whatever the caller's.
Last line: a JSON object of the headline figures.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from bench.common import ROOT
from bench.common.timing import interleave

NETS = "[64,64]"

OURS = r"""
import hashlib, json, sys, time, torch
torch.set_num_threads(1)
from hydra import compose, initialize_config_dir
from hcrl_torchrl.training import LoopHook, PhaseTimer, train
frames, run_dir, resume, full = int(sys.argv[1]), sys.argv[2], sys.argv[3] == "1", int(sys.argv[4])
agents = []
class KeepAgent(LoopHook):
    def start(self, run, agent):
        agents.append(agent)  # to digest its parameters at the end
with initialize_config_dir(CONF, version_base="1.3"):
    cfg = compose("dsac_hlag", overrides=["constraint=lag", "env=hopper", "device=cpu", "logger=none",
        "progress_bar=false", f"total_frames={frames}", "frames_per_batch=1000", "frames_per_update=20",
        "init_random_frames=1000", f"agent.num_cells=NETS", "agent.policy_delay=1", f"eval_every={full}", f"schedule_frames={full}",
        "eval_episodes=1", f"checkpoint_every={full // 2}", "seed=0",
        *([f"resume={run_dir}"] if resume else [])])
timer = PhaseTimer()
start = time.perf_counter()
train(cfg, "dsac", run_dir=run_dir, hooks=[timer, KeepAgent()])
seconds = time.perf_counter() - start - timer.seconds["eval"]
flat = torch.cat([p.detach().reshape(-1) for p in agents[-1].loss.parameters()])
print(json.dumps({"seconds": seconds, "digest": hashlib.sha256(flat.numpy().tobytes()).hexdigest()[:16]}))
""".replace("NETS", NETS)

TRAINER = r"""
import hashlib, json, os, sys, time, torch
torch.set_num_threads(1)
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
import torchrl.trainers.algorithms.configs  # noqa: F401  TorchRL's entries, as its train.py
frames, run_dir, resume, full = int(sys.argv[1]), sys.argv[2], sys.argv[3] == "1", int(sys.argv[4])
os.makedirs(run_dir, exist_ok=True)
save = os.path.join(run_dir, "trainer.pt")
with initialize_config_dir(CONF + "/torchrl_trainer", version_base="1.3"):
    cfg = compose("dsac_hlag", overrides=["constraint=lag", f"total_frames={frames}", "num_cells=NETS",
        "collector.init_random_frames=1000", "trainer.optim_steps_per_batch=50", "trainer.progress_bar=false",
        "seed=0", f"logger.log_dir={run_dir}", f"trainer.save_trainer_file={save}",
        f"trainer.save_trainer_interval={full // 2}"])
torch.manual_seed(0)
trainer = instantiate(cfg.trainer)
if resume:
    trainer.load_from_file(save)
start = time.perf_counter()
trainer.train()
seconds = time.perf_counter() - start
flat = torch.cat([p.detach().reshape(-1) for p in trainer.loss_module.parameters()])
print(json.dumps({"seconds": seconds, "digest": hashlib.sha256(flat.numpy().tobytes()).hexdigest()[:16]}))
""".replace("NETS", NETS)


def _run(code: str, frames: int, run_dir: Path, resume: bool, full: int | None = None) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    code = f"CONF = {str(ROOT / 'conf')!r}\n" + code
    proc = subprocess.run([sys.executable, "-c", code, str(frames), str(run_dir), "1" if resume else "0",
                           str(full or frames)],
                          capture_output=True, text=True, env=env, cwd=run_dir.parent)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-4000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def resume_check(code: str, frames: int) -> dict:
    """Digest of a whole run against that of a run stopped at half way and resumed in a new process."""
    with tempfile.TemporaryDirectory() as tmp:
        whole = _run(code, frames, Path(tmp) / "whole", False)
        half = Path(tmp) / "half"
        _run(code, frames // 2, half, False, full=frames)
        resumed = _run(code, frames, half, True, full=frames)
    return {"whole": whole["digest"], "resumed": resumed["digest"], "exact": whole["digest"] == resumed["digest"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=6000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", choices=("resume", "speed"))
    args = parser.parse_args()
    out = {"frames": args.frames, "updates": (args.frames - 1000) // 20}
    if args.only != "speed":
        for name, code in (("ours", OURS), ("trainer", TRAINER)):
            try:
                out[f"resume_{name}"] = resume_check(code, args.frames)
            except RuntimeError as err:
                out[f"resume_{name}"] = {"exact": False, "error": str(err).strip().splitlines()[-1]}
            print(name, out[f"resume_{name}"], flush=True)
    if args.only != "resume":
        runs = itertools.count()
        with tempfile.TemporaryDirectory() as tmp:
            sides = {name: (lambda code=code, name=name:
                            _run(code, args.frames, Path(tmp) / f"{name}{next(runs)}", False)["seconds"])
                     for name, code in (("ours", OURS), ("trainer", TRAINER))}
            times = interleave(sides, args.repeats, order="alternate",
                               on_sample=lambda name, _, seconds: print(name, f"{seconds:.2f} s", flush=True))
        for name, value in times.medians().items():
            out[f"{name}_s"] = value
        out["trainer_over_ours"] = out["trainer_s"] / out["ours_s"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
