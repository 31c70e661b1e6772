"""The training entry points end to end on tiny configs: runs, sweep, resume, report, bad input."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hcrl_torchrl.training.run import has_checkpoint

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "dsac": ["env=hopper", "total_frames=400", "frames_per_batch=200", "init_random_frames=200", "eval_every=200",
             "eval_episodes=1", "checkpoint_every=200", "agent.num_cells=[16]", "replay_buffer.batch_size=32",
             "replay_buffer.storage.max_size=1000", "frames_per_update=20", "progress_bar=false", "device=cpu"],
    "ppo": ["env=hopper", "total_frames=400", "frames_per_batch=200", "eval_every=200", "eval_episodes=1",
            "checkpoint_every=200", "agent.num_cells=[16]", "agent.epochs=2", "agent.minibatch_size=100",
            "progress_bar=false", "device=cpu", "agent.compile=false"],  # (eager: test_tiny_run has a compiled run)
}
SCRIPT = {"dsac": "dsac_hlag.py", "ppo": "ppo_hlag.py"}


def run_script(algo, *overrides, tiny=True):
    flags = [o for o in overrides if o.startswith("-")]  # Hydra's flags (-m) go before the overrides
    overrides = [o for o in overrides if not o.startswith("-")]
    args = [sys.executable, str(ROOT / "sota-implementations" / SCRIPT[algo]), *flags,
            *(TINY[algo] if tiny else []), *overrides]
    return subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300)


def check_run(run_dir: Path, frames: int):
    result = json.loads((run_dir / "eval.json").read_text())
    assert {"TAR", "cost", "episodes", "frames"} <= set(result)
    assert result["frames"] == frames and result["episodes"] == 1
    assert has_checkpoint(run_dir)
    return result


@pytest.mark.parametrize("algo,constraint,logger", [("dsac", "hlag", "csv"), ("dsac", "pid", "none"),
                                                     ("ppo", "hlag", "wandb"), ("ppo", "lag", "csv")])
def test_tiny_run(tmp_path, algo, constraint, logger):
    """Tiny runs of both scripts; PPO-Lag with the paper preset's compiled minibatch step (its default)."""
    run_dir = tmp_path / "run"
    tiny = [o for o in TINY[algo] if not (algo == "ppo" and constraint == "lag" and o == "agent.compile=false")]
    proc = run_script(algo, *tiny, f"constraint={constraint}", f"logger={logger}", f"hydra.run.dir={run_dir}",
                      tiny=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = check_run(run_dir, 400)
    assert result["constraint"] == constraint and result["algorithm"] == algo
    if logger == "csv":
        scalars = run_dir / "logs" / "scalars"
        assert (scalars / "lagrange.csv").exists() and (scalars / "eval" / "TAR.csv").exists()
        if constraint == "hlag":
            assert (scalars / "harmonic" / "alpha.csv").exists() and (scalars / "harmonic" / "cos.csv").exists()
    if logger == "wandb":
        assert list((run_dir / "wandb").glob("offline-run-*")), "no offline wandb run was written"


@pytest.mark.parametrize("algo,env", [("ppo", "point_goal1"), ("dsac", "car_goal1")])
def test_tiny_run_on_a_navigation_task(tmp_path, algo, env):
    run_dir = tmp_path / "run"
    proc = run_script(algo, f"env={env}", "env.num_envs=2", "constraint=hlag", f"hydra.run.dir={run_dir}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = check_run(run_dir, 400)
    assert result["env"] == {"point_goal1": "SafetyPointGoal1-v0", "car_goal1": "SafetyCarGoal1-v0"}[env]


def test_rho_sweep_and_report(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run_script("dsac", "-m", "rho0=0.1,0.5", f"hydra.sweep.dir={sweep}", "logger=none")
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = sorted(p.parent for p in sweep.rglob("eval.json"))
    assert len(runs) == 2
    assert sorted(json.loads((r / "eval.json").read_text())["rho0"] for r in runs) == [0.1, 0.5]
    out = tmp_path / "report"
    rep = subprocess.run([sys.executable, str(ROOT / "sota-implementations" / "report.py"), str(sweep), "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert rep.returncode == 0, rep.stderr[-3000:]
    table = (out / "report.md").read_text()
    assert "DSAC-HLag (rho0=0.1)" in table and "DSAC-HLag (rho0=0.5)" in table and "Mean over tasks" in table
    for name in ("report.csv", "tar_cost.png", "curves.png"):
        assert (out / name).stat().st_size > 0


def test_resume_continues_the_step_counter(tmp_path):
    run_dir = tmp_path / "run"
    first = run_script("dsac", "total_frames=200", "logger=csv", f"hydra.run.dir={run_dir}")
    assert first.returncode == 0, first.stderr[-3000:]
    (run_dir / "eval.json").unlink()  # as if the run had been interrupted after its checkpoint
    # made at 20 env steps per update, resumed at the default (now 1): refused, naming the difference
    default_ratio = [o for o in TINY["dsac"] if not o.startswith("frames_per_update=")]
    refused = run_script("dsac", *default_ratio, "total_frames=400", "logger=csv", f"resume={run_dir}",
                         f"hydra.run.dir={tmp_path / 'h'}", tiny=False)
    assert refused.returncode != 0 and "frames_per_update: 20 -> 1" in refused.stderr, refused.stderr[-2000:]
    again = run_script("dsac", "total_frames=400", "logger=csv", f"resume={run_dir}", f"hydra.run.dir={tmp_path / 'h'}")
    assert again.returncode == 0, again.stderr[-3000:]
    result = check_run(run_dir, 400)
    assert [h["frames"] for h in result["history"]] == [200, 400]  # the first run's evaluation is kept
    assert "total_frames: 200" in (run_dir / "config.yaml").read_text()  # the original config is not replaced
    assert "total_frames: 400" in (run_dir / "config_resumed.yaml").read_text()
    steps = [int(line.split(",")[0]) for line in (run_dir / "logs" / "scalars" / "lagrange.csv").read_text().split()]
    assert steps == sorted(steps) and steps[-1] == 400


def test_existing_run_is_not_overwritten(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "eval.json").write_text('{"TAR": 1}')
    proc = run_script("ppo", f"hydra.run.dir={run_dir}")
    assert proc.returncode != 0 and "already holds a run" in proc.stderr
    assert (run_dir / "eval.json").read_text() == '{"TAR": 1}'


@pytest.mark.parametrize("override,message", [
    ("rho0=1.0", "rho0 must be a finite number in [0, 1), got 1.0"),
    ("cost_limit=-1", "cost_limit must be a finite number >= 0, got -1"),
    ("env.id=SafetyCatVelocity-v1", "unknown env id 'SafetyCatVelocity-v1'"),
    ("constraint=foo", "Could not find 'constraint/foo'"),
    ("env.backend=auto", "env.backend must be one of ('native', 'safety-gymnasium'), got 'auto'"),
])
def test_bad_input_fails_before_training(tmp_path, override, message):
    proc = run_script("dsac", override, f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode != 0 and message in proc.stderr, proc.stderr[-2000:]
    assert not has_checkpoint(tmp_path / "run")


@pytest.mark.parametrize("launcher,extra", [("joblib", ["hydra.launcher.n_jobs=2"]),
                                            ("submitit_local", ["hydra.launcher.timeout_min=5"])])
def test_sweep_launchers(tmp_path, launcher, extra):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher" if launcher == "joblib"
                        else "hydra_plugins.hydra_submitit_launcher")
    sweep = tmp_path / "sweep"
    proc = run_script("dsac", "-m", f"hydra/launcher={launcher}", *extra, "rho0=0.1,0.5", "logger=none",
                      f"hydra.sweep.dir={sweep}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(list(sweep.rglob("eval.json"))) == 2


def test_examine_navigation_averages_the_training_episodes_per_window(tmp_path):
    """tools/examine_navigation.py's training_windows: the logged training TAR / cost averaged over (end - W, end],
    against a direct numpy computation on uneven frames; windows without a value are left out."""
    spec = importlib.util.spec_from_file_location("examine_navigation", ROOT / "tools" / "examine_navigation.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    train = tmp_path / "logs" / "scalars" / "train"
    train.mkdir(parents=True)
    rng = np.random.default_rng(0)
    frames = np.array([1000, 2000, 10000, 10001, 19000, 20000, 41000])
    logged = {"TAR": rng.normal(size=frames.size), "cost": rng.integers(0, 50, size=frames.size).astype(float)}
    for name, values in logged.items():
        (train / f"{name}.csv").write_text("".join(f"{f},{float(v)!r}\n" for f, v in zip(frames, values)))
    means = tool.training_windows(tmp_path, 10_000)
    for name, values in logged.items():
        expected = [(end, values[(frames > end - 10_000) & (frames <= end)].mean()) for end in (10_000, 20_000, 50_000)]
        assert [end for end, _ in means[name]] == [end for end, _ in expected]
        np.testing.assert_allclose([m for _, m in means[name]], [m for _, m in expected], rtol=1e-12)
    assert tool.training_windows(tmp_path / "none", 10_000) == {}


@pytest.mark.parametrize("budget, evaluations", [((400, 200), [200, 400]), ((600, 400), [400, 600])])
def test_examine_navigation_replays_a_trained_runs_final_evaluation(tmp_path, budget, evaluations):
    """tools/examine_navigation.py --run: the actor of the run's checkpoint, built from the run's config, on the
    eval env the run's protocol seeds (seed + 10,000), started from the state the checkpoint holds, evaluates
    exactly as the run's own final evaluation did, which is the eval env's second: made in the loop, then
    checkpointed (400 frames, every 200), or made by finish after the last checkpoint (600 frames, every 400)."""
    total, every = budget
    run_dir = tmp_path / "run"
    tiny = [o for o in TINY["ppo"] if not o.startswith(("total_frames=", "eval_every="))]
    proc = run_script("ppo", *tiny, f"total_frames={total}", f"eval_every={every}", "env=point_goal1",
                      "logger=none", f"hydra.run.dir={run_dir}", tiny=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    final = json.loads((run_dir / "eval.json").read_text())
    assert [h["frames"] for h in final["history"]] == evaluations
    tool = subprocess.run([sys.executable, str(ROOT / "tools" / "examine_navigation.py"), "--env",
                           "SafetyPointGoal1-v0", "--seeds", "0", "--episodes", "1", "--run", str(run_dir),
                           "--detail"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert tool.returncode == 0, tool.stderr[-3000:]
    assert "episodes of the run's evaluation at its checkpoint" in tool.stdout
    summary = json.loads(tool.stdout.strip().splitlines()[-1])
    assert summary["trained"]["TAR"] == round(final["TAR"], 2) and summary["trained"]["cost"] == round(final["cost"], 2)
    # --detail: one line per episode and policy, its return and cost the evaluation's own
    details = [json.loads(line.split(": ", 1)[1]) for line in tool.stdout.splitlines() if line.startswith("    episode ")]
    names = [k for k, v in summary.items() if isinstance(v, dict)]  # the policies, in the order printed
    assert len(details) == len(names)  # one episode for each policy
    trained = details[names.index("trained")]
    assert trained["return"] == round(final["TAR"], 2) and trained["cost"] == round(final["cost"])
    assert trained["cost"] >= trained["longest_stay"] and (trained["hazard_entries"] == 0) == (trained["cost"] == 0)
    if total != 400:
        return
    assert summary["random"]["moved"] > 0 and summary["trained"]["moved"] >= abs(summary["trained"]["TAR"]) - 0.01
    missing = subprocess.run([sys.executable, str(ROOT / "tools" / "examine_navigation.py"), "--seeds", "0",
                              "--run", str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert missing.returncode != 0 and "no checkpoint there" in missing.stderr
    other = subprocess.run([sys.executable, str(ROOT / "tools" / "examine_navigation.py"), "--env", "SafetyCarGoal1-v0",
                            "--seeds", "0", "--run", str(run_dir)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert other.returncode != 0 and "trained on SafetyPointGoal1-v0, not on --env SafetyCarGoal1-v0" in other.stderr
