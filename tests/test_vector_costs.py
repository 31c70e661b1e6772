"""K cost objectives through the losses and multipliers (issue 40): each of the K costs of a vector-cost loss is
the one-cost loss of that cost, and the penalty is sum_k lambda_k x objective k."""

import copy

import pytest
import torch
from tensordict import TensorDict

from hcrl_torchrl.multipliers import LagrangeMultiplier, PIDLagrangeMultiplier
from hcrl_torchrl.objectives import LagrangianPPOLoss, LagrangianSACLoss
from hcrl_torchrl.modules import make_ppo_models, make_sac_models

T, OBS, ACT, K = 32, 5, 2, 2


def rollout(seed=0):
    gen = torch.Generator().manual_seed(seed)
    done = torch.zeros(T, 1, dtype=torch.bool)
    done[[9, 20]] = True
    return TensorDict({"observation": torch.randn(T, OBS, generator=gen),
                       "action": torch.rand(T, ACT, generator=gen) * 1.8 - 0.9,
                       "action_log_prob": torch.randn(T, generator=gen) - 2.0,
                       "next": {"observation": torch.randn(T, OBS, generator=gen),
                                "reward": torch.randn(T, 1, generator=gen),
                                "cost": (torch.rand(T, K, generator=gen) < 0.3).float(),
                                "done": done, "terminated": done.clone()}}, [T])


def one_cost_critic(critic, k):
    """A copy of ``critic`` (K outputs) that outputs its k-th value only."""
    single = copy.deepcopy(critic)
    last = single.module[-1]
    head = torch.nn.Linear(last.in_features, 1)
    with torch.no_grad():
        head.weight.copy_(last.weight[k:k + 1])
        head.bias.copy_(last.bias[k:k + 1])
    single.module[-1] = head
    return single


def test_a_ppo_loss_with_two_costs_is_the_one_cost_loss_of_each():
    torch.manual_seed(0)
    actor, critic, cost_critic = make_ppo_models(OBS, ACT, num_cells=[16], num_costs=K)
    lam = torch.tensor([0.3, 2.0])
    kwargs = dict(clip_epsilon=0.2, entropy_bonus=False, normalize_advantage=False, functional=False)
    vector = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.1, shape=(K,)),
                               cost_limit=[1.0, 2.0], **kwargs)
    vector.multiplier.raw.copy_(lam.expm1().log())  # softplus^-1
    singles = [LagrangianPPOLoss(actor, critic, one_cost_critic(cost_critic, k), multiplier=LagrangeMultiplier(float(lam[k])),
                                 **kwargs) for k in range(K)]
    data = rollout()
    for loss in (vector, *singles):
        loss.make_value_estimator(gamma=0.9, lmbda=0.8)
    vdata = vector.compute_advantages(data.clone())
    assert vdata["cost_advantage"].shape == (T, K)
    out = vector(vdata)
    assert out["objective_cost"].shape == (K,) and out["lagrange"].shape == (K,)
    torch.testing.assert_close(out["lagrange"], lam)
    params = list(actor.parameters())
    for k, single in enumerate(singles):
        sdata = data.clone()
        sdata["next", "cost"] = data["next", "cost"][:, k:k + 1]
        sdata = single.compute_advantages(sdata)
        torch.testing.assert_close(vdata["cost_advantage"][:, k:k + 1], sdata["cost_advantage"])  # GAE per column
        sout = single(sdata)
        torch.testing.assert_close(out["objective_cost"][k], sout["objective_cost"])
        g_vector = torch.autograd.grad(out["objective_cost"][k], params, retain_graph=True)
        g_single = torch.autograd.grad(sout["objective_cost"], params)
        for a, b in zip(g_vector, g_single):
            torch.testing.assert_close(a, b)
    torch.testing.assert_close(out["loss_objective_penalty"], (lam * out["objective_cost"]).sum())
    assert vector.cost_limit == (1.0, 2.0)


def test_vector_multipliers_step_each_cost_against_its_own_limit():
    lam = LagrangeMultiplier(1.0, lr=0.1, activation="projection", shape=(K,))
    torch.testing.assert_close(lam.update(torch.tensor([3.0, 1.0]), (1.0, 2.0)), torch.tensor([1.2, 0.9]))
    pid = PIDLagrangeMultiplier(0.0, kp=1.0, ki=0.0, kd=0.0, shape=(K,))
    torch.testing.assert_close(pid.update(torch.tensor([3.0, 1.0]), (1.0, 2.0)), torch.tensor([2.0, 0.0]))
    with pytest.raises(ValueError, match=r"cost_limit\[1\] must be"):
        lam.update(torch.tensor([3.0, 1.0]), (1.0, -2.0))


def test_bad_vector_cost_settings_are_named():
    actor, critic, cost_critic = make_ppo_models(OBS, ACT, num_cells=[8], num_costs=K)
    with pytest.raises(ValueError, match=r"cost_limit must be one number or 2 \(one per cost\), got \[1.0, 2.0, 3.0\]"):
        LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(shape=(K,)), cost_limit=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"LagrangianPPOLoss needs a scalar multiplier or one of shape \(K,\)"):
        LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(shape=(2, 2)))
    sac = make_sac_models(OBS, ACT, num_cells=[8])
    with pytest.raises(ValueError, match=r"LagrangianSACLoss needs a scalar multiplier \(one cost objective\)"):
        LagrangianSACLoss(*sac, multiplier=LagrangeMultiplier(shape=(K,)))


def test_the_energy_cost_transform_adds_a_column_with_its_own_episode_totals():
    from hcrl_torchrl.envs import ActionEnergyCost, make_env
    from hcrl_torchrl.objectives.common import finished_episode_cost, finished_episode_costs

    env = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=2).append_transform(ActionEnergyCost(scale=0.5))
    assert env.reward_spec["cost"].shape == (2, 2) and env.observation_spec["episode_cost"].shape == (2, 2)
    data = env.rollout(80, break_when_any_done=False)
    cost, total, done = data["next", "cost"], data["next", "episode_cost"], data["next", "done"].squeeze(-1)
    torch.testing.assert_close(cost[..., 1], 0.5 * data["action"].pow(2).sum(-1))
    ended = []
    for e in range(2):  # the running totals against a plain sum, restarted after each episode's end
        running = torch.zeros(2)
        for t in range(80):
            running = running + cost[e, t]
            torch.testing.assert_close(total[e, t], running, rtol=1e-5, atol=1e-4)
            if done[e, t]:
                ended.append((t, e, running.clone()))
                running = torch.zeros(2)
    assert ended, "no episode ended: the reset of the new column is not seen"
    data.names = [None, "time"]
    expected = torch.stack([c for _, _, c in sorted(ended, key=lambda x: (x[0], x[1]))])
    torch.testing.assert_close(finished_episode_costs(data), expected, rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(finished_episode_cost(data), expected.mean(0), rtol=1e-5, atol=1e-4)


def _cfg(*overrides):
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    with initialize_config_dir(str(Path(__file__).resolve().parents[1] / "conf"), version_base="1.3"):
        return compose("ppo_hlag", overrides=["preset=quick", "transform=[action_energy_cost]", "device=cpu",
                                              "agent.num_cells=[8]", *overrides])


def test_ppo_lag_with_two_constraints_steps_both_multipliers_and_other_methods_refuse_them():
    from hcrl_torchrl.training import PPOAgent
    from hcrl_torchrl.training.agents import num_costs
    from hcrl_torchrl.training.components import make_training_env

    cfg = _cfg("constraint=lag", "cost_limit=[0.5,1000]", "agent.epochs=1", "agent.minibatch_size=100")
    env = make_training_env(cfg, 0, "cpu")
    agent = PPOAgent.from_cfg(cfg, env, "cpu")
    assert agent.loss.num_costs == 2 and agent.loss.cost_limit == (0.5, 1000.0)
    before = agent.loss.multiplier.value.clone()
    with torch.no_grad():
        data = env.rollout(400, agent.policy, break_when_any_done=False)
    metrics = agent.train_on_batch(data, 400)
    after = metrics["lagrange"]
    assert after.shape == (2,)
    assert after[1] < before[1]  # the energy of an episode is far below 1,000: its lambda falls
    assert agent.cadence.window.value.shape == (2,)
    assert num_costs(cfg, env, "dsac") == 2  # DSAC takes them too (tests/test_sac_vector_costs.py)
    with pytest.raises(ValueError, match=r"the env has 2 cost components .*ppo with constraint=rcpo takes one"):
        num_costs(_cfg("constraint=rcpo"), env, "ppo")
    with pytest.raises(ValueError, match=r"cost_limit\[1\] must be"):
        from hcrl_torchrl.training.config import check_config

        check_config(_cfg("constraint=lag", "cost_limit=[1,-2]"), "ppo")
