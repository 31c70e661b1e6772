"""Constraint methods as registered specs: the registry, its checks, and a new method added in one place."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from hcrl_torchrl.constraints import CONSTRAINTS, ConstraintSpec, constraint_spec, register_constraint
from hcrl_torchrl.multipliers import Multiplier

ROOT = Path(__file__).resolve().parents[1]


def test_every_shipped_config_matches_its_spec():
    configs = {p.stem for p in (ROOT / "conf" / "constraint").glob("*.yaml")}
    assert configs == set(CONSTRAINTS)
    for name, spec in CONSTRAINTS.items():
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            cfg = compose("ppo_hlag" if "ppo" in spec.algorithms else "dsac_hlag", overrides=[f"constraint={name}"])
        spec.check(cfg.constraint)  # no dummy keys, none missing
        assert isinstance(spec.make_multiplier(cfg.constraint, ()), Multiplier)


def test_rules_and_names():
    r, c, lam = torch.tensor(2.0), torch.tensor(3.0), torch.tensor(0.5)
    assert float(constraint_spec("lag").combine(r, c, lam)) == 3.5
    assert float(constraint_spec("ipo").combine(r, c, lam)) == pytest.approx(3.5 / 1.5)
    assert float(constraint_spec("none").combine(r, c, lam)) == 2.0
    assert constraint_spec("hlag").combine is None and constraint_spec("hlag").harmonic
    assert [constraint_spec(n).display("dsac") for n in ("none", "lag", "pid", "hlag")] == \
        ["DSAC", "DSAC-Lag", "DSAC-PIDLag", "DSAC-HLag"]
    assert constraint_spec("cpo").display("ppo") == "CPO"
    with pytest.raises(ValueError, match=r"constraint must be one of \('none', .*got 'lagrange'"):
        constraint_spec("lagrange")
    with pytest.raises(ValueError, match="already registered"):
        register_constraint(CONSTRAINTS["lag"])


def test_constraint_names_are_compared_nowhere_else():
    """No module outside constraints.py tests a method by its name (specs are read instead)."""
    names = "|".join(CONSTRAINTS)
    proc = subprocess.run(["git", "grep", "-nE", rf"""(==|!=| in \(|not in \()\s*\(?["']({names})["']""", "--",
                           "hcrl_torchrl", "sota-implementations"], capture_output=True, text=True, cwd=ROOT)
    hits = [line for line in proc.stdout.splitlines() if not line.startswith("hcrl_torchrl/constraints.py")
            and ("constraint" in line or "method" in line)]  # "none" is also a logger backend
    assert not hits, hits


def test_a_new_method_is_one_spec_and_one_config(tmp_path, monkeypatch):
    """The docs' example (docs/architecture.md): a capped-weight Lagrangian, registered and trained for a batch."""
    from hcrl_torchrl.constraints import _DUAL_ASCENT, _lagrange
    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.training import SACAgent, make_onpolicy_agent

    monkeypatch.setitem(CONSTRAINTS, "caplag", ConstraintSpec(
        "caplag", "-CapLag", _lagrange, lambda r, c, lam: r + lam.clamp(max=1.0) * c, schema=_DUAL_ASCENT,
        lr_schedule=True))
    env = make_env("SafetyHopperVelocity-v1", seed=0)
    for config_name, build in (("dsac_hlag", SACAgent.from_cfg), ("ppo_hlag", make_onpolicy_agent)):
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            cfg = compose(config_name, overrides=["constraint=lag", "agent.num_cells=[8]", "device=cpu",
                                                   "frames_per_batch=64", "total_frames=128"]
                          + (["init_random_frames=0", "frames_per_update=32", "replay_buffer.batch_size=16"]
                             if config_name == "dsac_hlag" else ["agent.minibatch_size=32", "agent.epochs=1"]))
        cfg.constraint.name = "caplag"
        from hcrl_torchrl.training import check_config

        check_config(cfg, config_name.split("_")[0])
        agent = build(cfg, env, "cpu")
        with torch.no_grad():
            data = env.rollout(64, agent.policy, break_when_any_done=False)
        metrics = agent.train_on_batch(data, 64)
        assert torch.isfinite(torch.as_tensor(metrics["lagrange"])) and agent.spec.name == "caplag"
