"""The PPO minibatch update as one compiled graph (hcrl_torchrl.training.ppo_step) and the epoch's minibatch data
path (one permutation and one index per epoch): the same updates as eager, declines that fall back to eager."""

import logging

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from hcrl_torchrl import fastpath
from hcrl_torchrl.envs import make_env
from hcrl_torchrl.training import ActorRule, PPOAgent, PPOSettings
from hcrl_torchrl.training import ppo_step
from hcrl_torchrl.training.agents import epoch_minibatches
from tests.test_config import config

SMALL = ("agent.num_cells=[32,32]", "agent.epochs=2", "device=cpu")


@pytest.fixture(scope="module")
def env():
    return make_env("SafetyHopperVelocity-v1", seed=0, num_envs=2)


def _agent(env, constraint, compiled, *extra):
    cfg = config("ppo_hlag", f"constraint={constraint}", *SMALL, f"agent.compile={str(compiled).lower()}", *extra)
    torch.manual_seed(0)
    return PPOAgent.from_cfg(cfg, env, torch.device("cpu"))


@pytest.fixture(scope="module")
def data(env):
    agent = _agent(env, "lag", False)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        return env.rollout(64, agent.exploration_policy, break_when_any_done=False)  # 128 frames


def _params(agent):
    return [p.detach().clone() for p in agent.loss.parameters()]


def _update(agent, data, seed=1):
    torch.manual_seed(seed)  # the minibatch order
    return agent.update(data.clone())


# --- the data path (fast) ----------------------------------------------------------------------------------
@pytest.mark.parametrize("split", [True, False])
@pytest.mark.parametrize("size", [32, 48])  # 48: a shorter last minibatch (128 = 48 + 48 + 32)
def test_epoch_minibatches_are_the_per_minibatch_indexing(data, size, split):
    flat = data.reshape(-1)
    torch.manual_seed(3)
    old = [flat[idx] for idx in torch.randperm(flat.shape[0]).split(size)]
    state_old = torch.get_rng_state()
    torch.manual_seed(3)
    new = list(epoch_minibatches(flat, size, split=split))
    assert torch.equal(torch.get_rng_state(), state_old)  # the same draws from the generator
    assert len(new) == len(old)
    for a, b in zip(old, new):
        assert a.batch_size == b.batch_size and set(a.keys(True, True)) == set(b.keys(True, True))
        for key in a.keys(True, True):
            assert torch.equal(a.get(key), b.get(key)), key


@pytest.mark.parametrize("constraint", ["lag", "hlag"])
def test_fit_is_bit_identical_to_the_per_minibatch_loop(env, data, constraint):
    """Two epochs on the split data path (the compiled step's; here with a stand-in that declines every step, so
    the eager step runs on the views) give bit for bit the parameters of the former loop (``flat[idx]`` for
    ``idx`` in ``torch.randperm(n).split(mb)``)."""
    new = _agent(env, constraint, False, "agent.minibatch_size=48")
    new._compiled_step = type("Split", (), {"active": True, "step": staticmethod(lambda mb: None),
                                            "compile_failed": False})()  # _fit's split views, the eager step
    _update(new, data)
    old = _agent(env, constraint, False, "agent.minibatch_size=48")
    batch = data.clone()
    torch.manual_seed(1)
    old.advantages(batch)
    flat = batch.reshape(-1)
    for _ in range(old.epochs):
        for idx in torch.randperm(flat.shape[0]).split(old.minibatch):
            old.minibatch_step(flat[idx], actor=True)
    for a, b in zip(_params(old), _params(new)):
        assert torch.equal(a, b)


# --- declines (fast: nothing compiles) -----------------------------------------------------------------------
@pytest.mark.parametrize("rule,extra,reason,fallback", [
    (ActorRule("cpo"), (), "the actor update is a", "the forward-only compiled loss"),
    # a declined harmonic step runs eager: two passes through a forward-only compiled graph are slower
    (ActorRule("hlag"), ("agent.functional=true",), "functional", "the eager step")])
def test_unsupported_combination_declines_with_its_reason(env, rule, extra, reason, fallback, caplog):
    loss = PPOAgent.loss_from_cfg(config("ppo_hlag", *SMALL, *extra), env, "cpu")
    with caplog.at_level(logging.WARNING, logger="hcrl_torchrl.fastpath"):
        agent = PPOAgent(loss, PPOSettings(compile=True), rule)
    step = agent._compiled_step
    assert not step.active and reason in step.decision.reason
    assert sum("PPO compiled minibatch step declined" in r.getMessage() for r in caplog.records) == 1
    assert f"declined, {fallback} runs" in caplog.text
    assert agent.compiled is (fallback != "the eager step")  # the forward-only compiled loss, or fully eager
    assert step.step(None) is None  # declined: the agent's path runs (nothing traced, nothing raised)


def test_a_non_finite_compiled_harmonic_step_is_redone_eager_and_the_step_stays(env, data):
    """The compiled HLag step reports a non-finite solve: nothing steps on it, the eager harmonic step (not a
    forward-only compiled loss, which would compile now) redoes the update, and the next update is compiled again."""
    agent = _agent(env, "hlag", True, "agent.minibatch_size=32")
    step = agent._compiled_step
    assert step.active and step.declines_to_eager and not agent.compiled
    minibatch = agent.loss.compute_advantages(data.clone()).reshape(-1)[:32]
    calls = []

    def non_finite(batch):  # in place of the compiled graph (nothing to compile): a solve that came out non-finite
        calls.append(batch)
        return {key: torch.zeros(()) for key in ppo_step.METRIC_KEYS}, torch.tensor(False)

    step._fn = non_finite
    before = _params(agent)
    metrics = agent.minibatch_step(minibatch)
    assert len(calls) == 1 and step.active and not agent.compiled and step.calls == 0
    assert {"harmonic/alpha", "harmonic/rho"} <= set(metrics)  # the eager harmonic step ran and stepped
    assert _relative(before, _params(agent)) > 0
    agent.minibatch_step(minibatch)
    assert len(calls) == 2  # the compiled step is tried again


def test_declining_context_and_upstream_pin_decline(env, monkeypatch):
    with fastpath.declining():
        assert not _agent(env, "lag", True)._compiled_step.active
    monkeypatch.setattr(ppo_step, "CLIP_PPO_PIN", fastpath.UpstreamPin("x", lambda: [_agent], {"0"}, "nothing"))
    step = _agent(env, "lag", True)._compiled_step
    assert not step.active and "not the code this shortcut mirrors" in step.decision.reason


@pytest.mark.parametrize("constraint", ["lag", "hlag"])
def test_compile_failure_falls_back_to_eager_with_equal_results(env, data, constraint, monkeypatch, caplog):
    """torch.compile made impossible: the first update logs the reason once and every update is eager's, bit
    for bit (nothing had stepped when compiling failed)."""
    def impossible(body):
        def compiled(*args):  # what a missing C++ compiler does: the first call, which compiles, raises
            raise RuntimeError("no compiler on this platform")
        return compiled

    monkeypatch.setattr(ppo_step.CompiledPPOStep, "_compile", staticmethod(impossible))
    eager = _agent(env, constraint, False, "agent.minibatch_size=32")
    metrics_e = _update(eager, data)
    with caplog.at_level(logging.WARNING, logger="hcrl_torchrl.fastpath"):
        agent = _agent(env, constraint, True, "agent.minibatch_size=32")
        metrics_c = _update(agent, data)
    messages = [r.getMessage() for r in caplog.records if "PPO compiled minibatch step declined" in r.getMessage()]
    assert len(messages) == 1 and "no compiler on this platform" in messages[0]
    assert not agent._compiled_step.active and not agent.compiled
    for a, b in zip(_params(eager), _params(agent)):
        assert torch.equal(a, b)
    assert metrics_e.keys() == metrics_c.keys()


# --- the compiled step (compiling takes 10-30 s on 2 cores: the variants beyond the default are --runslow) ---
def test_paper_and_omnisafe_presets_compile_the_step_and_quick_does_not(env):
    """issue 39 item 4: the compiled step is the paper preset's (and omnisafe's) default, active for PPO-Lag and
    PPO-HLag at the paper's settings; the quick preset (the README's job) stays eager."""
    for preset, compiled in (("paper", True), ("omnisafe", True), ("quick", False)):
        for constraint in ("lag", "hlag"):
            cfg = config("ppo_hlag", f"preset={preset}", f"constraint={constraint}", "device=cpu")
            assert cfg.agent.compile is compiled and cfg.agent.cudagraphs is False, (preset, constraint)
            agent = PPOAgent.from_cfg(cfg, env, torch.device("cpu"))  # (compiling waits for the first update)
            step = agent._compiled_step
            assert (step is not None and step.active) is compiled, (preset, constraint, step and step.decision)


def test_cudagraphs_need_the_compiled_step_and_say_when_there_is_no_cuda_device(env, caplog):
    with pytest.raises(ValueError, match=r"agent\.cudagraphs=true .*needs agent\.compile=true"):
        PPOSettings(compile=False, cudagraphs=True)
    assert ppo_step.capture_mode(torch.device("cuda", 0), True) == ("reduce-overhead", "")
    assert ppo_step.capture_mode("cpu", False) == (None, "")
    with caplog.at_level(logging.WARNING, "hcrl_torchrl.fastpath"):
        agent = _agent(env, "lag", True, "agent.cudagraphs=true")
    assert agent._compiled_step.active and agent._compiled_step.mode is None  # compiled, without capture
    assert "not captured as a CUDA graph" in caplog.text and "device is cpu" in caplog.text


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA-graph capture needs a CUDA device")
@pytest.mark.parametrize("constraint", ["lag", "hlag"])
def test_cudagraph_captured_step_matches_eager_on_cuda(env, data, constraint):
    """On a GPU: two epochs of the captured step (agent.cudagraphs=true) give eager's parameters to 1e-5
    relative, and inductor captured every graph (no cudagraph skip)."""
    import torch._dynamo

    torch._dynamo.reset()
    cuda = torch.device("cuda")
    runs = []
    for extra in (("agent.compile=false",), ("agent.compile=true", "agent.cudagraphs=true")):
        cfg = config("ppo_hlag", f"constraint={constraint}", *SMALL[:2], "device=cuda", "agent.minibatch_size=32",
                     *extra)
        torch.manual_seed(0)
        agent = PPOAgent.from_cfg(cfg, env, cuda)
        torch.manual_seed(1)
        agent.train_on_batch(data.clone().to(cuda), 128)
        runs.append(agent)
    eager, captured = runs
    assert captured._compiled_step.mode == "reduce-overhead" and captured._compiled_step.calls == 2 * 4
    assert ppo_step.CompiledPPOStep.cudagraph_skips() == 0
    assert _relative(_params(eager), _params(captured)) <= 1e-5


def _relative(a, b):
    a = torch.cat([t.flatten() for t in a])
    b = torch.cat([t.flatten() for t in b])
    return float((a - b).norm() / a.norm())


@pytest.mark.parametrize("constraint,extra", [  # lag and hlag in every run: the paper preset's default step
    pytest.param("lag", ("cost_limit=1.0",), id="lag"), pytest.param("hlag", ("cost_limit=1.0",), id="hlag"),
    # OmniSafe's normalised objectives (preset=omnisafe)
    pytest.param("hlag", ("cost_limit=1.0", "constraint.normalize=true"), id="hlag-normalize", marks=pytest.mark.slow),
    # J_c within the limit: the Lagrangian step
    pytest.param("hlag", ("cost_limit=1000.0", "constraint.inactive_step=lagrangian"), id="hlag-inactive-lagrangian",
                 marks=pytest.mark.slow),
])
def test_compiled_step_matches_eager_after_two_epochs(env, data, constraint, extra):
    import torch._dynamo

    torch._dynamo.reset()
    runs = []
    for compiled in (False, True):  # train_on_batch: the lr schedule, and lambda stepping before every update
        agent = _agent(env, constraint, compiled, "agent.minibatch_size=32", "multiplier_cadence=update",
                       "constraint.lr=0.05", "constraint.lr_end=0.05", *extra)
        initial, lam0 = _params(agent), agent.loss.multiplier.value.detach().clone()
        torch.manual_seed(1)
        runs.append((agent, agent.train_on_batch(data.clone(), 128)))
    (eager, metrics_e), (compiled, metrics_c) = runs
    step = compiled._compiled_step
    assert step.active and step.calls == 2 * 4, step.decision  # every update of both epochs ran compiled
    assert not torch.equal(compiled.loss.multiplier.value, lam0)  # lambda moved between the compiled updates
    if "constraint.inactive_step=lagrangian" in extra:
        assert not compiled.actor_update.constraint_active and float(metrics_c["harmonic/inactive"]) == 1.0
    torch.testing.assert_close(compiled.loss.multiplier.value, eager.loss.multiplier.value, rtol=1e-6, atol=0)
    assert _relative(_params(eager), initial) > 1e-4  # the updates moved the weights
    for a, b in zip(_params(eager), _params(compiled)):
        assert float((a - b).norm()) <= 1e-5 * max(float(a.norm()), 1e-6)
    assert _relative(_params(eager), _params(compiled)) <= 1e-5
    assert metrics_e.keys() == metrics_c.keys()
    for key in metrics_e:
        torch.testing.assert_close(metrics_c[key].float(), metrics_e[key].float(), rtol=1e-4, atol=1e-5)
    if constraint == "hlag" and "constraint.inactive_step=lagrangian" not in extra:
        assert set(compiled.harmonic.last_stats) >= {"alpha", "cos", "rho", "finite"}


@pytest.mark.slow
def test_sigkill_resume_is_exact_with_the_compiled_step(tmp_path, monkeypatch):
    """tests/test_faults.py's PPO run with agent.compile=true: killed three times and resumed, it ends with the
    uninterrupted run's parameters, optimizer state, cost window and evaluations, bit for bit."""
    from tests import test_faults

    script, overrides = test_faults.CONFIGS["ppo"]
    eager = [o for o in overrides if o != "agent.compile=false"]
    monkeypatch.setitem(test_faults.CONFIGS, "ppo", (script, [*eager, "agent.compile=true"]))
    total, kills = 2000, 3
    reference, interval = test_faults.uninterrupted(tmp_path, "ppo", total)
    killed, survived = test_faults.killed_and_resumed(tmp_path, "ppo", total, kills, seed=0, interval=interval)
    assert survived == kills
    test_faults.assert_same_outcome(reference, killed, "ppo", total)
