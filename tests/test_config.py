"""Bad training config values are refused by check_config, naming the key and the value (before any file)."""

import re
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from hcrl_torchrl.training.config import check_config

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def config(name, *overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(name, overrides=list(overrides))


@pytest.mark.parametrize("name", ["dsac_hlag", "ppo_hlag"])
@pytest.mark.parametrize("preset", ["paper", "quick"])
def test_shipped_configs_pass(name, preset):
    check_config(config(name, f"preset={preset}"), name.split("_")[0])


@pytest.mark.parametrize("name,override,message", [
    ("dsac_hlag", "replay_buffer.batch_size=0", "replay_buffer.batch_size must be an integer >= 1, got 0"),
    ("dsac_hlag", "replay_buffer.storage.max_size=-3", "replay_buffer.storage.max_size must be an integer >= 1, got -3"),
    ("dsac_hlag", "collector=multi_sync collector.num_workers=0", "collector.num_workers must be an integer >= 1, got 0"),
    ("dsac_hlag", "collector._target_=torch.nn.Linear", "collector._target_='torch.nn.Linear' is not a"),
    ("ppo_hlag", "collector._target_=torchrl.collectors.NoSuchCollector", "collector._target_='torchrl.collectors.NoSuch"),
    ("dsac_hlag", "replay_buffer/storage=lazy_memmap replay_buffer.storage._target_=torchrl.data.RandomSampler",
     "replay_buffer.storage._target_='torchrl.data.RandomSampler' is not a"),
    ("ppo_hlag", "collector=multi_async transform=[vec_norm_v2]", "transform ['vec_norm_v2'] keeps statistics"),
    ("dsac_hlag", "agent.gamma=1.5", "agent.gamma must be a finite number in [0, 1], got 1.5"),
    ("ppo_hlag", "agent.epochs=2.5", "agent.epochs must be an integer >= 1, got 2.5"),
    ("ppo_hlag", "agent.minibatch_size=true", "agent.minibatch_size must be an integer >= 1, got True"),
    ("dsac_hlag", "agent.num_cells=[64,0]", "agent.num_cells must be a non-empty list of positive integers"),
    ("ppo_hlag", "agent.activation=swish", "agent.activation must be one of ('gelu', 'tanh', 'relu'), got 'swish'"),
    ("dsac_hlag", "agent.critic=td3", "agent.critic must be one of ('dsac-t', 'sac'), got 'td3'"),
    ("dsac_hlag", "agent.tau=0", "agent.tau must be a finite number in (0, 1], got 0"),
    ("ppo_hlag", "agent.actor_lr=-1", "agent.actor_lr must be a finite number > 0, got -1"),
    ("dsac_hlag", "frames_per_update=0", "frames_per_update must be an integer >= 1, got 0"),
    ("dsac_hlag", "multiplier_warmup=maybe", "multiplier_warmup must be true or false, got 'maybe'"),
    ("dsac_hlag", "agent.compile=1", "agent.compile must be true or false, got 1"),
    ("ppo_hlag", "agent.cudagraphs=yes", "agent.cudagraphs must be true or false, got 'yes'"),
    ("ppo_hlag", "agent.compile=false agent.cudagraphs=true", "agent.cudagraphs=true captures the compiled minibatch "
     "step: it needs agent.compile=true"),
    ("dsac_hlag", "agent.num_cost_qvalue_nets=0", "agent.num_cost_qvalue_nets must be an integer >= 1, got 0"),
    ("dsac_hlag", "total_frames=-5", "total_frames must be an integer > 0, got -5"),
    # the constraint method's own schema (its spec in hcrl_torchrl/constraints.py)
    ("dsac_hlag", "constraint.lambda0=-1", "constraint.lambda0 must be a finite number >= 0, got -1"),
    ("ppo_hlag", "constraint=pid", None),
    ("ppo_hlag", "constraint=cpo", None),
    ("dsac_hlag", "constraint.adaptive_rho=maybe", "constraint.adaptive_rho must be true or false, got 'maybe'"),
    ("dsac_hlag", "+constraint.kappa=0.1", "constraint=hlag: unknown keys ['kappa']"),
    ("dsac_hlag", "~constraint.lr_end", "constraint=hlag: missing keys ['lr_end']"),
    ("ppo_hlag", "constraint=cpo constraint.cg_iterations=0", "constraint.cg_iterations must be an integer >= 1, got 0"),
    ("dsac_hlag", "constraint=ipo", "constraint=ipo does not apply to dsac (only to ppo)"),
])
def test_bad_values_are_named(name, override, message):
    cfg = config(name, *override.split())
    if message is None:  # a shipped method's config passes its schema
        check_config(cfg, name.split("_")[0])
        return
    with pytest.raises(ValueError, match=re.escape(message)):
        check_config(cfg, name.split("_")[0])


def test_unknown_agent_keys_are_refused_by_the_schema():
    with pytest.raises(Exception, match="agent_lr"):
        config("dsac_hlag", "agent.agent_lr=1e-3")


@pytest.mark.slow  # compiling takes 20-40 s per critic kind on 2 cores
@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
def test_compiled_critic_loss_matches_eager(critic):
    """agent.compile=true: the compiled critic loss gives eager's losses, gradients and DSAC-T's sigma-bar
    update (inductor told to draw random numbers as eager does)."""
    import torch
    import torch._inductor.config as inductor_config

    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.training import make_replay_buffer

    env = make_env("SafetyHopperVelocity-v1", seed=0)
    cfg = config("dsac_hlag", f"agent.critic={critic}", "agent.num_cells=[32,32]", "replay_buffer.batch_size=64",
                 "replay_buffer.storage.max_size=1000", "device=cpu")
    buffer = make_replay_buffer(cfg, torch.device("cpu"))
    buffer.extend(env.rollout(300, break_when_any_done=False))
    batch = buffer.sample()
    import torch._dynamo.utils

    results, graphs = [], []
    for compiled in (False, True):
        before = torch._dynamo.utils.counters["stats"]["unique_graphs"]
        with inductor_config.patch(fallback_random=True):
            results.append(_critic_loss_and_grads(cfg, env, batch, compiled))
        graphs.append(torch._dynamo.utils.counters["stats"]["unique_graphs"] - before)
    assert graphs[0] == 0 and graphs[1] >= 1  # the compiled run went through dynamo, the eager one did not
    (q_e, qc_e, g_e, b_e), (q_c, qc_c, g_c, b_c) = results
    torch.testing.assert_close(q_c, q_e, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(qc_c, qc_e, rtol=1e-5, atol=1e-6)
    for a, b in zip(g_e, g_c):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
    for a, b in zip(b_e, b_c):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6, equal_nan=True)


@pytest.mark.slow  # compiling the PPO loss takes 20-40 s per constraint rule on 2 cores
@pytest.mark.parametrize("constraint", ["lag", "hlag"])
def test_compiled_ppo_update_matches_eager(constraint):
    """agent.compile=true for PPO: the same minibatch updates as eager (the Lagrangian total in one backward
    through the compiled graph; for HLag the critics' backward keeps the graph for the wrapper's two passes)."""
    import torch
    import torch._dynamo.utils
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.training import PPOAgent

    env = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=2)
    params, graphs = [], []
    for compiled in (False, True):
        cfg = config("ppo_hlag", f"constraint={constraint}", "agent.num_cells=[32,32]", "agent.minibatch_size=32",
                     "agent.epochs=2", "device=cpu", f"agent.compile={str(compiled).lower()}")
        torch._dynamo.reset()  # this agent's own graphs (the cache would serve the other rule's)
        torch.manual_seed(0)
        agent = PPOAgent.from_cfg(cfg, env, torch.device("cpu"))
        if not compiled:
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                data = env.rollout(64, agent.exploration_policy, break_when_any_done=False)  # 128 frames
        initial = [p.detach().clone() for p in agent.loss.parameters()]
        before = torch._dynamo.utils.counters["stats"]["unique_graphs"]
        torch.manual_seed(1)  # the minibatch order
        agent.update(data.clone())
        graphs.append(torch._dynamo.utils.counters["stats"]["unique_graphs"] - before)
        params.append([p.detach().clone() for p in agent.loss.parameters()])
    assert graphs[0] == 0 and graphs[1] >= 1  # the compiled run went through dynamo, the eager one did not
    assert any(not torch.equal(a, b) for a, b in zip(params[1], initial))  # the compiled updates moved the weights
    for a, b in zip(*params):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
    if constraint == "hlag":  # graphs a Lag agent compiled, served by the cache to an HLag agent of the process
        torch._dynamo.reset()
        for rule in ("lag", "hlag"):
            cfg = config("ppo_hlag", f"constraint={rule}", "agent.num_cells=[32,32]", "agent.minibatch_size=32",
                         "agent.epochs=1", "device=cpu", "agent.compile=true")
            PPOAgent.from_cfg(cfg, env, torch.device("cpu")).update(data.clone())  # HLag's backward runs more than once


def _critic_loss_and_grads(cfg, env, batch, compiled: bool):
    import torch

    from hcrl_torchrl.training import SACAgent

    torch.manual_seed(0)
    cfg.agent.compile = compiled
    loss = SACAgent.from_cfg(cfg, env, torch.device("cpu")).loss
    params = [p for p in loss.parameters() if p.requires_grad]
    torch.manual_seed(1)
    loss_q, loss_qc, _ = loss.qvalue_loss(batch.clone())
    grads = torch.autograd.grad(loss_q + loss_qc, params, allow_unused=True)
    return loss_q.detach(), loss_qc.detach(), grads, [b.clone() for b in loss.buffers()]


@pytest.mark.parametrize("coeff", [0.0, 0.01])
def test_ppo_entropy_bonus_follows_its_coefficient(coeff):
    """agent.entropy_coeff=0: no entropy bonus term (its Monte-Carlo estimate would be differentiated for a zero
    contribution), and g_r is the clipped objective alone; > 0: the bonus is part of g_r, as for SAC's entropy."""
    import torch

    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.training import PPOAgent

    agent = PPOAgent.from_cfg(config("ppo_hlag", f"agent.entropy_coeff={coeff}", "agent.num_cells=[16]", "device=cpu"),
                     make_env("SafetyHopperVelocity-v1", seed=0), torch.device("cpu"))
    assert agent.loss.entropy_bonus == (coeff > 0)
    assert agent.reward_keys == (["loss_objective", "loss_entropy"] if coeff > 0 else ["loss_objective"])
    assert agent.harmonic.reward_key == agent.reward_keys


def test_schedule_horizon_is_schedule_frames_or_total_frames():
    from omegaconf import OmegaConf

    from hcrl_torchrl.training.agents import schedule_horizon
    assert schedule_horizon(OmegaConf.create({"total_frames": 300, "schedule_frames": None})) == 300
    assert schedule_horizon(OmegaConf.create({"total_frames": 300})) == 300
    assert schedule_horizon(OmegaConf.create({"total_frames": 300, "schedule_frames": 1000})) == 1000
