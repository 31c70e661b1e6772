"""The scripts' TorchRL parts by config group: collector, replay buffer storage and sampler, env transforms;
the plain-torch prioritized sampler against the rule it implements; deprecated config keys."""

import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, RandomSampler, ReplayBuffer
from torchrl.envs import RewardScaling, TransformedEnv, VecNormV2

from hcrl_torchrl.envs import make_env
from hcrl_torchrl.replay import TensorPrioritizedSampler, prioritized_sampler, torchrl_segment_trees_load
from hcrl_torchrl.training import SACAgent, make_collector, make_replay_buffer
from hcrl_torchrl.training.components import build_transforms, sync_eval_transforms, worker_env_factory
from hcrl_torchrl.training.config import migrate_deprecated_keys
from hcrl_torchrl.training.run import _config_changes

ROOT = Path(__file__).resolve().parents[1]
CONF = str(ROOT / "conf")
TINY = ["preset=quick", "agent.num_cells=[16]", "device=cpu", "logger=none"]


def config(name, *overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(name, overrides=[*TINY, *overrides])


@pytest.mark.parametrize("storage,storage_cls", [("lazy_tensor", LazyTensorStorage), ("lazy_memmap", LazyMemmapStorage)])
@pytest.mark.parametrize("sampler", ["random", "prioritized"])
def test_replay_buffer_group_builds_torchrl_parts(storage, storage_cls, sampler):
    cfg = config("dsac_hlag", f"replay_buffer/storage={storage}", f"replay_buffer/sampler={sampler}",
                 "replay_buffer.storage.max_size=50", "replay_buffer.batch_size=8")
    rb = make_replay_buffer(cfg, "cpu")
    assert type(rb) is ReplayBuffer and type(rb._storage) is storage_cls and rb._storage.max_size == 50
    if sampler == "random":
        assert type(rb.sampler) is RandomSampler
    else:
        from torchrl.data import PrioritizedSampler

        assert isinstance(rb.sampler, (PrioritizedSampler, TensorPrioritizedSampler))
    rb.extend(TensorDict(x=torch.arange(20.0), batch_size=[20]))
    assert rb.sample().shape == (8,)


def test_collector_group_builds_torchrl_collectors():
    env = make_env("SafetyHopperVelocity-v1", seed=0)
    cfg = config("ppo_hlag", "frames_per_batch=40")
    agent_policy = _policy(env)
    sync = make_collector(cfg, env, agent_policy, 80, "cpu")
    assert type(sync) is Collector
    sync.shutdown()
    cfg = config("ppo_hlag", "collector=multi_sync", "frames_per_batch=40")
    multi = make_collector(cfg, env, agent_policy, 80, "cpu", env_factory=worker_env_factory(cfg, "cpu"))
    try:
        assert type(multi) is MultiSyncCollector and multi.num_workers == 2
        batch = next(iter(multi))
        assert batch.numel() == 40 and ("next", "cost") in batch.keys(True)
    finally:
        multi.shutdown()


def _policy(env):
    from hcrl_torchrl.modules import TanhNormalSampler, make_ppo_models

    actor, _, _ = make_ppo_models(env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1],
                                  num_cells=[8])
    return TanhNormalSampler(actor)


def test_transforms_apply_in_order_and_the_eval_env_gets_what_the_policy_sees():
    cfg = config("dsac_hlag", "transform=[vec_norm_v2,reward_scaling]", "transform.reward_scaling.scale=0.5")
    env, eval_env = build_transforms(cfg, make_env("SafetyHopperVelocity-v1", seed=0),
                                     make_env("SafetyHopperVelocity-v1", seed=1))
    assert [type(t) for t in env.transform] == [VecNormV2, RewardScaling]
    assert [type(t) for t in eval_env.transform] == [VecNormV2]  # the reward scaling trains, it is not judged
    rollout = env.rollout(50)
    raw = rollout["next", "reward"].squeeze(-1)
    # the reported return stays the unscaled one (episode_reward is summed inside make_env, before the transforms)
    assert torch.allclose(rollout["next", "episode_reward"][-1].squeeze(), (raw / 0.5).sum(), rtol=1e-5)
    sync_eval_transforms(env, eval_env)
    def stats(transform):
        return {k: v.clone() for k, v in transform.state_dict()["_extra_state"].items()}

    train_stats, eval_stats = stats(env.transform[0]), stats(eval_env.transform[0])
    assert train_stats.keys() == eval_stats.keys() and len(train_stats) == 3  # loc, var, count
    assert all(torch.equal(train_stats[k], eval_stats[k]) for k in train_stats)
    assert eval_env.transform[0].frozen
    eval_env.rollout(20)  # frozen: the evaluation episodes do not move the statistics
    assert all(torch.equal(eval_stats[k], v) for k, v in stats(eval_env.transform[0]).items())


def test_tensor_prioritized_sampler_draws_by_priority_with_the_importance_weights():
    torch.manual_seed(0)
    storage = LazyTensorStorage(10)
    rb = ReplayBuffer(storage=storage, sampler=TensorPrioritizedSampler(10, alpha=0.5, beta=0.4), batch_size=4)
    rb.extend(TensorDict(x=torch.arange(4.0), batch_size=[4]))
    assert torch.equal(rb.sampler._priority[:4], torch.ones(4, dtype=torch.float64))  # new: the max priority
    td_error = torch.tensor([1.0, 4.0, 9.0, 0.0])
    rb.update_priority(torch.arange(4), td_error)
    p = (td_error.double() + 1e-8) ** 0.5
    rb.extend(TensorDict(x=torch.tensor([4.0]), batch_size=[1]))
    assert rb.sampler._priority[4] == p.max()  # a new transition gets the largest priority so far
    p = torch.cat([p, p.max().reshape(1)])
    counts = torch.zeros(5)
    for _ in range(4000):
        _, info = rb.sample(return_info=True)
        counts += torch.bincount(info["index"], minlength=5)
        weight = info["priority_weight"].double()
        assert torch.allclose(weight, (p[info["index"]] / p.min()) ** -0.4, rtol=1e-6)
    share = counts / counts.sum()
    assert torch.allclose(share, (p / p.sum()).float(), atol=0.01), share


def test_tensor_prioritized_sampler_round_trips_a_checkpoint(tmp_path):
    rb = ReplayBuffer(storage=LazyTensorStorage(8), sampler=TensorPrioritizedSampler(8, alpha=0.7, beta=0.5))
    rb.extend(TensorDict(x=torch.arange(6.0), batch_size=[6]))
    rb.update_priority(torch.tensor([0, 3]), torch.tensor([5.0, 0.25]))
    rb.dumps(tmp_path / "rb")
    other = ReplayBuffer(storage=LazyTensorStorage(8), sampler=TensorPrioritizedSampler(8, alpha=0.7, beta=0.5))
    other.loads(tmp_path / "rb")
    assert torch.equal(other.sampler._priority, rb.sampler._priority)
    assert other.sampler.default_priority == rb.sampler.default_priority
    with pytest.raises(ValueError, match="priorities of a buffer of 8 transitions, this sampler holds 4"):
        TensorPrioritizedSampler(4, alpha=0.7, beta=0.5).loads(tmp_path / "rb" / "sampler")


@pytest.mark.parametrize("kwargs,message", [
    (dict(max_capacity=0, alpha=0.5, beta=0.5), "max_capacity must be an integer >= 1, got 0"),
    (dict(max_capacity=4, alpha=-1, beta=0.5), "alpha must be a finite number >= 0, got -1"),
    (dict(max_capacity=4, alpha=0.5, beta=0.5, eps=0), "eps must be a finite number > 0, got 0"),
])
def test_tensor_prioritized_sampler_refuses_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TensorPrioritizedSampler(**kwargs)


@pytest.mark.skipif(not torchrl_segment_trees_load(), reason="TorchRL's C++ extension does not load with this torch")
def test_tensor_prioritized_sampler_gives_torchrl_weights():
    from torchrl.data import PrioritizedSampler

    assert isinstance(prioritized_sampler(8, 0.6, 0.4), PrioritizedSampler)
    ours, theirs = (ReplayBuffer(storage=LazyTensorStorage(8), sampler=s)
                    for s in (TensorPrioritizedSampler(8, 0.6, 0.4), PrioritizedSampler(8, 0.6, 0.4)))
    for rb in (ours, theirs):
        rb.extend(TensorDict(x=torch.arange(5.0), batch_size=[5]))
        rb.update_priority(torch.arange(5), torch.tensor([0.5, 1.0, 2.0, 3.0, 0.1]))
    index = torch.arange(5)
    assert torch.allclose(ours.sampler._priority[index].float(), torch.as_tensor(theirs.sampler._sum_tree[index]).float())


def test_the_agent_feeds_td_errors_to_a_prioritized_buffer_and_weights_its_critic_losses():
    cfg = config("dsac_hlag", "replay_buffer/sampler=prioritized", "replay_buffer.storage.max_size=300",
                 "replay_buffer.batch_size=16", "init_random_frames=0", "frames_per_update=25")
    env = make_env("SafetyHopperVelocity-v1", seed=0)
    agent = SACAgent.from_cfg(cfg, env, "cpu")
    data = env.rollout(100, break_when_any_done=False)
    agent.train_on_batch(data, 100)
    priority = agent.replay_buffer.sampler._priority[:100]
    assert (priority != 1.0).any() and (priority > 0).all()  # the sampled transitions got their TD errors
    batch, index = agent.sample()
    weights = batch.get(agent.loss.tensor_keys.priority_weight)
    assert index.shape == weights.shape == (16,)
    weighted, _, _ = agent.loss.qvalue_loss(batch)
    unweighted, _, _ = agent.loss.qvalue_loss(batch.exclude(agent.loss.tensor_keys.priority_weight))
    assert not torch.allclose(weighted, unweighted)


def test_deprecated_agent_keys_move_with_a_warning_and_old_runs_still_resume():
    cfg = config("dsac_hlag", "agent.batch_size=32", "agent.buffer_size=1000")
    with pytest.warns(FutureWarning, match=r"agent.batch_size=32 is deprecated.*replay_buffer.batch_size=32"):
        migrate_deprecated_keys(cfg)
    assert cfg.replay_buffer.batch_size == 32 and cfg.replay_buffer.storage.max_size == 1000
    # a run started before the rename: its config.yaml has the agent keys and no replay_buffer / collector nodes
    old = OmegaConf.create(OmegaConf.to_container(config("dsac_hlag")))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        del old["replay_buffer"], old["collector"]
        old.agent.batch_size, old.agent.buffer_size = 128, 10000
    assert _config_changes(old, config("dsac_hlag")) == []
    old.agent.batch_size = 64
    assert _config_changes(old, config("dsac_hlag")) == ["replay_buffer.batch_size: 64 -> 128"]


def test_help_lists_the_torchrl_groups():
    out = subprocess.run([sys.executable, str(ROOT / "sota-implementations" / "dsac_hlag.py"), "--help"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120).stdout
    for line in ("collector: multi_async, multi_sync, sync", "replay_buffer/sampler: prioritized, random",
                 "replay_buffer/storage: lazy_memmap, lazy_tensor"):
        assert line in out, out
    assert "transform:" in out and "vec_norm_v2" in out and "reward_scaling" in out


@pytest.mark.parametrize("override,message", [
    ("collector=fast", "Could not find 'collector/fast'"),
    ("collector.num_workrs=2", "Could not override 'collector.num_workrs'"),
])
def test_a_bad_group_value_or_key_fails_before_any_file_is_written(tmp_path, override, message):
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(ROOT / "sota-implementations" / "dsac_hlag.py"), override,
                           f"hydra.run.dir={run_dir}"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode != 0 and message in proc.stderr, proc.stderr[-2000:]
    if override.startswith("collector="):
        assert "Available options" in proc.stderr and "multi_sync" in proc.stderr
    assert not run_dir.exists()


@pytest.mark.slow  # two worker processes start (torch and torchrl imported in each): ~1 min on 2 cores
def test_dsac_script_trains_with_multi_sync_workers_memmap_storage_and_prioritized_replay(tmp_path):
    run_dir = tmp_path / "run"
    proc = subprocess.run([sys.executable, str(ROOT / "sota-implementations" / "dsac_hlag.py"), *TINY,
                           "collector=multi_sync", "replay_buffer/storage=lazy_memmap",
                           "replay_buffer/sampler=prioritized", "transform=[reward_scaling]", "total_frames=1200",
                           "frames_per_batch=400", "init_random_frames=400", "eval_every=1200", "eval_episodes=1",
                           "checkpoint_every=800", "progress_bar=false", f"hydra.run.dir={run_dir}"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (run_dir / "eval.json").exists()
    saved = OmegaConf.load(run_dir / "config.yaml")
    assert saved.collector._target_ == "torchrl.collectors.MultiSyncCollector"
    assert saved.replay_buffer.storage._target_ == "torchrl.data.LazyMemmapStorage"
    assert list(saved.transform) == ["reward_scaling"]


def test_the_sampler_pickled_for_a_worker_takes_the_same_decision_and_draws_the_same_actions():
    """Multiprocess collectors pickle the policy: TanhNormalSampler travels as its actor and decides again
    where it lands; the copy's draws equal the original's (and the public path's) for the same seed."""
    import pickle

    env = make_env("SafetyHopperVelocity-v1", seed=0)
    sampler = _policy(env)
    copy = pickle.loads(pickle.dumps(sampler))
    assert sampler.fast_path.active  # the shortcut is what travels and is compared
    assert copy.fast_path.active == sampler.fast_path.active and copy.fast_path.reason == sampler.fast_path.reason
    obs = TensorDict(observation=torch.randn(5, env.observation_spec["observation"].shape[-1]), batch_size=[5])
    outs = []
    for module in (sampler, copy, sampler.actor):
        torch.manual_seed(3)
        outs.append(module(obs.clone()))
    for out in outs[1:]:
        assert torch.equal(out["action"], outs[0]["action"])
        assert torch.equal(out["action_log_prob"], outs[0]["action_log_prob"])
