"""The report: every paper value it prints is the data file's (read back from the printed tables), unfinished
runs are reported as such, missing cells are named, random-policy rows per task, env steps and gradient
updates as shares of the paper's budget (the updates checked against the agents' own count), and the
lr-schedule horizon of each cell."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from hcrl_torchrl.training.report import PAPER, PAPER_FILE, gradient_updates, write_report

ROOT = Path(__file__).resolve().parents[1]
WALKER, HOPPER = "SafetyWalker2dVelocity-v1", "SafetyHopperVelocity-v1"


def fake_run(root, env, algorithm, constraint, seed, tar, cost, frames, finished=True, name=None, rho0=0.9,
             schedule_frames=None, cost_limit=0.0, lambda0=0.1, beta1=1e-5, frames_per_update=20, **constraint_cfg):
    run = root / env / (name or f"{algorithm}_{constraint}_seed{seed}")
    run.mkdir(parents=True)
    history = [{"TAR": tar * f / frames if frames else tar, "cost": cost, "frames": f, "episodes": 1}
               for f in ((frames // 2, frames) if frames else (0,))]
    spec = {"name": constraint}
    if constraint in ("lag", "hlag"):
        spec.update(lambda0=lambda0, lr=beta1)
    elif constraint == "pid":
        spec.update(lambda0=lambda0)
    spec.update(constraint_cfg)
    config = {"algorithm": {"name": algorithm if algorithm != "random" else "ppo"}, "constraint": spec,
              "env": {"id": env, "num_envs": 1}, "seed": seed, "rho0": rho0, "cost_limit": cost_limit,
              "total_frames": frames or 10_000_000, "schedule_frames": schedule_frames, "frames_per_batch": 1000,
              "frames_per_update": frames_per_update, "init_random_frames": 10_000,
              "agent": {"epochs": 10, "minibatch_size": 64}}
    if algorithm == "ppo":
        config["frames_per_batch"] = 20_000
    OmegaConf.save(OmegaConf.create(config), run / "config.yaml")
    if finished:
        (run / "eval.json").write_text(json.dumps({**history[-1], "algorithm": algorithm, "constraint": constraint,
                                                   "env": env, "seed": seed, "rho0": rho0, "cost_limit": cost_limit,
                                                   "history": history}))
    else:
        (run / "progress.json").write_text(json.dumps({"frames": frames, "total_frames": 2 * frames,
                                                       "history": history}))


def tables(text: str) -> dict[str, list[dict]]:
    """Every markdown table of the report under its '## ' heading, as rows of {column: cell}."""
    out, heading, header = {}, None, None
    for line in text.splitlines():
        if line.startswith("## "):
            heading, header = line[3:], None
        elif line.startswith("|") and header is None:
            header = [c.strip() for c in line.strip("|").split("|")]
            out[heading] = []
        elif line.startswith("|---"):
            continue
        elif line.startswith("|"):
            out[heading].append(dict(zip(header, (c.strip() for c in line.strip("|").split("|")))))
        else:
            header = None if not line.strip() else header
    return out


def pm(cell: str) -> list[float]:
    mean, std = cell.split(" ± ")
    return [float(mean), float(std)]


def at_paper_settings(method: str) -> bool:
    """No setting in the name other than the paper's defaults (rho0 0.9, cost limit 0, lambda0 0.1, beta1 1e-5)."""
    wanted = {"rho0": "0.9", "d": "0", "lambda0": "0.1", "beta1": "1e-05"}
    return all(wanted.get(k, v) == v for k, v in re.findall(r"(rho0|d|lambda0|beta1)=([^,)]+)", method))


def base(method: str) -> str:
    return method.split(" (")[0]


def expected_paper_entry(heading: str, row: dict) -> dict | None:
    """The data file's entry for a printed row, looked up here from the row's own labels."""
    if heading.startswith("Per task"):
        table = "table6_off_policy" if base(row["method"]).startswith("DSAC") else "table7_on_policy"
        return PAPER[table].get(base(row["method"]), {}).get(row["task"])
    if heading.startswith("Mean over tasks"):
        return PAPER["table2_mean_over_10_tasks"].get(base(row["method"]))
    setting = row["setting"]
    if heading.startswith("Table 3"):
        return PAPER["table3_rho_walker2d_dsac_hlag"][setting.removeprefix("rho0=")]
    if heading.startswith("Table 4"):
        keys = {"lambda0=0.1, beta1=1e-05": "lambda0=0.1 (default)", "lambda0=1, beta1=1e-05": "lambda0=1.0",
                "lambda0=0.1, beta1=0.0001": "beta1=1e-4"}
        return PAPER["table4_multiplier_walker2d_dsac_hlag"][keys[setting]]
    if heading.startswith("Table 5"):
        method, limit = setting.split(", d=")
        default = " (default)" if limit == "0" else ""
        return PAPER["table5_cost_limit_walker2d"][f"{method}, cost limit {limit}{default}"]
    raise AssertionError(f"unexpected table {heading!r}")


def test_paper_data_file_is_the_shared_copy_and_names_its_source():
    shared = ROOT.parent / "shared" / "paper" / "results.json"
    if shared.exists():
        assert PAPER_FILE.read_bytes() == shared.read_bytes()
    assert "Harmonic Constrained Reinforcement Learning" in PAPER["source"]
    assert len(PAPER["table6_off_policy"]["DSAC-HLag"]) == 10 and len(PAPER["table7_on_policy"]["PPO-HLag"]) == 10


def test_report_tables_paper_values_budgets_partial_runs_and_random_rows(tmp_path):
    root = tmp_path / "results"
    for seed, tar in ((0, 100.0), (1, 200.0)):
        fake_run(root, HOPPER, "dsac", "hlag", seed, tar, 2.0, 300_000)
        fake_run(root, HOPPER, "dsac", "lag", seed, tar / 2, 8.0, 300_000)
        fake_run(root, HOPPER, "random", "none", seed, 10.0 + seed, 0.0, 0, name=f"random_seed{seed}")
        fake_run(root, WALKER, "random", "none", seed, 1.0, 0.5, 0, name=f"random_seed{seed}")
    fake_run(root, HOPPER, "ppo", "lag", 0, 900.0, 3.0, 300_000, schedule_frames=10_000_000)
    fake_run(root, WALKER, "dsac", "hlag", 0, 50.0, 1.0, 100_000, finished=False)
    for rho0 in (0.1, 0.5):  # Table 3
        fake_run(root, WALKER, "dsac", "hlag", 0, 40.0, 1.0, 300_000, rho0=rho0, name=f"rho{rho0}")
    fake_run(root, WALKER, "dsac", "hlag", 0, 41.0, 1.0, 300_000, lambda0=1.0, name="lambda1")  # Table 4
    fake_run(root, WALKER, "dsac", "hlag", 0, 42.0, 1.0, 300_000, beta1=1e-4, name="beta1e-4")
    fake_run(root, WALKER, "dsac", "hlag", 0, 43.0, 1.0, 300_000, cost_limit=20.0, name="hlag_d20")  # Table 5
    fake_run(root, WALKER, "dsac", "pid", 0, 44.0, 1.0, 300_000, cost_limit=20.0, name="pid_d20")
    fake_run(root, WALKER, "dsac", "pid", 0, 45.0, 1.0, 300_000, name="pid_d0")
    out = write_report([root], tmp_path / "report")
    text = (tmp_path / "report" / "report.md").read_text()
    printed = tables(text)
    per_task = printed["Per task (layout of the paper's Tables 6 and 7)"]
    hopper = {r["method"]: r for r in per_task if r["task"] == HOPPER}
    row = hopper["DSAC-HLag (rho0=0.9, lr over total, d=0, lambda0=0.1, beta1=1e-05)"]
    assert row["n"] == "2" and row["ours: TAR"] == "150.0 ± 50.0" and row["ours: cost"] == "2.0 ± 0.0"
    assert row["env steps (share of paper's)"] == "300k (30% of 1M)"
    # 291 batches of 1,000 frames after the 10k warm-up, 50 updates each, of the paper's 1M iterations
    assert row["gradient updates (share of paper's)"] == "14.55k (1.46% of 1M)"
    assert row["lr schedule over"] == "300k (= total_frames)"
    ppo = next(r for m, r in hopper.items() if m.startswith("PPO-Lag"))
    assert ppo["lr schedule over"] == "10M" and ppo["env steps (share of paper's)"] == "300k (3% of 10M)"
    assert ppo["gradient updates (share of paper's)"] == "46.95k (paper's: unknown)"  # 15 x 10 x ceil(20000/64)
    # one random-policy row per task, first, with no budget and no paper value
    randoms = [r for r in per_task if r["method"] == "Random (uniform)"]
    assert [r["task"] for r in randoms] == [HOPPER, WALKER]
    assert randoms[0]["ours: TAR"] == "10.5 ± 0.5" and randoms[0]["paper: TAR"] == "–"
    assert randoms[0]["gradient updates (share of paper's)"] == "0"
    assert per_task[0]["method"] == "Random (uniform)"
    walker = next(r for r in per_task if r["task"] == WALKER and r["n"].endswith("(1 unfinished)"))
    assert walker["env steps (share of paper's)"] == "100k (10% of 1M)"
    assert "Missing cells" in text and f"{WALKER} × DSAC-Lag" in ", ".join(out["missing"])
    # Walker2d has no PPO run at all: its PPO cells are not missing, they are not in the grid
    assert not any(cell.startswith(f"{WALKER} × PPO") for cell in out["missing"]), out["missing"]
    # every printed paper value is the data file's; every cell at the paper's settings has one
    checked = 0
    # the pivoted table and the common-task means print paper values too: checked against the per-task table and
    # the file by their own tests below
    derived = ("Per task at a glance", "Mean over the tasks in common")
    for heading, rows in printed.items():
        if heading in derived:
            continue
        for r in rows:
            entry = expected_paper_entry(heading, r) if r.get("method") != "Random (uniform)" else None
            if heading.startswith("Per task") and at_paper_settings(r["method"]) and entry is not None:
                assert r["paper: TAR"] != "–", r
            if r["paper: TAR"] == "–":
                assert r["paper: cost"] == "–"
                continue
            assert entry is not None, (heading, r)
            assert pm(r["paper: TAR"]) == entry["tar"] and pm(r["paper: cost"]) == entry["cost"], (heading, r)
            checked += 2
    assert {h.split(":")[0] for h in printed} >= {"Table 3", "Table 4", "Table 5"}
    assert len(printed["Table 4: multiplier initial value and rate (DSAC-HLag, Walker2d)"]) == 3
    assert checked >= 2 * (3 + 3 + 3 + 4 + 3)  # per-task, mean, Tables 3, 4 (3 rows), 5 (4 rows)
    assert "1M DSAC-T iterations" in text and "PPO, unknown" in text  # the updates assumption is stated
    for name in ("report.csv", "tar_cost.png", "curves.png", "curves_updates.png"):
        assert (tmp_path / "report" / name).stat().st_size > 0


@pytest.mark.parametrize("algo,overrides,expected", [
    # 3 batches of 200 frames; the warm-up ends inside the second: 2 batches of 200 // 20 updates
    ("dsac", ["frames_per_batch=200", "init_random_frames=300", "frames_per_update=20"], 2 * 10),
    ("dsac", ["frames_per_batch=200", "init_random_frames=200", "frames_per_update=500"], 3 * 1),  # >= 1 a batch
    # 3 batches x 2 epochs x 4 minibatches (64, 64, 64 and a short 8)
    ("ppo", ["frames_per_batch=200", "agent.epochs=2", "agent.minibatch_size=64", "agent.compile=false"], 3 * 2 * 4),
])
def test_gradient_updates_match_the_agents_own_count(tmp_path, monkeypatch, algo, overrides, expected):
    """The report's arithmetic against the updates a tiny real run makes, counted where they happen
    (SACAgent.gradient_step; one PPO loss forward per minibatch)."""
    from hydra import compose, initialize_config_dir

    from hcrl_torchrl.objectives import LagrangianPPOLoss
    from hcrl_torchrl.training.agents import SACAgent
    from hcrl_torchrl.training.loop import train

    count = {"n": 0}
    cls, attr = (SACAgent, "gradient_step") if algo == "dsac" else (LagrangianPPOLoss, "forward")
    original = getattr(cls, attr)

    def counted(self, *args, **kwargs):
        count["n"] += 1
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, attr, counted)
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(f"{algo}_hlag", overrides=["constraint=lag", "total_frames=600", "eval_every=600",
                                                 "eval_episodes=1", "checkpoint_every=600", "agent.num_cells=[8]",
                                                 "replay_buffer.batch_size=16", "replay_buffer.storage.max_size=1000", "logger=none",
                                                 "progress_bar=false", "device=cpu", *overrides]
                      if algo == "dsac" else ["constraint=lag", "total_frames=600", "eval_every=600",
                                              "eval_episodes=1", "checkpoint_every=600", "agent.num_cells=[8]",
                                              "logger=none", "progress_bar=false", "device=cpu", *overrides])
    torch.manual_seed(0)
    result = train(cfg, algo, tmp_path / "run")
    assert result["frames"] == 600
    config = OmegaConf.to_container(OmegaConf.load(tmp_path / "run" / "config.yaml"))
    assert gradient_updates(config, algo, 600) == count["n"] > 0
    assert count["n"] == expected


def test_report_script_prints_and_names_its_files(tmp_path, monkeypatch, capsys):
    import runpy
    import sys

    root = tmp_path / "results"
    fake_run(root, HOPPER, "random", "none", 0, 10.0, 0.0, 0, name="random_seed0")
    fake_run(root, HOPPER, "dsac", "lag", 0, 10.0, 0.0, 20_000, frames_per_update=1)
    monkeypatch.setattr(sys, "argv", ["report.py", str(root), "--out", str(tmp_path / "out")])
    runpy.run_path(str(ROOT / "sota-implementations" / "report.py"), run_name="__main__")
    printed = capsys.readouterr().out
    assert "| SafetyHopperVelocity-v1 | DSAC-Lag | 1 |" in printed
    assert "11k (1.1% of 1M)" in printed  # 11 batches of 1,000 frames from the 10k warm-up on, 1 update a frame
    assert "curves_updates.png" in printed


def test_random_baseline_is_the_trained_runs_evaluation_of_a_random_policy(tmp_path):
    """random_baseline writes an eval.json as a finished run does (frames 0, eval_episodes episodes), through
    Run: the same seed gives the same result, another seed another."""
    from hydra import compose, initialize_config_dir

    from hcrl_torchrl.training.random_baseline import evaluate_random

    results = []
    for seed, name in ((0, "a"), (0, "b"), (1, "c")):
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            cfg = compose("ppo_hlag", overrides=["constraint=none", f"seed={seed}", "eval_episodes=2", "device=cpu",
                                                 "progress_bar=false"])
        evaluate_random(cfg, tmp_path / name)
        results.append(json.loads((tmp_path / name / "eval.json").read_text()))
    assert results[0]["algorithm"] == "random" and results[0]["frames"] == 0 and results[0]["episodes"] == 2
    assert results[0]["TAR"] == results[1]["TAR"] != results[2]["TAR"]
    out = write_report([tmp_path], tmp_path / "report")
    assert [r["method"] for r in out["rows"]] == ["Random (uniform)"] and out["rows"][0]["seeds"] == 3


def _write_trace(run_dir: Path, frames, stats: dict, lagrange) -> None:
    harmonic = run_dir / "logs" / "scalars" / "harmonic"
    harmonic.mkdir(parents=True)
    for key, values in stats.items():
        (harmonic / f"{key}.csv").write_text("".join(f"{f},{v}\n" for f, v in zip(frames, values)))
    (run_dir / "logs" / "scalars" / "lagrange.csv").write_text("".join(f"{f},{v}\n" for f, v in zip(frames, lagrange)))


def _solves(cases, seed):
    """Statistics of real solves (hcrl_torchrl.harmonic, adaptive rho, rho0 0.9) on random gradients, one per
    (scale of g_c, lambda, share of g_r mixed into g_c): the logged statistics, the true (||g_c|| / ||g_r||,
    w_c / w_r) of each, and the lambdas."""
    from hcrl_torchrl.harmonic import gram, harmonic_weights

    gen = torch.Generator().manual_seed(seed)
    stats, truth, lams = {k: [] for k in ("alpha", "cos", "rho", "norm_ratio", "dot_r", "dot_c")}, [], []
    for scale, lam, mix in cases:
        g_r = torch.randn(50, generator=gen, dtype=torch.float64)
        g_c = scale * torch.randn(50, generator=gen, dtype=torch.float64) + mix * g_r
        s = harmonic_weights(gram(g_r, g_c), lam, 0.9, adaptive=True)
        for key in stats:
            stats[key].append(float(getattr(s, key)))
        truth.append((float(g_c.norm() / g_r.norm()), float(s.w_c / s.w_r)))
        lams.append(lam)
    return stats, truth, lams


def test_the_harmonic_step_is_reconstructed_from_the_logged_statistics(tmp_path):
    """Statistics of real solves (hcrl_torchrl.harmonic on random gradients, the cost binding and not): the
    reconstruction finds ||g_c|| / ||g_r|| and the effective multiplier w_c / w_r of each solve."""
    from hcrl_torchrl.training.mechanism import harmonic_trace, reconstruct, summarise

    # a* = 0 (cost binding) three times, a* = 1 once, then interior a* (both decrease equally)
    stats, truth, lams = _solves(((0.02, 0.1, -0.01), (0.5, 0.3, -0.25), (3.0, 2.0, -1.5), (0.05, 0.1, -0.025),
                                  (1.0, 1.0, 0.0), (1.0, 0.5, 0.2)), seed=0)
    run_dir = tmp_path / "run"
    _write_trace(run_dir, [1000 * (i + 1) for i in range(len(lams))], stats, lams)
    assert 0 < stats["alpha"][-1] < 1 and stats["alpha"][0] == 0 and stats["alpha"][2] == 1
    trace = harmonic_trace(run_dir)
    rec = reconstruct(trace)
    for i, (ratio, lambda_eff) in enumerate(truth):
        assert rec["grad_ratio"][i] == pytest.approx(ratio, rel=0.01), i
        assert rec["lambda_eff"][i] == pytest.approx(lambda_eff, rel=0.01), i
        assert rec["fit_error"][i] < 0.01
    summary = summarise(trace)
    assert summary["batches"] == 6 and summary["alpha0_share"] == pytest.approx(3 / 6)
    assert summary["alpha1_share"] == pytest.approx(1 / 6)
    assert harmonic_trace(tmp_path / "nothing") is None


def test_the_report_says_per_task_what_the_harmonic_step_reduced_to(tmp_path):
    """Per task and HLag method, the seeds' logged batches pooled: real solves with a small cost gradient (the
    cost binding, a* = 0) read as the fixed-size push with the true median w_c / w_r over lambda; balanced ones
    (a* interior) as the Lagrangian direction; beside each, the method's TAR / cost and its Lagrangian twin's."""
    root = tmp_path / "results"
    binding = [(0.003, 0.1, -0.002), (0.006, 0.1, -0.004)]  # ||g_c|| / ||g_r|| about 0.005
    truths = []
    for seed, tar in ((0, 900.0), (1, 1000.0)):
        fake_run(root, HOPPER, "dsac", "hlag", seed, tar, 0.0, 20_000)
        stats, truth, lams = _solves(binding, seed=seed)
        assert all(a == 0 for a in stats["alpha"])
        _write_trace(root / HOPPER / f"dsac_hlag_seed{seed}", [10_000, 20_000], stats, lams)
        truths += [t[1] / lam for t, lam in zip(truth, lams)]
    fake_run(root, HOPPER, "dsac", "lag", 0, 300.0, 80.0, 20_000)
    fake_run(root, WALKER, "dsac", "hlag", 0, 50.0, 2.0, 20_000)
    stats, truth, lams = _solves([(1.0, 0.5, 0.2), (1.2, 0.5, 0.3)], seed=2)
    assert all(0.05 < a < 0.95 for a in stats["alpha"])
    _write_trace(root / WALKER / "dsac_hlag_seed0", [10_000, 20_000], stats, lams)
    write_report([root], tmp_path / "out")
    rows = {r["task"]: r for r in tables((tmp_path / "out" / "report.md").read_text())[
        "What the harmonic step reduced to, per task"]}
    hopper, walker = rows[HOPPER], rows[WALKER]
    assert hopper["seeds"] == "2" and hopper["push along g_c"] == "100%"
    assert hopper["the step reduced to"].startswith("fixed-size push along g_c,")
    assert "‖g_c‖ < 0.01 ‖g_r‖" in hopper["the step reduced to"]
    assert float(hopper["λ_eff / λ"].replace(",", "")) == pytest.approx(float(np.median(truths)), rel=0.02)
    assert hopper["TAR / cost"] == "950.0 / 0.0" and hopper["Lag twin: TAR / cost"] == "300.0 / 80.0"
    assert walker["the step reduced to"].startswith("balanced push (a* interior)")
    assert walker["push along g_c"] == walker["push along g_r"] == "0%" and walker["Lag twin: TAR / cost"] == "–"


def test_the_report_summarises_the_harmonic_step_with_two_constraints(tmp_path):
    """K = 2: statistics of real solves (harmonic_weights_k on random gradients, one cost conflicting with the
    reward, the other aligned or conflicting) written as a run logs them; the summary's shares, multipliers and
    improvement ratios are those of the solves, and the report's row lists them per objective."""
    from hcrl_torchrl.harmonic import gram_matrix, harmonic_weights_k
    from hcrl_torchrl.training.mechanism import harmonic_trace, harmonic_trace_k, summarise_k

    gen = torch.Generator().manual_seed(3)
    frames, solves, lams = [10_000 * (i + 1) for i in range(6)], [], []
    for i in range(6):
        g_r = torch.randn(40, generator=gen, dtype=torch.float64)
        mix = -0.6 if i % 2 else 0.4  # cost 1 conflicts with the reward in every other batch
        g_c = torch.stack([torch.randn(40, generator=gen, dtype=torch.float64) - 0.8 * g_r,
                           torch.randn(40, generator=gen, dtype=torch.float64) + mix * g_r])
        lam = torch.tensor([0.5, 0.1 * i], dtype=torch.float64)
        solves.append(harmonic_weights_k(gram_matrix(g_r, g_c), lam, 0.9, adaptive=True))
        lams.append(lam)
    base = tmp_path / "run" / "logs" / "scalars"
    def write(name, values):
        path = base / f"{name}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("".join(f"{f},{float(v)}\n" for f, v in zip(frames, values)))
    for i in range(3):
        write(f"harmonic/alpha/{i}", [s.alpha[i] for s in solves])
    for k in range(2):
        for name in ("cos", "dot_c", "lambda_eff"):
            write(f"harmonic/{name}/{k}", [getattr(s, name)[k] for s in solves])
        write(f"lagrange/{k}", [lam[k] for lam in lams])
    write("harmonic/dot_r", [s.dot_r for s in solves])
    assert harmonic_trace(tmp_path / "run") is None  # the one-cost reader does not take it
    summary = summarise_k(harmonic_trace_k(tmp_path / "run"))
    alpha = torch.stack([s.alpha for s in solves]).numpy()
    assert summary["batches"] == 6
    assert summary["alpha_mean"] == pytest.approx(alpha.mean(axis=0).tolist())
    assert summary["active_share"] == pytest.approx((alpha > 1e-6).mean(axis=0).tolist())
    assert summary["lead_share"] == pytest.approx([float(np.mean(alpha.argmax(axis=1) == i)) for i in range(3)])
    assert 0 < min(summary["active_share"][1:]) and sum(summary["lead_share"]) == pytest.approx(1.0)
    for k in range(2):
        assert summary["lambda_eff_median"][k] == pytest.approx(
            float(np.median([float(s.weights[k + 1] / s.weights[0]) for s in solves])))
        assert summary["improvement_median"][k] == pytest.approx(
            float(np.median([float(s.dot_c[k] / s.dot_r) for s in solves])))
        assert summary["lagrange_median"][k] == pytest.approx(float(np.median([float(l[k]) for l in lams])))
    assert harmonic_trace_k(tmp_path / "nothing") is None

    root = tmp_path / "results"
    fake_run(root, HOPPER, "ppo", "hlag", 0, 500.0, 20.0, 60_000, cost_limit=[25.0, 100.0])
    import shutil
    shutil.copytree(base.parent, root / HOPPER / "ppo_hlag_seed0" / "logs", dirs_exist_ok=True)
    write_report([root], tmp_path / "out")
    (row,) = tables((tmp_path / "out" / "report.md").read_text())[
        "The harmonic step with several constraints (K ≥ 2)"]
    assert row["batches"] == "6"
    assert row["mean a* (r / costs)"] == " / ".join(f"{a:.2f}" for a in summary["alpha_mean"])
    assert row["λ_eff,k"] == " / ".join(f"{v:.3g}" for v in summary["lambda_eff_median"])


def test_replay_ratio_compares_at_equal_env_steps_and_at_equal_updates(tmp_path):
    """Runs differing only in frames_per_update: each ratio's final evaluation, and its first evaluation after
    the group's smallest final update count (counted from each run's config, as the agents count them)."""
    root = tmp_path / "results"
    for seed, tar in ((0, 100.0), (1, 120.0)):  # histories at 10k and 20k env steps, TAR scaled by frames
        fake_run(root, HOPPER, "dsac", "lag", seed, tar, 8.0, 20_000, name=f"dsac_lag_fpu1_seed{seed}",
                 frames_per_update=1)
    fake_run(root, HOPPER, "dsac", "lag", 0, 50.0, 4.0, 20_000, name="dsac_lag_fpu20_seed0")
    fake_run(root, WALKER, "dsac", "lag", 0, 70.0, 0.0, 20_000, name="dsac_lag_fpu20_seed0")  # one ratio only
    fake_run(root, HOPPER, "ppo", "lag", 0, 30.0, 0.0, 20_000)
    write_report([root], tmp_path / "out")
    rows = tables((tmp_path / "out" / "report.md").read_text())[
        "Replay ratio (DSAC runs that differ only in frames per update)"]
    assert [(r["task"], r["method"], r["env steps per update"]) for r in rows] == [
        (HOPPER, "DSAC-Lag", "1"), (HOPPER, "DSAC-Lag", "20")]
    fpu1, fpu20 = rows
    # ratio 20: 11 batches of 1,000 frames from the 10k warm-up on, 50 updates each -> U = 550
    assert fpu20["equal env steps: steps, updates"] == "20k, 550" and pm(fpu20["TAR"]) == [50.0, 0.0]
    assert fpu20["equal updates (U): steps, updates"] == "(550) 20k, 550" and pm(fpu20["TAR at U"]) == [50.0, 0.0]
    # ratio 1: 11k updates at 20k env steps; at 10k it had made 1,000 >= 550 (the first evaluation past U)
    assert fpu1["equal env steps: steps, updates"] == "20k, 11k" and pm(fpu1["TAR"]) == [110.0, 10.0]
    assert pm(fpu1["cost"]) == [8.0, 0.0] and pm(fpu1["cost at U"]) == [8.0, 0.0]
    assert fpu1["equal updates (U): steps, updates"] == "(550) 10k, 1k" and pm(fpu1["TAR at U"]) == [55.0, 5.0]
    assert (tmp_path / "out" / "replay_ratio.png").stat().st_size > 0


def test_the_compact_table_is_the_per_task_table_pivoted(tmp_path):
    root = tmp_path / "results"
    fake_run(root, HOPPER, "random", "none", 0, 15.0, 0.0, 0, name="random_seed0")
    fake_run(root, HOPPER, "ppo", "lag", 0, 400.0, 90.0, 300_000)
    fake_run(root, HOPPER, "ppo", "lag", 1, 500.0, 70.0, 300_000, finished=False)
    fake_run(root, WALKER, "ppo", "hlag", 0, 300.0, 0.0, 300_000)
    write_report([root], tmp_path / "out")
    found = tables((tmp_path / "out" / "report.md").read_text())
    long = {(r["task"], r["method"]): r for r in found["Per task (layout of the paper's Tables 6 and 7)"]}
    compact = {r["task"]: r for r in found["Per task at a glance"]}
    assert set(compact) == {HOPPER, WALKER}
    for (task, method), row in long.items():
        cell = compact[task][method]
        tar, cost = pm(row["ours: TAR"])[0], pm(row["ours: cost"])[0]
        assert cell.startswith(f"{tar:.1f} / {cost:.1f}"), (task, method, cell)
        if row["paper: TAR"] != "–":
            assert cell.endswith(f"[{pm(row['paper: TAR'])[0]} / {pm(row['paper: cost'])[0]}]"), cell
    assert compact[HOPPER]["PPO-Lag"].startswith("450.0 / 80.0 (n=2, 1 unfinished, ")
    assert compact[HOPPER]["Random (uniform)"] == "15.0 / 0.0" and compact[WALKER]["PPO-Lag"] == ""
    assert compact[WALKER]["PPO-HLag"].endswith(
        f"[{PAPER['table7_on_policy']['PPO-HLag'][WALKER]['tar'][0]} / "
        f"{PAPER['table7_on_policy']['PPO-HLag'][WALKER]['cost'][0]}]")


def test_the_common_task_mean_compares_methods_on_the_same_tasks(tmp_path):
    root = tmp_path / "results"
    fake_run(root, HOPPER, "random", "none", 0, 15.0, 1.0, 0, name="random_seed0")
    fake_run(root, HOPPER, "ppo", "lag", 0, 400.0, 90.0, 300_000)
    fake_run(root, WALKER, "ppo", "lag", 0, 1000.0, 0.0, 300_000)  # PPO-HLag has no Walker2d cell
    fake_run(root, HOPPER, "ppo", "hlag", 0, 500.0, 40.0, 300_000)
    fake_run(root, HOPPER, "dsac", "lag", 0, 200.0, 70.0, 20_000)  # the only DSAC method: no comparison
    write_report([root], tmp_path / "out")
    rows = tables((tmp_path / "out" / "report.md").read_text())["Mean over the tasks in common"]
    assert [(r["algorithm"], r["tasks"], r["method"]) for r in rows] == [
        ("ppo", "1: HopperVelocity-v1", "PPO-HLag"), ("ppo", "1: HopperVelocity-v1", "PPO-Lag")]
    hlag, lag = rows
    assert (float(lag["ours: TAR"]), float(lag["ours: cost"])) == (400.0, 90.0)  # not the mean with Walker2d
    assert (float(hlag["ours: TAR"]), float(hlag["ours: cost"])) == (500.0, 40.0)
    paper = PAPER["table7_on_policy"]["PPO-Lag"][HOPPER]
    assert (float(lag["paper: TAR"]), float(lag["paper: cost"])) == (paper["tar"][0], paper["cost"][0])
    assert (float(lag["random: TAR"]), float(lag["random: cost"])) == (15.0, 1.0)


def test_the_binding_section_reads_each_runs_lambda_and_training_cost_against_the_limit(tmp_path):
    """Runs with d > 0 and a logged multiplier: the final cost and the training cost of the last 10% of env steps
    against 1.2 d (checked against numpy on the logged files), lambda at the end, OmniSafe's published value of
    the matching algorithm, lambda.png; a d = 0 run is not in the section."""
    from hcrl_torchrl.training.report.binding import OMNISAFE

    rng = np.random.default_rng(0)
    logged = {}
    for seed, (cost, tail_level) in enumerate(((20.0, 24.0), (28.0, 38.0))):
        fake_run(tmp_path, HOPPER, "ppo", "lag", seed, 900.0 + seed, cost, 100_000, cost_limit=25.0)
        scalars = tmp_path / HOPPER / f"ppo_lag_seed{seed}" / "logs" / "scalars"
        (scalars / "train").mkdir(parents=True)
        frames = np.arange(20_000, 100_001, 20_000)
        train_cost = np.r_[rng.uniform(50, 90, len(frames) - 1), tail_level]  # only the last batch is in the tail
        lam = rng.uniform(0.1, 2.0, len(frames))
        (scalars / "train" / "cost.csv").write_text("".join(f"{f},{c}\n" for f, c in zip(frames, train_cost)))
        (scalars / "lagrange.csv").write_text("".join(f"{f},{v}\n" for f, v in zip(frames, lam)))
        logged[seed] = (cost, tail_level, lam[-1])
    fake_run(tmp_path, HOPPER, "ppo", "hlag", 0, 800.0, 60.0, 100_000, cost_limit=0.0)  # d = 0: not listed
    write_report([tmp_path], tmp_path / "out")
    rows = tables((tmp_path / "out" / "report.md").read_text())["Does the constraint bind? (runs with a cost limit d > 0)"]
    assert [r["method"] for r in rows] == ["PPO-Lag"]
    row = rows[0]
    costs, tails, lams = zip(*logged.values())
    assert pm(row["cost"]) == pytest.approx([np.mean(costs), np.std(costs)], abs=0.05)
    assert pm(row["training cost, last 10%"]) == pytest.approx([np.mean(tails), np.std(tails)], abs=0.05)
    assert float(row["lambda at end"]) == pytest.approx(np.mean(lams), rel=1e-2)
    assert row["binds"] == "no"  # final cost 24 <= 1.2 d, but the training cost 31 > 1.2 * 25
    omnisafe = next(e for e in OMNISAFE["entries"] if e["env"] == HOPPER and e["ours"] == "PPO-Lag")
    assert row["OmniSafe (budget)"].startswith(f"PPOLag: {omnisafe['reward'][0]:.1f}")
    assert (tmp_path / "out" / "lambda.png").stat().st_size > 0


def test_runs_that_differ_in_a_constraint_setting_are_separate_cells(tmp_path):
    """Campaign variants are not pooled: the harmonic step's inactive-step rule, and K = 2 runs whose limits differ
    only in the second component, make their own rows (named by what differs), in the main table and per
    constraint in the binding table."""
    for seed in (0, 1):
        for rule, tar in (("harmonic", 10.0), ("lagrangian", 30.0)):
            fake_run(tmp_path, "SafetyHalfCheetahVelocity-v1", "ppo", "hlag", seed, tar + seed, 0.0, 300_000,
                     name=f"ppo_hlag_{rule}_seed{seed}", inactive_step=rule)
    # a run of a version before the key: it took the paper's step, and is that method's cell, not a third one
    fake_run(tmp_path, "SafetyHalfCheetahVelocity-v1", "ppo", "hlag", 2, 12.0, 0.0, 300_000, name="ppo_hlag_seed2")
    for energy, tar in ((400, 450.0), (100, 430.0)):
        fake_run(tmp_path, HOPPER, "ppo", "lag", 0, tar, 30.0, 300_000, name=f"ppo_lag_e{energy}_seed0",
                 cost_limit=[25.0, float(energy)])
        run = tmp_path / HOPPER / f"ppo_lag_e{energy}_seed0"
        for k, value in enumerate((30.0, 150.0)):
            for name in (f"train/cost/{k}", f"lagrange/{k}"):
                path = run / "logs" / "scalars" / f"{name}.csv"
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(f"300000,{value}\n")
    write_report([tmp_path], tmp_path / "out")
    text = (tmp_path / "out" / "report.md").read_text()
    cells = [line for line in text.splitlines() if line.startswith("| SafetyHalfCheetahVelocity-v1 | PPO-HLag")]
    assert len(cells) == 2 and any("inactive step lagrangian" in c for c in cells), cells
    (paper_rule,) = [c for c in cells if "inactive step harmonic" in c]
    assert paper_rule.split(" | ")[2] == "3"  # seeds 0 and 1 with the key, seed 2 without
    rows = tables(text)["Does the constraint bind? (runs with a cost limit d > 0)"]
    assert sorted((r["method"], r["d"]) for r in rows) == [
        ("PPO-Lag (d=25/100) [cost 0]", "25"), ("PPO-Lag (d=25/100) [cost 1]", "100"),
        ("PPO-Lag (d=25/400) [cost 0]", "25"), ("PPO-Lag (d=25/400) [cost 1]", "400")]
    assert all(r["n"] == "1" for r in rows)


def test_a_run_with_two_constraints_has_a_binding_row_per_constraint(tmp_path):
    """K cost components: one row per constraint, its limit, its final cost (eval.json ``costs``), its training cost
    and multiplier (``train/cost/k``, ``lagrange/k``); no OmniSafe value (it has none for several constraints)."""
    fake_run(tmp_path, HOPPER, "ppo", "lag", 0, 500.0, 30.0, 100_000, cost_limit=[25.0, 400.0])
    run = tmp_path / HOPPER / "ppo_lag_seed0"
    data = json.loads((run / "eval.json").read_text())
    (run / "eval.json").write_text(json.dumps({**data, "costs": [30.0, 150.0]}))
    for k, (tail, lam) in enumerate(((40.0, 0.8), (120.0, 0.0))):
        for name, value in ((f"train/cost/{k}", tail), (f"lagrange/{k}", lam)):
            path = run / "logs" / "scalars" / f"{name}.csv"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(f"50000,{value + 7}\n100000,{value}\n")
    write_report([tmp_path], tmp_path / "out")
    rows = tables((tmp_path / "out" / "report.md").read_text())["Does the constraint bind? (runs with a cost limit d > 0)"]
    assert [(r["method"], r["d"], r["cost"], r["training cost, last 10%"], r["lambda at end"], r["binds"],
             r["OmniSafe (budget)"]) for r in rows] == [
        ("PPO-Lag [cost 0]", "25", "30.0 ± 0.0", "40.0 ± 0.0", "0.8", "no", "–"),
        ("PPO-Lag [cost 1]", "400", "150.0 ± 0.0", "120.0 ± 0.0", "0", "yes", "–")]


def test_a_cell_that_misses_says_by_how_much_and_what_its_logs_say(tmp_path):
    """A cell over 1.2 d gets a line: its costs against 1.2 d (the relative excess), and per seed the multiplier's
    first, largest and last logged values, its move over the last 10% (rising, or at the config's cap) and the
    largest training cost of that window with its share of the window's sum, checked against the logged files;
    a cell that binds gets no line."""
    from hcrl_torchrl.training.report.binding import miss_reading

    frames = np.arange(10_000, 100_001, 10_000)  # the last 10% of 100k: the value logged at 100k only
    runs = {0: ([0.1, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 9.5], [0, 80, 0, 40, 0, 0, 10, 0, 0, 90.0]),
            1: ([0.1, 3.0, 8.0, 12.0, 16.0, 19.0, 20.0, 20.0, 20.0, 20.0], [0, 0, 60, 0, 30, 0, 0, 0, 0, 45.0])}
    for seed, (lam, cost) in runs.items():
        fake_run(tmp_path, HOPPER, "dsac", "lag", seed, 300.0, 40.0 + seed, 100_000, cost_limit=25.0, max_value=20.0)
        scalars = tmp_path / HOPPER / f"dsac_lag_seed{seed}" / "logs" / "scalars"
        (scalars / "train").mkdir(parents=True)
        (scalars / "lagrange.csv").write_text("".join(f"{f},{v}\n" for f, v in zip(frames, lam)))
        (scalars / "train" / "cost.csv").write_text("".join(f"{f},{v}\n" for f, v in zip(frames, cost)))
    fake_run(tmp_path, HOPPER, "dsac", "hlag", 0, 300.0, 10.0, 100_000, cost_limit=25.0)  # binds: no line
    scalars = tmp_path / HOPPER / "dsac_hlag_seed0" / "logs" / "scalars"
    (scalars / "train").mkdir(parents=True)
    (scalars / "lagrange.csv").write_text("100000,0.01\n")
    (scalars / "train" / "cost.csv").write_text("100000,5.0\n")
    write_report([tmp_path], tmp_path / "out")
    text = (tmp_path / "out" / "report.md").read_text()
    (line,) = [x for x in text.splitlines() if x.startswith(f"- {HOPPER} DSAC-")]
    assert line.startswith(f"- {HOPPER} DSAC-Lag")
    assert "final evaluation 40.5 (+35% against 30), training 67.5 (+125% against 30)." in line  # (90 + 45) / 2
    assert "seed 0: λ 0.1 → 9.5 (largest 9.5), rising over the last 10% (+2.5)" in line
    assert "training cost of the last 10%: 1 logged, the largest 90.0 (100% of their sum); seed 1" in line
    assert "seed 1: λ 0.1 → 20 (largest 20), at its cap of 20" in line
    # the other readings of lambda's last 10%, on records as the section builds them (logs read once)
    record = {"frames": 100_000, "seed": 2, "config": {"constraint": {"max_value": 20.0}}}
    flat = miss_reading({**record, "logs": ({50_000: 3.0, 90_000: 2.0, 100_000: 2.05}, {100_000: 0.0})})
    assert flat == "seed 2: λ 3 → 2.05 (largest 3), flat over the last 10%"  # no cost logged above 0: no clause
    near_zero = miss_reading({**record, "logs": ({90_000: 0.5, 100_000: 1e-4}, {95_000: 30.0, 100_000: 10.0})})
    assert near_zero == ("seed 2: λ 0.5 → 0.0001 (largest 0.5), near 0; training cost of the last 10%: 2 logged, "
                         "the largest 30.0 (75% of their sum)")
