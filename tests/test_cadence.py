"""The multiplier's cadence and cost signal (issue 37): the episode-cost window, lambda stepped once per gradient
update (Algorithm 1) or once per batch, OmniSafe's Adam dual ascent and PID controller, its normalised surrogate
and the ``omnisafe`` preset."""

import itertools
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict

from hcrl_torchrl.cadence import EpisodeCostWindow, MultiplierCadence
from hcrl_torchrl.constraints import constraint_method
from hcrl_torchrl.multipliers import LagrangeMultiplier, PIDLagrangeMultiplier

ROOT = Path(__file__).resolve().parents[1]


def batch(done, cost, names=None) -> TensorDict:
    done, cost = torch.as_tensor(done), torch.as_tensor(cost, dtype=torch.float32)
    return TensorDict({"next": {"done": done.unsqueeze(-1), "episode_cost": cost.unsqueeze(-1)}}, list(done.shape),
                      names=names)


# --- the window ------------------------------------------------------------------------------------------------
def test_the_window_averages_the_last_episodes_in_the_order_they_ended():
    rng = np.random.default_rng(0)
    window, ended = EpisodeCostWindow(size=7), []  # ended: the reference, a plain list in end order
    for _ in range(6):
        done = rng.random((3, 5)) < 0.3  # [envs, time], as a collector of 3 envs gives it
        cost = rng.uniform(0, 50, (3, 5)).astype(np.float32)
        count = window.observe(batch(done, cost, names=[None, "time"]))
        ended += [cost[e, t] for t in range(5) for e in range(3) if done[e, t]]  # by time, then env
        assert count == done.sum()
        if ended:
            assert float(window.value) == pytest.approx(float(np.mean(ended[-7:])), rel=1e-6)
    assert window.count == min(len(ended), 7)


def test_a_window_of_zero_is_the_latest_batchs_episodes_and_none_without_one():
    window = EpisodeCostWindow(size=0)
    assert window.value is None
    window.observe(batch([True, False, True], [4.0, 9.0, 8.0]))
    assert float(window.value) == 6.0
    window.observe(batch([False, False], [1.0, 2.0]))
    assert window.value is None  # no episode ended in the latest batch: no J_c, no step


def test_a_non_finite_episode_cost_is_refused_and_the_window_keeps_its_state():
    window = EpisodeCostWindow(size=3)
    window.observe(batch([True, True], [2.0, 4.0]))
    with pytest.raises(ValueError, match=r"finished episodes' costs must be finite, got \[nan\]"):
        window.observe(batch([True], [float("nan")]))
    assert window.count == 2 and float(window.value) == 3.0


def test_the_window_round_trips_through_its_state_dict_and_refuses_another_size():
    window = EpisodeCostWindow(size=3)
    window.observe(batch([True, True, True, True], [1.0, 2.0, 3.0, 10.0]))
    other = EpisodeCostWindow(size=3)
    other.load_state_dict(window.state_dict())
    assert other.count == 3 and float(other.value) == float(window.value) == 5.0
    with pytest.raises(ValueError, match="the checkpoint's cost window holds 3 episodes, this one 5"):
        EpisodeCostWindow(size=5).load_state_dict(window.state_dict())
    with pytest.raises(ValueError, match="multiplier_cadence must be one of \\('update', 'batch'\\), got 'epoch'"):
        MultiplierCadence(None, "epoch")


# --- OmniSafe's multipliers ------------------------------------------------------------------------------------
def test_adam_dual_ascent_is_omnisafes_lagrange_step():
    """OmniSafe 0.5's Lagrange: a Parameter lambda, torch.optim.Adam on -lambda (J_c - d), then clamp at 0."""
    rng = np.random.default_rng(1)
    ours = LagrangeMultiplier(0.001, lr=0.035, activation="projection", optimizer="adam", max_value=float("inf"))
    lam = torch.nn.Parameter(torch.tensor(0.001))
    adam = torch.optim.Adam([lam], lr=0.035)
    for cost in rng.uniform(0, 60, 200):
        adam.zero_grad()
        (-lam * (float(cost) - 25.0)).backward()
        adam.step()
        lam.data.clamp_(0.0, None)
        assert float(ours.update(float(cost), 25.0)) == pytest.approx(float(lam.detach()), rel=1e-5, abs=1e-7)
    assert float(lam.detach()) > 0.1  # it moved (the costs average above the limit)


def omnisafe_pid(costs, *, kp, ki, kd, d_delay, a_p, a_d, limit, init):
    """OmniSafe 0.5's PIDLagrangian.pid_update (sum_norm, so no cap), written out in plain Python."""
    pid_i, delta_p, cost_d, history, out = init, 0.0, 0.0, [0.0], []
    for cost in costs:
        delta = cost - limit
        pid_i = max(0.0, pid_i + delta * ki)
        delta_p = a_p * delta_p + (1 - a_p) * delta
        cost_d = a_d * cost_d + (1 - a_d) * cost
        pid_d = max(0.0, cost_d - history[0])
        out.append(max(0.0, kp * delta_p + pid_i + kd * pid_d))
        history = (history + [cost_d])[-d_delay:]
    return out


def test_pid_is_omnisafes_cppopid_controller_after_its_derivative_delay():
    gains = dict(kp=0.1, ki=0.01, kd=0.01, d_delay=10)
    costs = list(np.random.default_rng(2).uniform(0, 80, 60))
    reference = omnisafe_pid(costs, **gains, a_p=0.95, a_d=0.95, limit=25.0, init=0.001)
    ours = PIDLagrangeMultiplier(0.001, **gains, ema_p=0.95, ema_d=0.95, max_value=float("inf"))
    got = [float(ours.update(c, 25.0)) for c in costs]
    # from update d_delay + 1 on both compare with the smoothed cost d_delay updates back; before, OmniSafe's
    # history starts at 0 and ours at the first smoothed cost (docs/objectives.md)
    np.testing.assert_allclose(got[10:], reference[10:], rtol=1e-5)
    # (C - C_1 <= C - 0: ours never above OmniSafe's there)
    assert all(g <= r + 1e-7 for g, r in zip(got[:10], reference[:10])) and got[:10] != reference[:10]


def test_pid_defaults_keep_the_previous_derivative_and_load_an_earlier_checkpoint():
    """At ema_d = 0 and d_delay = 1, D = max(0, J_c - previous J_c) (0 at the first update), as before; a state
    dict of the earlier layout (previous_cost, derivative) loads."""
    pid = PIDLagrangeMultiplier(0.1, kp=0.0, ki=0.0, kd=1.0)
    assert [round(float(pid.update(c)), 6) for c in (5.0, 8.0, 6.0, 9.0)] == [0.1, 3.1, 0.1, 3.1]
    old = {k: v for k, v in pid.state_dict().items() if k not in ("smoothed_cost", "cost_history")}
    old.update(previous_cost=torch.tensor(9.0), derivative=torch.tensor(3.0))
    fresh = PIDLagrangeMultiplier(0.1, kp=0.0, ki=0.0, kd=1.0)
    fresh.load_state_dict(old)
    assert float(fresh.update(12.0)) == pytest.approx(0.1 + 3.0)


def test_the_normalised_surrogate_divides_the_actor_step_by_one_plus_lambda():
    from hcrl_torchrl.backward import harmonic_backward

    torch.manual_seed(0)
    net, x = torch.nn.Linear(3, 1), torch.randn(16, 3)
    lam = torch.tensor(0.5)

    def grad_of(name, normalize):
        net.zero_grad()
        optimizer = torch.optim.SGD(net.parameters(), lr=0.1)
        update = constraint_method(name).actor_update(optimizer, reward_keys=["loss_actor"], cost_key="actor_cost",
                                                      rho0=0.9, normalize=normalize)
        update.backward({"loss_actor": net(x).mean(), "actor_cost": (net(x) ** 2).mean(), "lagrange": lam})
        return net.weight.grad.clone()

    torch.testing.assert_close(grad_of("lag", True), grad_of("lag", False) / 1.5)
    net.zero_grad()
    harmonic_backward(net(x).mean(), (net(x) ** 2).mean(), lam, [net.weight, net.bias], rho0=0.9, adaptive=False)
    harmonic = net.weight.grad.clone()
    torch.testing.assert_close(grad_of("hlag", True), harmonic / 1.5)


# --- the agents ------------------------------------------------------------------------------------------------
def _rollout(env, policy, frames):
    with torch.no_grad():
        return env.rollout(frames, policy, break_when_any_done=False)


def _record_order(agent, events):
    """Wrap the multiplier's update and the loss forward so that ``events`` lists 'step' / 'loss' in call order."""
    multiplier, loss = agent.loss.multiplier, agent.loss
    update, forward, qvalue = multiplier.update, loss.forward, getattr(loss, "qvalue_loss", None)
    multiplier.update = lambda *a, **k: (events.append("step"), update(*a, **k))[1]
    loss.forward = lambda *a, **k: (events.append("loss"), forward(*a, **k))[1]
    if qvalue is not None:
        loss.qvalue_loss = lambda *a, **k: (events.append("loss"), qvalue(*a, **k))[1]


def _reference_multiplier(kind):
    if kind == "lag":
        return LagrangeMultiplier(0.1, lr=0.01)
    return PIDLagrangeMultiplier(0.1, kp=0.1, ki=0.05, kd=0.01)


@pytest.mark.parametrize("kind", ["lag", "pid"])
@pytest.mark.parametrize("cadence", ["update", "batch"])
def test_ppo_steps_lambda_before_each_minibatch_update_or_once_per_batch(kind, cadence):
    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.modules import make_ppo_models
    from hcrl_torchrl.objectives import LagrangianPPOLoss
    from hcrl_torchrl.training import ActorRule, PPOAgent, PPOSettings

    torch.manual_seed(0)
    env = make_env("SafetyHopperVelocity-v1", seed=0)
    loss = LagrangianPPOLoss(*make_ppo_models(11, 3, num_cells=[8]), multiplier=_reference_multiplier(kind),
                             cost_limit=1.0)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    agent = PPOAgent(loss, PPOSettings(epochs=2, minibatch_size=50, schedule_frames=10**6),
                     ActorRule(kind, multiplier_lr=(0.01, 0.01), multiplier_cadence=cadence, cost_window=4))
    reference, ended, events = _reference_multiplier(kind), [], []
    _record_order(agent, events)
    for _ in range(2):
        data = _rollout(env, agent.policy, 200)
        done = data["next", "done"].squeeze(-1)
        ended += data["next", "episode_cost"].squeeze(-1)[done].tolist()
        lam = agent.train_on_batch(data, 200)["lagrange"]
        steps = 2 * 4 if cadence == "update" else 1  # 2 epochs of 4 minibatches, or one step per batch
        for _ in range(steps if ended else 0):
            reference.update(float(np.mean(ended[-4:])), 1.0)
        torch.testing.assert_close(lam, reference.value)
    assert ended, "no episode ended: the test would not see lambda move"
    expected = ["step", "loss"] * 8 if cadence == "update" else ["loss"] * 8 + ["step"]
    assert events == expected * 2


@pytest.mark.parametrize("cadence", ["update", "batch"])
def test_dsac_steps_lambda_before_each_iteration_or_once_per_batch(cadence):
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.modules import make_sac_models
    from hcrl_torchrl.objectives import LagrangianSACLoss
    from hcrl_torchrl.training import ActorRule, SACAgent, SACSettings

    torch.manual_seed(0)
    env = make_env("SafetyHopperVelocity-v1", seed=0)
    loss = LagrangianSACLoss(*make_sac_models(11, 3, num_cells=[8]), multiplier=_reference_multiplier("lag"),
                             cost_limit=1.0)
    agent = SACAgent(loss, ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=16),
                     SACSettings(frames_per_update=25, init_random_frames=0, schedule_frames=10**6),
                     ActorRule("lag", multiplier_lr=(0.01, 0.01), multiplier_cadence=cadence, cost_window=3))
    reference, ended, events = _reference_multiplier("lag"), [], []
    _record_order(agent, events)
    for _ in range(2):
        data = _rollout(env, agent.exploration_policy, 100)
        done = data["next", "done"].squeeze(-1)
        ended += data["next", "episode_cost"].squeeze(-1)[done].tolist()
        lam = agent.train_on_batch(data, 100)["lagrange"]
        for _ in range((4 if cadence == "update" else 1) if ended else 0):  # 100 frames / 25 per update
            reference.update(float(np.mean(ended[-3:])), 1.0)
        torch.testing.assert_close(lam, reference.value)
    assert ended
    expected = ["step", "loss"] * 4 if cadence == "update" else ["loss"] * 4 + ["step"]
    # (an actor turn's forward reads the critics' losses too: one "loss" per iteration)
    assert [e for e, _ in itertools.groupby(events)] == [e for e, _ in itertools.groupby(expected * 2)]
    assert agent.state_dict()["cadence"]["window"]["costs"].tolist()[-min(len(ended), 3):] == \
        pytest.approx(ended[-3:])


# --- configs ---------------------------------------------------------------------------------------------------
def _compose(name, overrides):
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        return compose(name, overrides=overrides)


def test_the_paper_preset_steps_per_update_and_the_omnisafe_preset_takes_omnisafes_settings():
    from hcrl_torchrl.training import ActorRule
    from hcrl_torchrl.training.agents import make_multiplier

    paper = _compose("dsac_hlag", ["constraint=lag"])
    assert (paper.multiplier_cadence, paper.cost_window, paper.cost_limit) == ("update", 10, 0.0)
    assert ActorRule.from_cfg(paper).multiplier_cadence == "update"
    ppo = _compose("ppo_hlag", ["constraint=lag", "preset=omnisafe"])
    assert (ppo.multiplier_cadence, ppo.cost_window, ppo.cost_limit) == ("batch", 100, 25.0)
    lam = make_multiplier(ppo)
    assert (lam.optimizer, lam.activation, lam.lr) == ("adam", "projection", 0.035) and float(lam.value) == pytest.approx(1e-3)
    assert ActorRule.from_cfg(ppo).normalize
    pid = make_multiplier(_compose("ppo_hlag", ["constraint=pid", "preset=omnisafe"]))
    assert (pid.kp, pid.ki, pid.kd, pid.ema_p, pid.ema_d, pid.d_delay) == (0.1, 0.01, 0.01, 0.95, 0.95, 10)
    sac = _compose("dsac_hlag", ["constraint=hlag", "preset=omnisafe"])
    assert (sac.multiplier_cadence, sac.cost_window, sac.constraint.lr, sac.constraint.optimizer) == \
        ("update", 10, 1e-5, "adam")
    assert _compose("ppo_hlag", ["constraint=none", "preset=omnisafe"]).constraint.name == "none"  # no multiplier


def test_resuming_a_run_of_an_earlier_version_needs_its_per_batch_cadence():
    from hcrl_torchrl.training.run import _config_changes

    new = _compose("ppo_hlag", ["constraint=lag"])
    old = OmegaConf.create(OmegaConf.to_container(new))
    del old["multiplier_cadence"], old["cost_window"]
    assert _config_changes(old, new) == ["multiplier_cadence: 'batch' -> 'update'"]
    assert _config_changes(old, _compose("ppo_hlag", ["constraint=lag", "multiplier_cadence=batch"])) == []
    with pytest.raises(ValueError, match="cost_window must be"):
        from hcrl_torchrl.training.config import check_config

        check_config(_compose("ppo_hlag", ["cost_window=-1"]), "ppo")


def test_the_inactive_step_variant_takes_the_lagrangian_direction_while_the_constraint_is_satisfied():
    """inactive_step='lagrangian': g_r + lambda g_c while J_c <= d, the harmonic step otherwise (and always with the
    paper's 'harmonic'); the agents tell the step from their cost window once per batch."""
    from hcrl_torchrl.backward import harmonic_backward

    torch.manual_seed(0)
    net, x = torch.nn.Linear(3, 1), torch.randn(16, 3)
    lam = torch.tensor(0.5)
    update = constraint_method("hlag").actor_update(torch.optim.SGD(net.parameters(), lr=0.1),
                                                    reward_keys=["loss_actor"], cost_key="actor_cost",
                                                    inactive_step="lagrangian")

    def step(active):
        net.zero_grad()
        update.set_constraint_active(active)
        stats = update.backward({"loss_actor": net(x).mean(), "actor_cost": (net(x) ** 2).mean(), "lagrange": lam})
        return net.weight.grad.clone(), float(stats["harmonic/inactive"])

    lagrangian = torch.autograd.grad(net(x).mean() + 0.5 * (net(x) ** 2).mean(), net.weight)[0]
    net.zero_grad()
    harmonic_backward(net(x).mean(), (net(x) ** 2).mean(), lam, [net.weight, net.bias], rho0=0.9, adaptive=False)
    harmonic = net.weight.grad.clone()
    grad, inactive = step(False)
    torch.testing.assert_close(grad, lagrangian)
    assert inactive == 1.0
    grad, inactive = step(True)
    torch.testing.assert_close(grad, harmonic)
    assert inactive == 0.0 and not torch.allclose(harmonic, lagrangian)
    with pytest.raises(ValueError, match="inactive_step must be one of \\('harmonic', 'lagrangian'\\), got 'off'"):
        constraint_method("hlag").actor_update(torch.optim.SGD(net.parameters(), lr=0.1), reward_keys=["loss_actor"],
                                               cost_key="actor_cost", inactive_step="off")

    class Loss:
        cost_limit = 25.0
    cadence = MultiplierCadence(Loss(), "update", 2)
    assert cadence.constraint_active()  # no J_c yet: the paper's step
    cadence.observe(batch([True, True], [10.0, 30.0]))
    assert not cadence.constraint_active()  # J_c = 20 <= 25
    cadence.observe(batch([True], [60.0]))
    assert cadence.constraint_active()  # J_c = 45
