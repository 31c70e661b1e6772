"""HCRL in TorchRL's config-driven Trainer (hcrl_torchrl.trainers, conf/torchrl_trainer): TorchRL's six-line
train.py on our two example configs, the stepper's two steps, PPO's whole-batch advantages and the config entries
found through the Hydra search-path plugin."""

from __future__ import annotations

import copy
import csv
import functools
import importlib.util
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate
import torchrl.trainers.algorithms.configs  # noqa: F401  (TorchRL's entries into Hydra's ConfigStore, as train.py)
from tensordict import TensorDict

from hcrl_torchrl import HarmonicGradientOptimizerWrapper, LagrangeMultiplier, LagrangianPPOLoss, LagrangianSACLoss
from hcrl_torchrl.modules import make_ppo_models, make_sac_models
from hcrl_torchrl.trainers import HarmonicOptimizationStepper, make_harmonic_optimizer

USES_TORCHRL_CONFIGS = True  # TorchRL's ConfigStore entries (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf" / "torchrl_trainer"

# pytorch/rl sota-implementations/sac_trainer/train.py, as released: the whole script
TORCHRL_TRAIN_PY = '''\
# Copyright (c) Meta Platforms, Inc. and affiliates.
# This source code is licensed under the MIT license found in the
# LICENSE file in the root directory of this source tree.

import hydra
from torchrl.trainers.algorithms.configs import *  # noqa: F401, F403


@hydra.main(config_path="config", config_name="config", version_base="1.3")
def main(cfg):
    trainer = hydra.utils.instantiate(cfg.trainer)
    trainer.train()


if __name__ == "__main__":
    main()
'''

# cost_limit 0.37: the dual steps add up lr * sum(J_c - d) over the batches, and J_c is a mean of whole-step
# episode costs; with d = 1.0 two batches with J_c = 2 and 0 brought lambda back to exactly lambda0 (seen in a CI
# run: the trainer is not seeded); no sum of such means over a few batches is a multiple of 0.37
TINY = ["num_cells=[16,16]", "trainer.progress_bar=false", "trainer.log_interval=0", "loss.cost_limit=0.37",
        "loss.multiplier.lr=0.05"]
OVERRIDES = {
    "dsac_hlag": ["total_frames=300", "collector.frames_per_batch=100", "collector.init_random_frames=100",
                  "trainer.optim_steps_per_batch=3", "replay_buffer.batch_size=32", "replay_buffer.storage.max_size=1000"],
    "ppo_hlag": ["total_frames=300", "frames_per_batch=150", "minibatch_size=50", "trainer.num_epochs=2"],
}


def _scalars(run_dir: Path) -> dict[str, list[float]]:
    (logs,) = run_dir.glob("*/scalars")  # CSVLogger: <log_dir>/<exp_name>/scalars/<key>.csv
    out = {}
    for path in logs.glob("*.csv"):
        with open(path) as f:
            out[path.stem] = [float(row[1]) for row in csv.reader(f) if row]
    return out


@pytest.mark.parametrize("name", ["dsac_hlag", "ppo_hlag"])
def test_torchrl_train_py_trains_the_example_config(tmp_path, name):
    """TorchRL's unmodified train.py, our config by --config-dir: it trains, the multiplier moves with the episode
    cost, the harmonic statistics and lagrange reach TorchRL's (csv) logger."""
    (tmp_path / "config").mkdir()  # train.py's own config_path; ours comes in with --config-dir
    (tmp_path / "train.py").write_text(TORCHRL_TRAIN_PY)
    run_dir = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    cmd = [sys.executable, "train.py", "--config-dir", str(CONF), "--config-name", name, *TINY, *OVERRIDES[name],
           f"hydra.run.dir={run_dir}"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-4000:]
    scalars = _scalars(run_dir)
    assert "episode_cost" in scalars  # J_c of finished episodes fed the multiplier
    lagrange = scalars["lagrange"]
    assert lagrange[-1] != pytest.approx(0.1, abs=1e-6)  # moved from lambda0 = 0.1
    for stat in ("harmonic_cos", "harmonic_alpha", "harmonic_rho"):
        assert scalars[stat] and all(math.isfinite(v) for v in scalars[stat]), stat
    assert all(0.0 <= v <= 1.0 for v in scalars["harmonic_alpha"])
    penalty = "loss_actor_penalty" if name == "dsac_hlag" else "loss_objective_penalty"
    assert penalty in scalars


def _compose(name: str, overrides=()):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


@pytest.mark.parametrize("name", ["dsac_hlag", "ppo_hlag"])
def test_constraint_and_rho0_are_one_override_each(name):
    cfg = _compose(name)
    assert cfg.trainer.optimization_stepper.harmonic is True and cfg.optimizer.rho0 == 0.9
    cfg = _compose(name, ["constraint=lag", "rho0=0.5"])
    assert cfg.trainer.optimization_stepper.harmonic is False
    assert cfg.optimizer.rho0 == 0.5 and cfg.logger.exp_name.endswith("_lag")


class _Trainer:
    """What an OptimizationStepper reads from a torchrl Trainer."""

    def __init__(self, loss, optimizer):
        self.loss_module, self.optimizer = loss, optimizer
        self.clip_grad_norm, self.clip_norm = False, None

    def compute_loss(self, batch):
        return self.loss_module(batch)


def _sac_loss_and_batch(n=16):
    torch.manual_seed(0)
    actor, critic, cost_critic = make_sac_models(3, 2, num_cells=(16,))
    loss = LagrangianSACLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.7))
    td = TensorDict({"observation": torch.randn(n, 3), "action": torch.rand(n, 2) * 2 - 1,
                     "next": {"observation": torch.randn(n, 3), "reward": torch.randn(n, 1),
                              "cost": torch.rand(n, 1), "done": torch.zeros(n, 1, dtype=torch.bool),
                              "terminated": torch.zeros(n, 1, dtype=torch.bool)}}, [n])
    return loss, td


def _ppo_loss_and_batch(n=16):
    torch.manual_seed(0)
    actor, critic, cost_critic = make_ppo_models(3, 2, num_cells=(16,))
    loss = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.7), entropy_coeff=0.01)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    td = TensorDict({"observation": torch.randn(n, 3), "action": torch.rand(n, 2) * 1.8 - 0.9,
                     "action_log_prob": torch.randn(n),
                     "next": {"observation": torch.randn(n, 3), "reward": torch.randn(n, 1),
                              "cost": torch.rand(n, 1), "done": torch.zeros(n, 1, dtype=torch.bool),
                              "terminated": torch.zeros(n, 1, dtype=torch.bool)}}, [n])
    return loss, loss.compute_advantages(td)


_MAKERS = {"sac": _sac_loss_and_batch, "ppo": _ppo_loss_and_batch}
_ADAM = functools.partial(torch.optim.Adam, lr=1e-2)


def _params(loss):
    return [p.detach().clone() for p in loss.parameters()]


@pytest.mark.parametrize("kind", ["sac", "ppo"])
def test_lag_stepper_is_the_plain_lagrangian_step(kind):
    """constraint=lag (harmonic=False): the same update as loss.lagrangian(td).backward(); optimizer.step()."""
    loss, td = _MAKERS[kind]()
    reference, before = copy.deepcopy(loss), _params(loss)
    optimizer = make_harmonic_optimizer(loss.parameters(), optimizer=_ADAM)  # constraint=lag keeps the entry
    torch.manual_seed(1)
    out = HarmonicOptimizationStepper(harmonic=False).step(_Trainer(loss, optimizer), td.clone())
    assert "harmonic_cos" not in out.keys()

    ref_optim = _ADAM(reference.parameters())
    torch.manual_seed(1)
    reference.lagrangian(reference(td.clone())).backward()
    ref_optim.step()
    after, expected = _params(loss), _params(reference)
    torch.testing.assert_close(after, expected)
    assert any(not torch.equal(a, b) for a, b in zip(after, before))


@pytest.mark.parametrize("kind", ["sac", "ppo"])
def test_hlag_stepper_backprops_critics_and_steps_the_actor_harmonically(kind):
    """harmonic=True: every loss_* but the actor's backward, the wrapper's harmonic backward, one step; the
    wrapper's keys come from the loss and its statistics are returned for the logger."""
    loss, td = _MAKERS[kind]()
    reference = copy.deepcopy(loss)
    optimizer = make_harmonic_optimizer(loss.parameters(), optimizer=_ADAM, rho0=0.5)
    stepper = HarmonicOptimizationStepper(harmonic=True)
    torch.manual_seed(1)
    out = stepper.step(_Trainer(loss, optimizer), td.clone())
    assert optimizer.reward_key == loss.harmonic_keys["reward_key"]
    assert optimizer.cost_key == loss.harmonic_keys["cost_key"]
    for stat in ("harmonic_cos", "harmonic_alpha", "harmonic_rho"):
        assert out[stat].ndim == 0 and torch.isfinite(out[stat])

    harmonic = HarmonicGradientOptimizerWrapper(_ADAM(reference.parameters()), rho0=0.5, **reference.harmonic_keys)
    torch.manual_seed(1)
    loss_td = reference(td.clone())
    actor_keys = {*reference.reward_objective_keys, reference.penalty_key}
    sum(v for k, v in loss_td.items() if k.startswith("loss_") and k not in actor_keys).backward()
    harmonic.backward(loss_td)
    harmonic.step()
    torch.testing.assert_close(_params(loss), _params(reference))


def test_hlag_stepper_refuses_a_plain_optimizer():
    loss, td = _sac_loss_and_batch()
    with pytest.raises(TypeError, match="optimizer: harmonic"):
        HarmonicOptimizationStepper(harmonic=True).step(_Trainer(loss, _ADAM(loss.parameters())), td)


def test_ppo_trainer_computes_both_advantages_on_the_whole_batch(tmp_path):
    """The trainer entry's advantage pass is loss.compute_advantages on the collected batch, before it goes into
    the buffer that is split into minibatches: what the buffer holds is the full batch's reward and cost GAE."""
    cfg = _compose("ppo_hlag", ["num_cells=[16,16]", "frames_per_batch=120", "minibatch_size=40", "total_frames=120",
                                f"logger.log_dir={tmp_path}", "trainer.progress_bar=false"])
    trainer = instantiate(cfg.trainer)
    try:
        batch = next(iter(trainer.collector))
        assert batch["next", "done"].any()  # episodes end inside the batch: GAE must not cross them
        expected = trainer.loss_module.compute_advantages(batch.clone()).reshape(-1)
        trainer._pre_epoch_hook(batch)  # the epoch's start: advantages, then the buffer's extend
        stored = trainer.replay_buffer[:]
        for key in ("advantage", "cost_advantage", "value_target", "cost_value_target"):
            torch.testing.assert_close(stored[key], expected[key])
        # a minibatch carries both advantages: the loss does not recompute either on it
        minibatch = trainer._process_optim_batch_hook(batch)
        assert minibatch.shape == (40,) and "cost_advantage" in minibatch.keys()
    finally:
        trainer.collector.shutdown()


def test_sac_trainer_syncs_policy_and_registers_the_multiplier_hook(tmp_path):
    cfg = _compose("dsac_hlag", ["num_cells=[16,16]", "total_frames=100", "collector.frames_per_batch=50",
                                 "collector.init_random_frames=0", f"logger.log_dir={tmp_path}",
                                 "replay_buffer.storage.max_size=100", "trainer.progress_bar=false"])
    trainer = instantiate(cfg.trainer)
    try:
        from hcrl_torchrl.trainers import MultiplierUpdateHook

        assert [type(m) for m in trainer._modules.values()].count(MultiplierUpdateHook) == 1
        assert isinstance(trainer.optimization_stepper, HarmonicOptimizationStepper)
        assert not trainer._optimizer_ops  # TorchRL's OptimizerHook would step a second time
        policy = trainer.collector.policy
        for p, q in zip(policy.parameters(), trainer.loss_module.actor_network_params.values(True, True)):
            torch.testing.assert_close(p.data, q.data)
    finally:
        trainer.collector.shutdown()


@pytest.mark.skipif(importlib.util.find_spec("hydra_plugins.hcrl_torchrl_searchpath") is None,
                    reason="hcrl_torchrl is not installed (pip install -e .): no search-path plugin")
def test_entries_are_found_through_the_search_path_plugin(tmp_path):
    """With the package installed, a user's config selects our entries with no --config-dir and no searchpath."""
    (tmp_path / "config.yaml").write_text(
        "defaults:\n"
        "  - loss@loss: lagrangian_sac\n  - optimizer@optimizer: harmonic\n  - env@env: hcrl\n"
        "  - transform@cost: cost_to_reward\n  - transform@episode_cost: episode_cost\n"
        "  - hook@hook: multiplier_update\n  - trainer@trainer: lagrangian_ppo\n  - _self_\n")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(tmp_path), version_base="1.3"):
        cfg = compose(config_name="config")
    assert cfg.loss._target_ == "hcrl_torchrl.LagrangianSACLoss" and cfg.loss.critic == "dsac-t"
    assert cfg.optimizer._target_ == "hcrl_torchrl.trainers.make_harmonic_optimizer"
    assert cfg.optimizer.optimizer._target_ == "torch.optim.Adam"  # TorchRL's adam entry, nested
    assert cfg.trainer._target_ == "hcrl_torchrl.trainers.make_lagrangian_ppo_trainer"
    env = instantiate(cfg.env, name="SafetyHopperVelocity-v1")
    assert ("next", "cost") in env.fake_tensordict().keys(True)
    env.close()
    episode_cost = instantiate(cfg.episode_cost)
    assert list(episode_cost.out_keys) == ["episode_cost"]
