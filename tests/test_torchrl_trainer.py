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

from hcrl_torchrl import LagrangeMultiplier, LagrangianSACLoss
from hcrl_torchrl.modules import make_sac_models
from hcrl_torchrl.replay import TensorPrioritizedSampler
from hcrl_torchrl.trainers import AgentOptimizationStepper, env_dims, make_harmonic_optimizer
from hcrl_torchrl.training.agents import ActorRule, PPOAgent, PPOSettings, SACAgent, SACSettings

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
        "trainer.agent.multiplier_lr=0.05", "trainer.agent.multiplier_lr_end=0.05"]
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
    actor = ("loss_actor", "actor_cost") if name == "dsac_hlag" else ("loss_objective", "objective_cost")
    assert all(key in scalars for key in actor)  # the agent's update metrics: g_r's loss and the cost objective


def _compose(name: str, overrides=(), config_dir=CONF):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


@pytest.mark.parametrize("name", ["dsac_hlag", "ppo_hlag"])
def test_constraint_and_rho0_are_one_override_each(name):
    cfg = _compose(name)
    assert cfg.trainer.agent.constraint == "hlag" and cfg.trainer.agent.rho0 == 0.9
    cfg = _compose(name, ["constraint=lag", "rho0=0.5"])
    assert cfg.trainer.agent.constraint == "lag"
    assert cfg.trainer.agent.rho0 == 0.5 and cfg.logger.exp_name.endswith("_lag")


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
        batch = trainer._process_batch_hook(batch)  # the agent's advantages, once per batch
        trainer._pre_epoch_hook(batch)  # the epoch's start: the buffer's extend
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
        assert isinstance(trainer.optimization_stepper, AgentOptimizationStepper)
        assert trainer.agent.cadence is trainer._modules["multiplier_update"].cadence
        assert not trainer._optimizer_ops  # TorchRL's OptimizerHook would step a second time
        policy = trainer.collector.policy
        for p, q in zip(policy.parameters(), trainer.agent.loss.actor_network_params.values(True, True)):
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


# ---- issue 38: the Trainer path as the scripts ---------------------------------------------------------------

SAC_TINY = ["num_cells=[16,16]", "trainer.progress_bar=false", "total_frames=300", "collector.frames_per_batch=100",
            "collector.init_random_frames=200", "trainer.optim_steps_per_batch=3", "replay_buffer.batch_size=32",
            "replay_buffer.storage.max_size=1000"]
PPO_TINY = ["num_cells=[16,16]", "trainer.progress_bar=false", "total_frames=300", "frames_per_batch=150",
            "minibatch_size=50", "trainer.num_epochs=2"]


def _trainer(name, overrides, tmp_path):
    return instantiate(_compose(name, [*overrides, f"logger.log_dir={tmp_path}"]).trainer)


def _state(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items() if torch.is_tensor(v)}


def _assert_same(a, b):
    sa, sb = _state(a), _state(b)
    assert sa.keys() == sb.keys()
    for key in sa:
        torch.testing.assert_close(sa[key], sb[key], rtol=0, atol=0, msg=key)


def test_sac_trainer_step_is_the_agents_gradient_step(tmp_path):
    """From the same weights, buffer and RNG state, one batch of the Trainer's optimization (schedule, sampling,
    gradient steps) leaves the same parameters and optimizer state as SACAgent with the paper's settings; the
    learning rates are per module and decay, the actor moves every 2nd update only."""
    trainer = _trainer("dsac_hlag", SAC_TINY, tmp_path)
    try:
        batch = next(iter(trainer.collector))
        trainer._process_batch_hook(batch)  # stored
        reference = SACAgent(copy.deepcopy(trainer.agent.loss), trainer.replay_buffer,
                             SACSettings(init_random_frames=200, schedule_frames=300),  # the paper's rates, delay 2
                             ActorRule("hlag", 0.9, True, (1e-5, 1e-6), "update", 10))
        lrs = [group["lr"] for group in trainer.agent.optimizer.param_groups]
        assert lrs == [1e-4, 3e-4, 3e-4]  # actor, critics, temperature (before any schedule)
        actor = [p.detach().clone() for p in trainer.agent.actor_optim.param_groups[0]["params"]]
        trainer.collected_frames = 200
        torch.manual_seed(7)
        trainer.optim_steps(batch)
        reference.schedule(200 / 300)
        torch.manual_seed(7)
        for _ in range(3):
            sample, _ = reference.sample()
            reference.gradient_step(sample)
        _assert_same(trainer.agent.loss, reference.loss)
        steps = [state["step"] for state in trainer.agent.optimizer.state_dict()["state"].values()]
        ref_steps = [state["step"] for state in reference.optimizer.state_dict()["state"].values()]
        assert steps == ref_steps
        n_actor = len(actor)
        assert {float(s) for s in steps[:n_actor]} == {2.0} and {float(s) for s in steps[n_actor:-1]} == {3.0}
        expected = [1e-4 + (1e-6 - 1e-4) * 2 / 3, 3e-4 + (1e-6 - 3e-4) * 2 / 3, 3e-4]
        assert [g["lr"] for g in trainer.agent.optimizer.param_groups] == pytest.approx(expected)
        assert trainer.agent.updates == 3
    finally:
        trainer.collector.shutdown()


def test_ppo_trainer_step_is_the_agents_minibatch_step(tmp_path):
    trainer = _trainer("ppo_hlag", PPO_TINY, tmp_path)
    try:
        batch = trainer._process_batch_hook(next(iter(trainer.collector)))  # the agent's advantages
        assert "cost_advantage" in batch.keys()
        reference = PPOAgent(copy.deepcopy(trainer.agent.loss), PPOSettings(schedule_frames=300),
                             ActorRule("hlag", 0.9, True, (1e-5, 1e-6), "update", 0))
        assert [g["lr"] for g in trainer.agent.optimizer.param_groups] == [1e-4, 3e-4]
        minibatches = batch.reshape(-1).split(50)
        trainer.collected_frames = 150
        trainer.optimization_stepper.schedule()
        reference.schedule(150 / 300)
        for index, minibatch in enumerate(minibatches):
            torch.manual_seed(index)
            trainer.optimization_stepper.step(trainer, minibatch.clone())
            torch.manual_seed(index)
            reference.minibatch_step(minibatch.clone(), actor=True)
        _assert_same(trainer.agent.loss, reference.loss)
        assert trainer.agent.cadence.steps == reference.cadence.steps
    finally:
        trainer.collector.shutdown()


@pytest.mark.parametrize("sampler", [
    ["sampler@replay_buffer.sampler=hcrl_prioritized", "replay_buffer.sampler.max_capacity=1000"],
    ["sampler@replay_buffer.sampler=prioritized", "replay_buffer.sampler._target_=hcrl_torchrl.trainers.prioritized_sampler",
     "replay_buffer.sampler.max_capacity=1000", "replay_buffer.sampler.alpha=0.7", "replay_buffer.sampler.beta=0.5"],
], ids=["hcrl_prioritized", "torchrl_entry"])
def test_prioritized_replay_updates_its_priorities(tmp_path, sampler):
    trainer = _trainer("dsac_hlag", [*SAC_TINY, *sampler], tmp_path)
    trainer.train()
    rb = trainer.replay_buffer
    n = len(rb)
    if isinstance(rb.sampler, TensorPrioritizedSampler):
        priority = rb.sampler._priority[:n]
    else:  # TorchRL's PrioritizedSampler (its C++ segment trees load here)
        priority = torch.tensor([rb.sampler._sum_tree[i] for i in range(n)])
    assert n == 300 and len(priority.unique()) > 10  # every sampled transition got its own TD-error priority


def test_every_warmup_frame_is_stored_before_the_first_update(tmp_path):
    trainer = _trainer("dsac_hlag", SAC_TINY, tmp_path)
    collected, seen = [], {}

    def record(batch):
        collected.append(batch.reshape(-1)["observation"].clone())

    def first_update():
        seen.setdefault("stored", len(trainer.replay_buffer))

    trainer.register_op("batch_process", record)
    trainer.register_op("pre_optim_steps", first_update)
    trainer.train()
    assert seen["stored"] == 200  # both warm-up batches, before the first gradient step
    torch.testing.assert_close(trainer.replay_buffer[:]["observation"], torch.cat(collected))


def test_harmonic_optimizer_refuses_a_step_without_its_losses():
    """TorchRL's plain trainers (trainer: sac / ppo) step their optimizer after sum(losses).backward(): with
    optimizer: harmonic that would be the Lagrangian step, so it stops, naming the entries to use."""
    from torchrl.trainers import DefaultOptimizationStepper

    torch.manual_seed(0)
    actor, critic, cost_critic = make_sac_models(3, 2, num_cells=(16,))
    loss = LagrangianSACLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.7))
    td = TensorDict({"observation": torch.randn(8, 3), "action": torch.rand(8, 2) * 2 - 1,
                     "next": {"observation": torch.randn(8, 3), "reward": torch.randn(8, 1), "cost": torch.rand(8, 1),
                              "done": torch.zeros(8, 1, dtype=torch.bool),
                              "terminated": torch.zeros(8, 1, dtype=torch.bool)}}, [8])
    optimizer = make_harmonic_optimizer(loss.parameters(), optimizer=functools.partial(torch.optim.Adam, lr=1e-3))
    before = [p.detach().clone() for p in loss.parameters()]

    class _Plain:  # what DefaultOptimizationStepper reads from TorchRL's Trainer
        loss_module, clip_grad_norm, clip_norm = loss, False, None

        def __init__(self):
            self.optimizer = optimizer

        def compute_loss(self, batch):
            return loss(batch)

    with pytest.raises(RuntimeError, match="lagrangian_sac / lagrangian_ppo"):
        DefaultOptimizationStepper().step(_Plain(), td)
    assert all(torch.equal(a, b) for a, b in zip(before, loss.parameters()))


def test_our_trainer_entries_refuse_an_optimizer_entry(tmp_path):
    cfg = _compose("dsac_hlag", [*SAC_TINY, f"logger.log_dir={tmp_path}", "+optimizer@optimizer=harmonic",
                                 "+trainer.optimizer=${optimizer}"])
    with pytest.raises(Exception, match="optimizer must be null"):
        instantiate(cfg.trainer)


@pytest.mark.parametrize("name", ["dsac_hlag", "ppo_hlag"])
def test_same_seed_same_run(tmp_path, name):
    """seed: the trainer entry's build_seed runs before Hydra builds any module: equal seeds, equal runs."""
    overrides = SAC_TINY if name == "dsac_hlag" else PPO_TINY
    runs = []
    for seed in (3, 3, 4):
        trainer = _trainer(name, [*overrides, f"seed={seed}"], tmp_path / str(len(runs)))
        trainer.train()
        runs.append(trainer.agent.loss)
    _assert_same(runs[0], runs[1])
    with pytest.raises(AssertionError):
        _assert_same(runs[0], runs[2])


def test_resume_continues_with_the_replay_buffer(tmp_path):
    """A run stopped at 200 frames and rerun to 300 with the same save_trainer_file continues from its checkpoint
    (frames, updates, optimizer state, lambda, cost window, replay buffer, RNG); the env restarts its episode, so
    the resumed run's last batch is collected from a reset (docs/architecture.md, "Trainer-path resume")."""
    common = [*SAC_TINY, "trainer.agent.schedule_frames=300", "trainer.save_trainer_interval=100"]
    full = _trainer("dsac_hlag", common, tmp_path / "full")
    full.train()
    ckpt = tmp_path / "ckpt"
    first = _trainer("dsac_hlag", [*common, "total_frames=200", f"trainer.save_trainer_file={ckpt}"], tmp_path / "a")
    first.train()
    assert Path(ckpt).exists()
    stored = first.replay_buffer[:].clone()
    resumed = _trainer("dsac_hlag", [*common, f"trainer.save_trainer_file={ckpt}"], tmp_path / "b")
    assert resumed.collected_frames == 200 and len(resumed.replay_buffer) == 200
    torch.testing.assert_close(resumed.replay_buffer[:]["observation"], stored["observation"])
    _assert_same(resumed.agent.loss, first.agent.loss)
    assert resumed.agent.updates == first.agent.updates == 3
    resumed.train()
    assert resumed.collected_frames == full.collected_frames == 300
    assert len(resumed.replay_buffer) == 300 and resumed.agent.updates == full.agent.updates == 6
    # the warm-up and the first batch of updates are identical to the uninterrupted run's
    torch.testing.assert_close(full.replay_buffer[:200]["observation"], stored["observation"])


def test_a_config_built_on_the_example_composes_and_switches_env(tmp_path):
    """`defaults: [example/dsac_hlag, _self_]` plus two overrides; SafetyPointGoal1-v0 is one override (the
    networks are sized from its specs)."""
    (tmp_path / "mine.yaml").write_text(
        "defaults:\n  - example/dsac_hlag\n  - _self_\nrho0: 0.5\ntotal_frames: 5000\n"
        "hydra:\n  searchpath:\n    - pkg://hcrl_torchrl.trainers.conf\n")
    cfg = _compose("mine", ["training_env.base_env.name=SafetyPointGoal1-v0", "num_cells=[16]"], config_dir=tmp_path)
    assert cfg.trainer.agent.rho0 == 0.5 and cfg.collector.total_frames == 5000
    policy = instantiate(cfg.models.policy)
    obs_dim, action_dim = env_dims("SafetyPointGoal1-v0")
    assert (obs_dim, action_dim) == (60, 2)
    out = policy(TensorDict({"observation": torch.randn(4, obs_dim)}, [4]))
    assert out["action"].shape == (4, action_dim)


def test_multi_sync_collector_needs_num_workers(tmp_path):
    cfg = _compose("dsac_hlag", ["collector=multi_sync", "collector.num_workers=2"])
    assert cfg.collector.num_workers == 2 and cfg.collector._target_.endswith("MultiSyncCollector")


def test_torchrl_train_py_trains_with_two_constraints(tmp_path):
    """The energy cost transform, a two-output cost critic and a (2,) multiplier through TorchRL's unmodified
    train.py: both multipliers are logged and each moves against its own limit."""
    (tmp_path / "config").mkdir()
    (tmp_path / "train.py").write_text(TORCHRL_TRAIN_PY)
    run_dir = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    cmd = [sys.executable, "train.py", "--config-dir", str(CONF), "--config-name", "ppo_hlag", *TINY,
           *OVERRIDES["ppo_hlag"], "+transform@training_env.transform=action_energy_cost",
           "models.cost_value.num_costs=2", "loss.multiplier.shape=[2]", "loss.cost_limit=[0.37,1000]",
           f"hydra.run.dir={run_dir}"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-4000:]
    scalars = _scalars(run_dir)
    assert {"lagrange_0", "lagrange_1", "episode_cost_1", "objective_cost_1", "harmonic_weights_2"} <= set(scalars)
    assert scalars["lagrange_1"][-1] < 0.1  # an episode's energy is far below 1,000: its multiplier falls
    assert scalars["lagrange_0"][-1] != pytest.approx(scalars["lagrange_1"][-1])
