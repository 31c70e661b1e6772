"""Checkpoints load with weights_only=True: tensors and plain containers only; bad files named, never run."""

import copy
import io
import json
import os
import random
from pathlib import Path

import numpy as np
import pytest
import torch

from hcrl_torchrl.state import global_rng_state, set_global_rng_state
from hcrl_torchrl.training.run import load_checkpoint


class RunsCode:
    """An object whose unpickling would call os.system."""

    def __reduce__(self):
        return (os.system, ("touch PWNED",))


def test_rng_states_round_trip_through_a_safe_checkpoint(tmp_path):
    np.random.seed(3)
    random.seed(4)
    torch.manual_seed(5)
    np.random.normal()  # leaves numpy with a cached Gaussian, part of its state
    torch.save(global_rng_state(), tmp_path / "c.pt")
    expected = (np.random.rand(4), np.random.normal(), random.random(), torch.rand(3))
    state = load_checkpoint(tmp_path / "c.pt")
    set_global_rng_state(state)
    got = (np.random.rand(4), np.random.normal(), random.random(), torch.rand(3))
    assert np.array_equal(got[0], expected[0]) and got[1:3] == expected[1:3] and torch.equal(got[3], expected[3])


def test_a_checkpoint_carrying_a_pickled_object_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    torch.save({"agent": RunsCode()}, tmp_path / "evil.pt")
    with pytest.raises(ValueError, match=r"evil.pt holds objects other than tensors .*(?i:unsupported global)"):
        load_checkpoint(tmp_path / "evil.pt")
    assert not Path("PWNED").exists()


def test_a_truncated_checkpoint_is_named(tmp_path):
    torch.save({"x": torch.zeros(1000)}, tmp_path / "ok.pt")
    (tmp_path / "cut.pt").write_bytes((tmp_path / "ok.pt").read_bytes()[:200])
    with pytest.raises(ValueError, match=r"cut.pt is not a readable checkpoint"):
        load_checkpoint(tmp_path / "cut.pt")


def tiny(*overrides):
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    args = [sys.executable, str(root / "sota-implementations" / "dsac_hlag.py"), "env=hopper", "total_frames=400",
            "frames_per_batch=200", "init_random_frames=200", "eval_every=200", "eval_episodes=1",
            "checkpoint_every=200", "agent.num_cells=[16]", "replay_buffer.batch_size=32", "replay_buffer.storage.max_size=1000",
            "progress_bar=false", "device=cpu", "logger=none", *overrides]
    return subprocess.run(args, capture_output=True, text=True, cwd=root, timeout=300)


def test_resume_refuses_a_changed_config_and_knows_a_finished_run(tmp_path):
    from hcrl_torchrl.training.run import POINTER, latest_checkpoint

    run = tmp_path / "run"
    assert tiny(f"hydra.run.dir={run}").returncode == 0
    state_file, buffer_dir = latest_checkpoint(run)
    assert state_file.parent.parent.name == "checkpoints" and buffer_dir.is_dir()
    assert len(list((run / "checkpoints").iterdir())) == 1  # older checkpoints deleted once the new one is current
    assert json.loads((run / POINTER).read_text())["latest"].startswith("checkpoints/")
    changed = tiny(f"resume={run}", "agent.gamma=0.9", "rho0=0.5", f"hydra.run.dir={tmp_path / 'h'}")
    assert changed.returncode != 0
    assert "agent.gamma: 0.99 -> 0.9" in changed.stderr and "rho0: 0.9 -> 0.5" in changed.stderr
    finished = tiny(f"resume={run}", f"hydra.run.dir={tmp_path / 'h'}")
    assert finished.returncode == 0 and "already finished its 400 frames" in finished.stdout
    longer = tiny(f"resume={run}", "total_frames=600", f"hydra.run.dir={tmp_path / 'h'}")  # a larger budget: continues
    assert longer.returncode == 0, longer.stderr[-2000:]
    assert json.loads((run / "eval.json").read_text())["frames"] == 600


def test_a_corrupted_pointer_is_named(tmp_path):
    from hcrl_torchrl.training.run import POINTER, latest_checkpoint

    (tmp_path / POINTER).write_text("{not json")
    with pytest.raises(ValueError, match="checkpoint.json is not a checkpoint pointer"):
        latest_checkpoint(tmp_path)


def test_per_optimizer_states_of_earlier_checkpoints_load_into_the_grouped_optimizer():
    """Earlier checkpoints saved one state per optimizer (actor, critic, ...); the agents now keep one
    group_optimizers(...) optimizer. Loading the old form then stepping equals stepping the old optimizers."""
    from torchrl.objectives import group_optimizers

    from hcrl_torchrl.training.agents import _grouped_state

    torch.manual_seed(0)
    nets = [torch.nn.Linear(3, 2), torch.nn.Linear(2, 1)]
    old = [torch.optim.Adam(n.parameters(), lr=lr) for n, lr in zip(nets, (1e-2, 3e-3))]
    for _ in range(3):
        for n, opt in zip(nets, old):
            opt.zero_grad()
            n(torch.randn(4, n.in_features)).pow(2).sum().backward()
            opt.step()
    twins = [copy.deepcopy(n) for n in nets]
    grouped = group_optimizers(*[torch.optim.Adam(t.parameters(), lr=1.0) for t in twins])
    saved = io.BytesIO()  # through a file, as a checkpoint is (a live state dict shares Adam's step tensors)
    torch.save([opt.state_dict() for opt in old], saved)
    saved.seek(0)
    grouped.load_state_dict(_grouped_state(torch.load(saved)))
    x = [torch.randn(4, n.in_features) for n in nets]
    for n, t, opt, xi in zip(nets, twins, old, x):
        opt.zero_grad()
        n(xi).pow(2).sum().backward()
        opt.step()
        t(xi).pow(2).sum().backward()
    grouped.step()
    for n, t in zip(nets, twins):
        assert all(torch.equal(a, b) for a, b in zip(n.parameters(), t.parameters()))


def test_learning_rate_schedules_still_reach_the_optimizer_after_a_checkpoint_load(tmp_path):
    """Optimizer.load_state_dict replaces the param-group dicts; the schedules must keep moving the lr of the
    optimizer that steps (before the fix, a resumed run kept the checkpoint's learning rates to the end)."""
    from hydra import compose, initialize_config_dir

    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.training import SACAgent, make_onpolicy_agent

    env = make_env("SafetyHopperVelocity-v1", seed=0)
    for name, build in (("dsac_hlag", SACAgent.from_cfg), ("ppo_hlag", make_onpolicy_agent)):
        with initialize_config_dir(str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
            cfg = compose(name, overrides=["agent.num_cells=[8]", "device=cpu"])
        agent = build(cfg, env, "cpu")
        agent.schedule(0.25)
        torch.save(agent.state_dict(), tmp_path / "agent.pt")
        resumed = build(cfg, env, "cpu")
        resumed.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=True))
        resumed.schedule(0.75)
        expected = cfg.agent.actor_lr + 0.75 * (cfg.agent.actor_lr_end - cfg.agent.actor_lr)
        assert resumed.optimizer.param_groups[0]["lr"] == pytest.approx(expected), name
        assert resumed.actor_optim.param_groups[0] is resumed.optimizer.param_groups[0]


def test_resume_ignores_keys_an_earlier_version_carried_for_a_method_that_does_not_take_them():
    """Constraint configs of earlier versions had dummy keys (adaptive_rho for lag, lr for pid, ...): a run
    made then resumes; a key the method does take still has to match."""
    from omegaconf import OmegaConf

    from hcrl_torchrl.training.run import _config_changes

    new = OmegaConf.create({"constraint": {"name": "pid", "lambda0": 0.1, "kp": 0.1, "ki": 0.005, "kd": 0.001,
                                           "max_value": 20.0}, "seed": 0})
    old = OmegaConf.merge(new, {"constraint": {"lr": 1e-5, "lr_end": 1e-6, "activation": "softplus",
                                               "adaptive_rho": True}})
    assert _config_changes(old, new) == []
    changed = OmegaConf.merge(old, {"constraint": {"kp": 0.2}, "seed": 1})
    assert _config_changes(changed, new) == ["constraint.kp: 0.2 -> 0.1", "seed: 1 -> 0"]
    dropped = OmegaConf.create({"constraint": {k: v for k, v in new.constraint.items() if k != "kd"}, "seed": 0})
    assert _config_changes(new, dropped) == ["constraint.kd: 0.001 -> '<absent>'"]


def test_ppo_checkpoints_of_the_functional_loss_resume_exactly(tmp_path):
    """PPO agents now build their loss with functional=False; checkpoints of earlier versions hold the loss's
    parameters in the functional layout (``actor_network_params.*``). One loads, and the next update equals the
    update the saving agent makes."""
    from hydra import compose, initialize_config_dir

    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.training import make_onpolicy_agent

    env = make_env("SafetyHopperVelocity-v1", seed=0)
    with initialize_config_dir(str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        cfg = compose("ppo_hlag", overrides=["agent.num_cells=[8]", "device=cpu", "agent.minibatch_size=16", "agent.compile=false",
                                             "agent.epochs=1"])
    torch.manual_seed(0)
    agent = make_onpolicy_agent(cfg, env, "cpu")
    assert not agent.loss.functional
    with torch.no_grad():
        data = env.rollout(48, agent.exploration_policy, break_when_any_done=False)
    agent.update(data.clone())
    state = agent.state_dict()
    names = ("actor_network", "critic_network", "cost_critic_network")
    old_layout = {**state, "loss": {next((f"{n}_params." + k[len(n) + 1:] for n in names if k.startswith(n + ".")), k): v
                                    for k, v in state["loss"].items()}}
    assert any(k.startswith("cost_critic_network_params.") for k in old_layout["loss"])
    torch.save(old_layout, tmp_path / "agent.pt")
    torch.manual_seed(1)
    resumed = make_onpolicy_agent(cfg, env, "cpu")
    resumed.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=True))
    for agent_ in (agent, resumed):
        torch.manual_seed(2)
        agent_.update(data.clone())
    for a, b in zip(agent.loss.parameters(), resumed.loss.parameters()):
        assert torch.equal(a, b)
