"""The report: the paper's numbers come from its data file only, unfinished runs are reported as such,
missing cells are named, and the curves carry a band over seeds."""

import json
import re

from omegaconf import OmegaConf

from hcrl_torchrl.training.report import PAPER, write_report


def fake_run(root, env, algorithm, constraint, seed, tar, cost, frames, finished=True):
    run = root / env / f"{algorithm}_{constraint}_seed{seed}"
    run.mkdir(parents=True)
    history = [{"TAR": tar * f / frames, "cost": cost, "frames": f, "episodes": 1} for f in (frames // 2, frames)]
    if finished:
        (run / "eval.json").write_text(json.dumps({**history[-1], "algorithm": algorithm, "constraint": constraint,
                                                   "env": env, "seed": seed, "rho0": 0.9, "history": history}))
    else:
        OmegaConf.save(OmegaConf.create({"algorithm": {"name": algorithm}, "constraint": {"name": constraint},
                                         "env": {"id": env}, "seed": seed, "rho0": 0.9, "cost_limit": 0.0}),
                       run / "config.yaml")
        (run / "progress.json").write_text(json.dumps({"frames": frames, "total_frames": 2 * frames,
                                                       "history": history}))


def test_report_tables_budget_partial_runs_and_paper_values(tmp_path):
    root = tmp_path / "results"
    for seed, tar in ((0, 100.0), (1, 200.0)):
        fake_run(root, "SafetyHopperVelocity-v1", "dsac", "hlag", seed, tar, 2.0, 300_000)
        fake_run(root, "SafetyHopperVelocity-v1", "dsac", "lag", seed, tar / 2, 8.0, 300_000)
    fake_run(root, "SafetyWalker2dVelocity-v1", "dsac", "hlag", 0, 50.0, 1.0, 100_000, finished=False)
    out = write_report([root], tmp_path / "report")
    text = (tmp_path / "report" / "report.md").read_text()
    hopper = next(r for r in out["rows"] if r["task"] == "SafetyHopperVelocity-v1" and r["method"] == "DSAC-HLag")
    assert hopper["TAR_mean"] == 150.0 and hopper["TAR_std"] == 50.0 and hopper["seeds"] == 2
    assert "150.0 ± 50.0 / 2.0 ± 0.0<br>n=2, 300k steps, 30% of the paper's" in text
    assert "100k steps, 10% of the paper's, 1 unfinished" in text  # the Walker run from its progress.json
    assert out["missing"] == ["SafetyWalker2dVelocity-v1 × DSAC-Lag"] and "Missing cells" in text
    # every number in the paper column is the data file's, and methods without one print '-'
    paper_column = [line.rsplit("|", 2)[-2].strip() for line in text.splitlines()
                    if line.startswith("| DSAC")]
    typed = {str(v) for row in PAPER["table2"].values() for v in row.values()}
    assert paper_column == ["1646.7 ± 30.5 / 12.5 ± 5.7", "–"]  # DSAC-HLag, DSAC-Lag
    for cell in paper_column:
        assert set(re.findall(r"\d+(?:\.\d+)?", cell)) <= typed
    for name in ("report.csv", "tar_cost.png", "curves.png"):
        assert (tmp_path / "report" / name).stat().st_size > 0
