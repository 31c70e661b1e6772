"""Constraint methods as strategy objects: the registry, its checks, and a new method added in one place."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from hcrl_torchrl.constraints import (CONSTRAINTS, DUAL_ASCENT_SCHEMA, HarmonicLagrangian, WeightedSum, constraint_method,
                                      lagrange_multiplier, register_constraint)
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
    """Each method's actor update takes the step of its rule: the gradient of r + lambda c (lag), of
    (r + lambda c) / (1 + lambda) (ipo), of r (none, rcpo), the harmonic gradient (hlag); cpo's is not a gradient."""
    from hcrl_torchrl.backward import harmonic_backward

    torch.manual_seed(0)
    net, x = torch.nn.Linear(3, 1), torch.randn(16, 3)

    def grad_of(update) -> torch.Tensor:
        net.zero_grad()
        out = {"loss_actor": net(x).mean(), "actor_cost": (net(x) ** 2).mean(), "lagrange": torch.tensor(0.5)}
        update.backward(out)
        return net.weight.grad.clone()

    def grad_of_loss(loss) -> torch.Tensor:
        return torch.autograd.grad(loss, net.weight)[0]

    reward, cost = lambda: net(x).mean(), lambda: (net(x) ** 2).mean()  # noqa: E731
    optimizer = torch.optim.SGD(net.parameters(), lr=0.1)
    update = lambda name: constraint_method(name).actor_update(optimizer, reward_keys=["loss_actor"],  # noqa: E731
                                                               cost_key="actor_cost", rho0=0.9)
    torch.testing.assert_close(grad_of(update("lag")), grad_of_loss(reward() + 0.5 * cost()))
    torch.testing.assert_close(grad_of(update("ipo")), grad_of_loss((reward() + 0.5 * cost()) / 1.5))
    for name in ("none", "rcpo"):
        torch.testing.assert_close(grad_of(update(name)), grad_of_loss(reward()))
    net.zero_grad()
    harmonic_backward(reward(), cost(), 0.5, [net.weight, net.bias], rho0=0.9, adaptive=False)
    torch.testing.assert_close(grad_of(update("hlag")), net.weight.grad.clone())
    with pytest.raises(TypeError, match="constraint=cpo moves the actor by its own step"):
        grad_of(update("cpo"))
    assert [constraint_method(n).uses_rho0 for n in ("none", "lag", "pid", "hlag", "rcpo", "ipo", "cpo")] == \
        [False, False, False, True, False, False, False]
    assert [constraint_method(n).display("dsac") for n in ("none", "lag", "pid", "hlag")] == \
        ["DSAC", "DSAC-Lag", "DSAC-PIDLag", "DSAC-HLag"]
    assert constraint_method("cpo").display("ppo") == "CPO"
    with pytest.raises(ValueError, match=r"constraint must be one of \('none', .*got 'lagrange'"):
        constraint_method("lagrange")
    with pytest.raises(ValueError, match="already registered"):
        register_constraint(CONSTRAINTS["lag"])
    with pytest.raises(TypeError, match="register_constraint takes a ConstraintMethod, got dict"):
        register_constraint({"name": "x"})


def test_the_deprecated_spec_names_still_build_the_same_methods():
    """0.1's ConstraintSpec(flags) and constraint_spec(name) still work, with a DeprecationWarning, and give the
    strategy the flags named."""
    from hcrl_torchrl.constraints import ConstraintSpec, PenalizedReward, TrustRegion, constraint_spec

    with pytest.warns(DeprecationWarning, match="constraint_spec is deprecated"):
        assert constraint_spec("hlag") is CONSTRAINTS["hlag"]
    with pytest.warns(DeprecationWarning, match="ConstraintSpec is deprecated"):
        kinds = [type(ConstraintSpec("x", "-X", lagrange_multiplier, None, **flags)) for flags in
                 ({"harmonic": True}, {"trust_region": True}, {"penalized_reward": True}, {})]
    assert kinds == [HarmonicLagrangian, TrustRegion, PenalizedReward, WeightedSum]
    with pytest.warns(DeprecationWarning, match="ConstraintMethod.harmonic is deprecated"):
        flags = {n: (CONSTRAINTS[n].harmonic, CONSTRAINTS[n].trust_region, CONSTRAINTS[n].penalized_reward,
                     CONSTRAINTS[n].lr_schedule, CONSTRAINTS[n].combine is None) for n in ("lag", "hlag", "rcpo", "cpo")}
    assert flags == {"lag": (False, False, False, True, False), "hlag": (True, False, False, True, True),
                     "rcpo": (False, False, True, True, False), "cpo": (False, True, False, False, True)}


def test_constraint_names_are_compared_nowhere_else():
    """No module outside constraints.py tests a method by its name (specs are read instead)."""
    names = "|".join(CONSTRAINTS)
    proc = subprocess.run(["git", "grep", "-nE", rf"""(==|!=| in \(|not in \()\s*\(?["']({names})["']""", "--",
                           "hcrl_torchrl", "sota-implementations"], capture_output=True, text=True, cwd=ROOT)
    hits = [line for line in proc.stdout.splitlines() if not line.startswith("hcrl_torchrl/constraints.py")
            and ("constraint" in line or "method" in line)]  # "none" is also a logger backend
    assert not hits, hits


def test_a_new_method_is_one_object_and_one_config(monkeypatch):
    """The docs' example (docs/architecture.md), with public names only: a Lagrangian whose actor weight is
    capped at 1. With the multiplier above the cap (lambda0 = 5), the agents' actor gradient is the gradient of
    reward + 1.0 x cost, not of reward + lambda x cost: the new rule is the one applied."""
    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.training import SACAgent, check_config, make_onpolicy_agent

    caplag = WeightedSum("caplag", "-CapLag", lagrange_multiplier, lambda r, c, lam: r + lam.clamp(max=1.0) * c,
                         schema=DUAL_ASCENT_SCHEMA, multiplier_rate=("lr", "lr_end"))
    monkeypatch.setitem(CONSTRAINTS, "caplag", caplag)
    env = make_env("SafetyHopperVelocity-v1", seed=0)
    for config_name, build in (("dsac_hlag", SACAgent.from_cfg), ("ppo_hlag", make_onpolicy_agent)):
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            cfg = compose(config_name, overrides=["constraint=lag", "constraint.lambda0=5.0", "agent.num_cells=[8]",
                                                   "device=cpu", "frames_per_batch=64", "total_frames=128"]
                          + (["init_random_frames=0", "frames_per_update=32", "replay_buffer.batch_size=16"]
                             if config_name == "dsac_hlag" else ["agent.minibatch_size=32", "agent.epochs=1"]))
        cfg.constraint.name = "caplag"
        check_config(cfg, config_name.split("_")[0])
        agent = build(cfg, env, "cpu")
        assert agent.method is caplag and float(agent.loss.multiplier.value) > 1.0
        with torch.no_grad():
            data = env.rollout(64, agent.policy, break_when_any_done=False)
        if config_name == "ppo_hlag":
            agent.loss.compute_advantages(data)
        out = agent.loss(data.reshape(-1) if config_name == "ppo_hlag" else data)
        actor = [p for p in agent.actor_optim.param_groups[0]["params"]]
        reward = sum(out[k] for k in agent.reward_keys)
        capped = torch.autograd.grad(reward + 1.0 * out[agent.loss.cost_objective_key], actor, retain_graph=True)
        plain = torch.autograd.grad(reward + out["lagrange"] * out[agent.loss.cost_objective_key], actor,
                                    retain_graph=True)
        for p in actor:
            p.grad = None
        agent.actor_update.backward(out)
        for p, g_cap, g_plain in zip(actor, capped, plain):
            torch.testing.assert_close(p.grad, g_cap)
        assert any(not torch.allclose(g_cap, g_plain) for g_cap, g_plain in zip(capped, plain))
        metrics = agent.train_on_batch(data, 64)  # and the agent trains with it
        assert torch.isfinite(torch.as_tensor(metrics["lagrange"]))


def test_an_unregistered_method_object_drives_a_typed_agent():
    """Components without our config: PPOAgent(loss, settings, ActorRule(<a ConstraintMethod object>)) takes the
    object's actor rule and its multiplier-rate schedule, with nothing registered."""
    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.modules import make_ppo_models
    from hcrl_torchrl.objectives import LagrangianPPOLoss
    from hcrl_torchrl.training import ActorRule, PPOAgent, PPOSettings

    method = WeightedSum("halfcost", "-Half", lagrange_multiplier, lambda r, c, lam: r + 0.5 * c,
                         schema=DUAL_ASCENT_SCHEMA, multiplier_rate=("lr", "lr_end"))
    assert "halfcost" not in CONSTRAINTS
    env = make_env("SafetyHopperVelocity-v1", seed=0)
    obs_dim, act_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    loss = LagrangianPPOLoss(*make_ppo_models(obs_dim, act_dim, num_cells=[8]),
                             multiplier=lagrange_multiplier({"lambda0": 0.1, "lr": 0.5, "activation": "softplus",
                                                             "max_value": 20.0}))
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    agent = PPOAgent(loss, PPOSettings(epochs=1, minibatch_size=32, schedule_frames=128),
                     ActorRule(method, multiplier_lr=(0.5, 0.1)))
    assert agent.method is method and agent.harmonic is None
    with torch.no_grad():
        data = env.rollout(64, agent.policy, break_when_any_done=False)
    agent.loss.compute_advantages(data)
    out = agent.loss(data)
    actor = agent.actor_optim.param_groups[0]["params"]
    reward = sum(out[k] for k in agent.reward_keys)
    expected = torch.autograd.grad(reward + 0.5 * out[agent.loss.cost_objective_key], actor, retain_graph=True)
    agent.actor_update.backward(out)
    for p, g in zip(actor, expected):
        torch.testing.assert_close(p.grad, g)
    agent.schedule(0.5)  # halfway: the rate 0.5 -> 0.1 is at 0.3
    assert agent.loss.multiplier.lr == pytest.approx(0.3)
