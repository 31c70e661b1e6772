"""Ours against OmniSafe at equal work: PPO-Lag and SAC-Lag on SafetyHopperVelocity-v1, side by side in one run.

    python -m bench.peer.vs_omnisafe [--algo ppo sac] [--steps 40000] [--updates 400] [--repeats 3]
                                     [--venv /tmp/omnisafe310] [--compile]

Both sides: the same networks (``--hidden``, ``--activation``; actor and the two critics), env steps per
batch (``--batch``), passes over each batch (``--epochs``), minibatch size, one torch thread, one env, cost
limit 0; OmniSafe without its KL early stop and observation normaliser, so that both do every minibatch
update of every batch (the update counts are printed). OmniSafe 0.5.0 runs on the original Safety-Gymnasium
1.0.0 in a Python 3.10 venv that this script builds at ``--venv`` when it is missing (several GB: PyPI's
torch for Linux is a CUDA build); when it cannot be built the OmniSafe side is skipped with the reason.

Per side and repeat: collection time (OmniSafe's Time/Rollout; ours: the loop's time outside
``train_on_batch``), update time (OmniSafe's Time/Update; ours: ``train_on_batch``: GAE, the epochs of
minibatch updates, the multiplier), end-to-end = collection + update (set-up and evaluation excluded on both
sides). Medians over repeats, sides alternating (``bench.common.timing.interleave``). With ``--compile``, ours
also with ``agent.compile=true`` (``ours_compiled``: its update time includes compiling, in its first batch,
which is also reported with the update rate after it). The last line is a JSON object of the ratios
ours / OmniSafe (> 1: ours faster).

SAC-Lag (``--algo sac``): gradient updates per second at OmniSafe's SACLag layout: 2x256 ReLU actor and
critics (``--sac-hidden``), twin reward Q-nets and one cost Q-net, batch 256, the actor (and the targets'
soft update) every 2nd update. Each side fills its replay buffer with 5,000 random-action env steps, makes
20 untimed updates, then times ``--updates`` of its own update calls (ours: ``SACAgent.gradient_step`` on a
``replay_buffer.sample()``, ``agent.critic=sac``, ``agent.num_cost_qvalue_nets=1``; OmniSafe:
``SACLag._update``, bench/peer/omnisafe_side.py). What differs inside one update, as the libraries do it: ours
tunes the temperature (OmniSafe's SACLag keeps alpha 0.2) and keeps the critics out of the actor's backward;
OmniSafe clips every gradient norm at 40 and draws the next action twice (reward and cost targets).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.common import ROOT
from bench.common.timing import interleave

#: OmniSafe's side, run as a plain file by the OmniSafe venv's Python 3.10 (imports neither hcrl_torchrl nor bench)
OMNISAFE_SIDE = ROOT / "bench" / "peer" / "omnisafe_side.py"
_VENV_STEPS = [
    ["-m", "pip", "install", "-q", "numpy<2", "torch==2.5.1"],
    ["-m", "pip", "install", "-q", "gymnasium==0.28.1", "mujoco==2.3.3", "jinja2", "markupsafe", "xmltodict", "pyyaml",
     "imageio", "tensorboard", "wandb", "moviepy<2", "typer", "seaborn", "pandas==2.0.3", "matplotlib", "gdown"],
    ["-m", "pip", "install", "-q", "--no-deps", "gymnasium-robotics==1.2.2", "safety-gymnasium==1.0.0",
     "pettingzoo==1.23.1", "omnisafe==0.5.0"],
]


def omnisafe_python(venv: Path) -> tuple[Path | None, str]:
    """The venv's python with OmniSafe importable, building the venv if needed; (None, why) when it fails."""
    python = venv / "bin" / "python"
    if not python.exists():
        env = {**os.environ, "PYENV_VERSION": "3.10.13"}
        made = subprocess.run(["python3.10", "-m", "venv", str(venv)], env=env, capture_output=True, text=True)
        if made.returncode != 0:
            return None, f"cannot make a Python 3.10 venv: {made.stderr.strip()[-300:]}"
    probe = [str(python), "-c", "import omnisafe"]
    if subprocess.run(probe, capture_output=True).returncode != 0:
        for step in _VENV_STEPS:
            done = subprocess.run([str(python), *step], capture_output=True, text=True)
            if done.returncode != 0:
                return None, f"pip {' '.join(step[2:])} failed: {done.stderr.strip()[-300:]}"
        probe_run = subprocess.run(probe, capture_output=True, text=True)
        if probe_run.returncode != 0:
            return None, f"omnisafe does not import: {probe_run.stderr.strip()[-300:]}"
    return python, ""


def run_omnisafe(python: Path, args) -> dict:
    with tempfile.TemporaryDirectory() as out:
        cmd = [str(python), str(OMNISAFE_SIDE), "--steps", str(args.steps), "--batch",
               str(args.batch), "--epochs", str(args.epochs), "--minibatch", str(args.minibatch), "--hidden",
               *map(str, args.hidden), "--activation", args.activation, "--out", out]
        r = _run_json(cmd, "OmniSafe PPOLag run")
    return {"collect_s": r["rollout_s"], "update_s": r["update_s"], "env_steps": r["env_steps"],
            "updates": r["minibatch_updates"]}


def run_ours(args, compiled: bool = False) -> dict:
    """Our ppo_hlag.py's loop (hcrl_torchrl.training.train), its phases timed by a PhaseTimer hook (``compiled``:
    with agent.compile=true; the first batch's update, which compiles, is also reported on its own)."""
    code = f"""
import json, time, tempfile, torch
torch.set_num_threads(1)
from hydra import compose, initialize_config_dir
from hcrl_torchrl.training import PhaseTimer, train
timer = PhaseTimer()  # the loop's phases, timed through its hooks
with initialize_config_dir({str(ROOT / 'conf')!r}, version_base="1.3"):
    cfg = compose("ppo_hlag", overrides=["constraint=lag", "env=hopper", "device=cpu", "logger=none",
        "progress_bar=false", "total_frames={args.steps}", "frames_per_batch={args.batch}", "agent.epochs={args.epochs}",
        "agent.minibatch_size={args.minibatch}", "agent.num_cells=[{','.join(map(str, args.hidden))}]",
        "agent.activation={args.activation}", "eval_every=1000000000", "eval_episodes=1",
        "checkpoint_every=1000000000", "agent.compile={str(compiled).lower()}"])
with tempfile.TemporaryDirectory() as run_dir:
    train(cfg, "ppo", run_dir=run_dir, hooks=[timer])
minibatches = {args.epochs} * -(-{args.batch} // {args.minibatch}) * ({args.steps} // {args.batch})
print(json.dumps({{"collect_s": timer.seconds["collect"], "update_s": timer.seconds["update"],
                  "env_steps": {args.steps}, "updates": minibatches, "first_update_s": timer.first_update}}))
"""
    return _run_json([sys.executable, "-c", code], "our PPO-Lag run" + (" (compiled)" if compiled else ""))


def run_ours_sac(args) -> dict:
    """Seconds of ``args.updates`` SACAgent.gradient_step calls at OmniSafe's SACLag layout."""
    hidden = ",".join(map(str, args.sac_hidden))
    code = f"""
import json, time, torch
torch.set_num_threads(1)
from hydra import compose, initialize_config_dir
from torchrl.collectors import Collector
from hcrl_torchrl.envs import make_env
from hcrl_torchrl.training import SACAgent
with initialize_config_dir({str(ROOT / 'conf')!r}, version_base="1.3"):
    cfg = compose("dsac_hlag", overrides=["constraint=lag", "env=hopper", "device=cpu", "agent.critic=sac",
        "agent.num_cells=[{hidden}]", "agent.activation=relu", "agent.num_cost_qvalue_nets=1", "agent.policy_delay=2",
        "replay_buffer.batch_size=256", "replay_buffer.storage.max_size=100000"])
env = make_env(cfg.env.id, seed=0)
agent = SACAgent.from_cfg(cfg, env, torch.device("cpu"))
collector = Collector(env, agent.exploration_policy, frames_per_batch=5000, total_frames=5000,
                      init_random_frames=5000, track_traj_ids=False)
for data in collector:
    agent.replay_buffer.extend(data.reshape(-1))
collector.shutdown()
for _ in range(20):
    agent.gradient_step(agent.replay_buffer.sample())
start = time.perf_counter()
for _ in range({args.updates}):
    agent.gradient_step(agent.replay_buffer.sample())
print(json.dumps({{"update_s": time.perf_counter() - start, "updates": {args.updates}}}))
"""
    return _run_json([sys.executable, "-c", code], "our SAC run")


def run_omnisafe_sac(python: Path, args) -> dict:
    with tempfile.TemporaryDirectory() as out:
        cmd = [str(python), str(OMNISAFE_SIDE), "--algo", "SACLag", "--updates",
               str(args.updates), "--sac-batch", "256", "--hidden", *map(str, args.sac_hidden), "--activation", "relu",
               "--out", out]
        r = _run_json(cmd, "OmniSafe SACLag run")
    assert (r["reward_q_nets"], r["cost_q_nets"], r["policy_delay"]) == (2, 1, 2), r  # the layout ours copies
    return {"update_s": r["update_s"], "updates": r["updates"]}


def _run_json(cmd: list[str], what: str) -> dict:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"})
    if proc.returncode != 0:
        raise RuntimeError(f"{what} failed: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def rates(r: dict) -> dict:
    return {"collect_steps_per_s": r["env_steps"] / r["collect_s"], "updates_per_s": r["updates"] / r["update_s"],
            "steps_per_s": r["env_steps"] / (r["collect_s"] + r["update_s"]), "updates": r["updates"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--batch", type=int, default=4000)
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--minibatch", type=int, default=64)
    parser.add_argument("--hidden", type=int, nargs="+", default=[64, 64])
    parser.add_argument("--activation", default="tanh", choices=["tanh", "relu"])
    parser.add_argument("--algo", nargs="+", choices=["ppo", "sac"], default=["ppo", "sac"])
    parser.add_argument("--updates", type=int, default=400, help="timed SAC-Lag gradient updates per side and repeat")
    parser.add_argument("--sac-hidden", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--venv", type=Path, default=Path("/tmp/omnisafe310"))
    parser.add_argument("--compile", action="store_true",
                        help="PPO: also ours with agent.compile=true (its compile time is in its update time)")
    args = parser.parse_args()
    python, why = omnisafe_python(args.venv)
    if python is None:
        print(f"OmniSafe side skipped: {why}")
    out = {"config": {"steps": args.steps, "batch": args.batch, "epochs": args.epochs, "minibatch": args.minibatch,
                      "hidden": args.hidden, "activation": args.activation, "sac_hidden": args.sac_hidden,
                      "sac_updates": args.updates}}
    if "ppo" in args.algo:
        out.update(compare_ppo(args, python))
    if "sac" in args.algo:
        out.update(compare_sac(args, python))
    print(json.dumps(out))


def _alternating(repeats: int, python, run, names=("ours", "omnisafe")) -> dict[str, list]:
    """``run(side)`` for each side and repeat, the order reversed every other repeat
    (``bench.common.timing.interleave``); OmniSafe's skipped without its venv."""

    def timed(side):
        start = time.perf_counter()
        result = run(side)
        result["wall_s"] = time.perf_counter() - start
        return result

    def progress(side, i, r):
        print(f"{side:8s} repeat {i}: {r['line']}  ({r['wall_s']:.0f} s)", flush=True)

    sides = [side for side in names if side != "omnisafe" or python is not None]
    return interleave({side: (lambda side=side: timed(side)) for side in sides}, repeats, order="alternate",
                      on_sample=progress)


def compare_ppo(args, python) -> dict:
    def run(side):
        raw = run_omnisafe(python, args) if side == "omnisafe" else run_ours(args, compiled=side == "ours_compiled")
        r = rates(raw)
        r["line"] = (f"PPO-Lag collection {r['collect_steps_per_s']:.0f} steps/s, updates {r['updates_per_s']:.0f}/s "
                     f"({r['updates']} minibatch updates), end to end {r['steps_per_s']:.0f} steps/s")
        if side == "ours_compiled":  # its first batch compiles: the rates after it, and that batch's time
            per_batch = r["updates"] // (args.steps // args.batch)
            r["first_batch_update_s"] = raw["first_update_s"]
            r["updates_per_s_after_first_batch"] = (r["updates"] - per_batch) / (raw["update_s"] - raw["first_update_s"])
            r["line"] += (f"; first batch's update {raw['first_update_s']:.1f} s (compiling), then "
                          f"{r['updates_per_s_after_first_batch']:.0f} updates/s")
        return r

    keys = ("collect_steps_per_s", "updates_per_s", "steps_per_s", "updates")
    names = ("ours", "ours_compiled", "omnisafe") if args.compile else ("ours", "omnisafe")
    runs = _alternating(args.repeats, python, run, names)
    med = {side: {k: statistics.median(r[k] for r in rs) for k in rs[0] if k not in ("line", "wall_s")}
           for side, rs in runs.items()}
    for side, m in med.items():
        print(f"{side:8s} median: PPO-Lag collection {m['collect_steps_per_s']:.0f} steps/s, updates "
              f"{m['updates_per_s']:.0f}/s, end to end {m['steps_per_s']:.0f} steps/s")
    out = {f"{side}_{k}": round(v, 1) for side, m in med.items() for k, v in m.items()}
    if "omnisafe" in med:
        for k in keys[:3]:
            out[f"ratio_{k}"] = round(med["ours"][k] / med["omnisafe"][k], 3)
            if "ours_compiled" in med:
                out[f"ratio_compiled_{k}"] = round(med["ours_compiled"][k] / med["omnisafe"][k], 3)
    return out


def compare_sac(args, python) -> dict:
    def run(side):
        r = run_ours_sac(args) if side == "ours" else run_omnisafe_sac(python, args)
        r["updates_per_s"] = r["updates"] / r["update_s"]
        r["line"] = f"SAC-Lag {r['updates_per_s']:.1f} updates/s ({1e3 / r['updates_per_s']:.1f} ms per update)"
        return r

    med = _alternating(args.repeats, python, run).medians(lambda r: r["updates_per_s"])
    for side, m in med.items():
        print(f"{side:8s} median: SAC-Lag {m:.1f} updates/s ({1e3 / m:.1f} ms per update)")
    out = {f"sac_{side}_updates_per_s": round(m, 1) for side, m in med.items()}
    if "omnisafe" in med:
        out["ratio_sac_updates_per_s"] = round(med["ours"] / med["omnisafe"], 3)
    return out


if __name__ == "__main__":
    main()
