"""LagrangianSACLoss (DSAC-T and SAC critics) and LagrangianPPOLoss."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate
from torchrl.objectives.value import GAE

from hcrl_torchrl import (HarmonicGradientOptimizerWrapper, LagrangeMultiplier, LagrangianPPOLoss,
                          LagrangianSACLoss, PIDLagrangeMultiplier)
from hcrl_torchrl.modules import make_ppo_models, make_sac_models
from hcrl_torchrl.objectives import dsac_t_critic_surrogate

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

OBS, ACT = 3, 2


def transitions(n=16, seed=0, terminated_every=5):
    gen = torch.Generator().manual_seed(seed)
    terminated = torch.zeros(n, 1, dtype=torch.bool)
    terminated[::terminated_every] = True
    return TensorDict({
        "observation": torch.randn(n, OBS, generator=gen),
        "action": torch.rand(n, ACT, generator=gen) * 2 - 1,
        "action_log_prob": torch.randn(n, generator=gen) * 0.1 - 1.0,
        "next": {"observation": torch.randn(n, OBS, generator=gen), "reward": torch.randn(n, 1, generator=gen),
                 "cost": (torch.rand(n, 1, generator=gen) > 0.5).float(), "done": terminated.clone(),
                 "terminated": terminated},
    }, [n])


def sac_loss(critic="dsac-t", **kwargs):
    torch.manual_seed(0)
    actor, q, qc = make_sac_models(OBS, ACT, num_cells=(16, 16), distributional=critic == "dsac-t")
    return LagrangianSACLoss(actor, q, qc, multiplier=kwargs.pop("multiplier", LagrangeMultiplier(0.3)),
                             critic=critic, **kwargs)


# --- the DSAC-T critic gradient ---------------------------------------------------------------------------

def test_dsac_t_surrogate_gradient_is_the_adjusted_gradient():
    gen = torch.Generator().manual_seed(0)
    q = torch.randn(2, 32, generator=gen, requires_grad=True)
    std = (torch.rand(2, 32, generator=gen) + 0.2).requires_grad_(True)
    y_q, y_z = torch.randn(32, generator=gen), torch.randn(32, generator=gen) * 3
    sigma_bar = torch.tensor([[0.7], [1.3]])
    eps, c = 0.1, 3.0
    dq, dstd = torch.autograd.grad(dsac_t_critic_surrogate(q, std, y_q, y_z, sigma_bar, epsilon=eps,
                                                           clip_bound=c).sum(), (q, std))
    omega, b = sigma_bar**2 + eps, c * sigma_bar
    expected_dq = -omega * (y_q - q.detach()) / (std.detach() ** 2 + eps)
    diff = torch.clamp(y_z - q.detach(), min=-b, max=b)
    expected_dstd = -omega * (diff**2 - std.detach() ** 2) / (std.detach() ** 3 + eps)
    torch.testing.assert_close(dq, expected_dq)
    torch.testing.assert_close(dstd, expected_dstd)
    assert bool((diff.abs() < (y_z - q.detach()).abs()).any())  # the clip was exercised


def test_dsac_t_surrogate_reduces_to_gaussian_nll_without_adjustment():
    """omega = 1, eps -> 0, no clipping and y_q = y_z: the gradient of the Gaussian negative log-likelihood."""
    gen = torch.Generator().manual_seed(1)
    q = torch.randn(40, generator=gen, requires_grad=True)
    std = (torch.rand(40, generator=gen) + 0.5).requires_grad_(True)
    y = torch.randn(40, generator=gen)
    g_ours = torch.autograd.grad(dsac_t_critic_surrogate(q, std, y, y, torch.tensor(1.0), epsilon=1e-12,
                                                         clip_bound=1e12).sum(), (q, std))
    nll = -torch.distributions.Normal(q, std).log_prob(y).sum()
    g_nll = torch.autograd.grad(nll, (q, std))
    for a, b in zip(g_ours, g_nll):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_dsac_t_targets_and_critic_gradient_end_to_end():
    """Targets rebuilt by hand from the target networks (same RNG draws) give the loss's critic gradient."""
    loss = sac_loss("dsac-t", gamma=0.9)
    td = transitions()
    with torch.no_grad():  # a first call initialises sigma_bar; use the second
        loss.qvalue_loss(td.clone())
    sigma_bar_before = loss.sigma_bar.clone()
    torch.manual_seed(123)
    loss_q, _, _ = loss.qvalue_loss(td.clone())
    params = list(loss.qvalue_network_params.values(True, True))
    grads = torch.autograd.grad(loss_q, params)

    torch.manual_seed(123)
    nxt = td["next"]
    with torch.no_grad():
        with loss.target_actor_network_params.to_module(loss.actor_network):
            from torchrl.envs.utils import ExplorationType, set_exploration_type
            with set_exploration_type(ExplorationType.RANDOM):
                dist = loss.actor_network.get_dist(nxt.clone())
                a_next = dist.rsample()
                logp = dist.log_prob(a_next)

        def ensemble(params_td, obs, act, net):
            outs = []
            for i in range(2):
                with params_td[i].to_module(net):
                    m, s = net.module(obs, act)
                outs.append((m.squeeze(-1), s.squeeze(-1)))
            return torch.stack([o[0] for o in outs]), torch.stack([o[1] for o in outs])

        qn, sn = ensemble(loss.target_qvalue_network_params, nxt["observation"], a_next, loss.qvalue_network)
        alpha = loss.log_alpha.exp()
        z = torch.randn_like(qn).clamp(-3, 3)
        k = qn.argmin(0)
        z_next = (qn + z * sn).gather(0, k[None])[0]
        not_term = (~nxt["terminated"].squeeze(-1)).float()
        r = nxt["reward"].squeeze(-1)
        y_q = r + 0.9 * not_term * (qn.min(0).values - alpha * logp)
        y_z = r + 0.9 * not_term * (z_next - alpha * logp)
    q_cur, s_cur = [], []
    for i in range(2):
        with loss.qvalue_network_params[i].to_module(loss.qvalue_network):
            m, s = loss.qvalue_network.module(td["observation"], td["action"])
        q_cur.append(m.squeeze(-1))
        s_cur.append(s.squeeze(-1))
    q_cur, s_cur = torch.stack(q_cur), torch.stack(s_cur)
    sigma_bar = 0.995 * sigma_bar_before + 0.005 * s_cur.detach().mean(-1)
    torch.testing.assert_close(loss.sigma_bar, sigma_bar)
    omega, b = (sigma_bar**2 + 0.1)[:, None], 3 * sigma_bar[:, None]
    coef_q = (y_q - q_cur.detach()) / (s_cur.detach() ** 2 + 0.1)
    coef_s = (torch.clamp(y_z - q_cur.detach(), min=-b, max=b) ** 2 - s_cur.detach() ** 2) / (s_cur.detach() ** 3 + 0.1)
    manual = (omega * (-coef_q * q_cur - coef_s * s_cur)).sum(0).mean()
    manual_grads = torch.autograd.grad(manual, params)
    for g, m in zip(grads, manual_grads):
        torch.testing.assert_close(g, m, rtol=1e-4, atol=1e-6)


# --- loss structure -------------------------------------------------------------------------------------

@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
def test_sac_out_keys_shapes_and_lagrangian(critic):
    loss = sac_loss(critic)
    td = transitions()
    out = loss(td)
    assert set(loss.out_keys) <= set(out.keys())
    assert all(out[k].shape == () for k in out.keys())
    assert td["td_error"].shape == (16,)
    assert float(out["lagrange"]) == pytest.approx(0.3, rel=1e-5)
    assert float(out["discounted_cost_estimate"]) == pytest.approx(float(out["actor_cost"].detach()))
    expected = (out["loss_actor"] + out["lagrange"] * out["actor_cost"] + out["loss_qvalue"]
                + out["loss_qvalue_cost"] + out["loss_alpha"])
    torch.testing.assert_close(loss.lagrangian(out), expected)
    # TorchRL's convention: the loss_* entries sum to the plain Lagrangian (the penalty is lambda x actor_cost)
    torch.testing.assert_close(out["loss_actor_penalty"], out["lagrange"] * out["actor_cost"])
    torch.testing.assert_close(sum(out[k] for k in out.keys() if k.startswith("loss_")), expected)
    assert loss.harmonic_keys == {"reward_key": ["loss_actor"], "cost_key": "actor_cost"}


@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
def test_each_sac_loss_trains_only_its_own_parameters(critic):
    loss = sac_loss(critic)
    out = loss(transitions())
    groups = {
        "actor": list(loss.actor_network_params.values(True, True)),
        "q": list(loss.qvalue_network_params.values(True, True)),
        "qc": list(loss.cost_qvalue_network_params.values(True, True)),
        "alpha": [loss.log_alpha],
    }
    owner = {"loss_actor": "actor", "actor_cost": "actor", "loss_actor_penalty": "actor", "loss_qvalue": "q", "loss_qvalue_cost": "qc",
             "loss_alpha": "alpha"}
    for key, own in owner.items():
        for name, params in groups.items():
            grads = torch.autograd.grad(out[key], params, retain_graph=True, allow_unused=True)
            touched = any(g is not None and bool(g.abs().sum() > 0) for g in grads)
            assert touched == (name == own), (key, name)


def test_cost_ensemble_reduction():
    td = transitions()
    for reduction in ("max", "mean"):
        loss = sac_loss("sac", cost_reduction=reduction)
        torch.manual_seed(5)
        _, loss_cost, _ = loss.actor_loss(td.clone())
        torch.manual_seed(5)
        action, _ = loss._sample(td.clone(), loss.actor_network_params)
        values = []
        for i in range(2):
            with loss.cost_qvalue_network_params[i].to_module(loss.cost_qvalue_network):
                values.append(loss.cost_qvalue_network.module(td["observation"], action).squeeze(-1))
        values = torch.stack(values)
        reduced = values.max(0).values if reduction == "max" else values.mean(0)
        torch.testing.assert_close(loss_cost, reduced.mean())


@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
def test_soft_update_moves_reward_cost_and_policy_targets(critic):
    loss = sac_loss(critic)
    updater = SoftUpdate(loss, tau=0.5)
    names = ["target_qvalue_network_params", "target_cost_qvalue_network_params"]
    if critic == "dsac-t":
        names.append("target_actor_network_params")  # DSAC-T's target policy
    else:
        assert not loss.delay_actor  # SAC bootstraps with the current policy
    before = {n: getattr(loss, n).clone() for n in names}
    with torch.no_grad():
        for p in loss.parameters():
            p.add_(1.0)
    updater.step()
    for n in names:
        moved = getattr(loss, n)
        for (k, v), v0 in zip(moved.items(True, True), before[n].values(True, True)):
            assert not torch.allclose(v, v0), (n, k)


def test_set_keys_renames_the_cost_key():
    loss = sac_loss("sac")
    td = transitions()
    td["next", "safety_cost"] = td["next"].pop("cost")
    loss.set_keys(cost="safety_cost")
    assert ("next", "safety_cost") in loss.in_keys
    loss(td)
    with pytest.raises(KeyError, match=r"\('next', 'cost'\) is missing .*set_keys\(cost=...\)"):
        sac_loss("sac")(td)


def test_short_update_loop_decreases_the_critic_losses():
    """A tiny fixed MDP: every reward and cost critic loss falls while the policy trains alongside."""
    for critic in ("sac", "dsac-t"):
        loss = sac_loss(critic, gamma=0.5)
        updater = SoftUpdate(loss, tau=0.05)
        data = transitions(n=64, seed=3)
        data["next", "reward"] = data["observation"][:, :1] - data["action"][:, :1]  # learnable functions
        data["next", "cost"] = (data["observation"][:, 1:2] > 0).float()
        critic_params = [*loss.qvalue_network_params.values(True, True), *loss.cost_qvalue_network_params.values(True, True)]
        critic_opt = torch.optim.Adam(critic_params, lr=3e-3)
        actor_opt = torch.optim.Adam([*loss.actor_network_params.values(True, True), loss.log_alpha], lr=1e-3)

        first = None
        for step in range(300):
            batch = data.clone()
            out = loss(batch)
            if first is None:
                first = {k: float(out[k].detach()) for k in ("loss_qvalue", "loss_qvalue_cost")}
                first["td_error"] = float(batch["td_error"].mean())
            critic_opt.zero_grad()
            actor_opt.zero_grad()
            loss.lagrangian(out).backward()  # each loss_* reaches only its own parameters
            critic_opt.step()
            actor_opt.step()
            updater.step()
        batch = data.clone()
        last = loss(batch).detach()
        assert float(batch["td_error"].mean()) < 0.6 * first["td_error"]  # |Q - y| of the reward critics
        if critic == "sac":  # the DSAC-T surrogate's value is not a fit measure, the SAC TD losses are
            assert float(last["loss_qvalue"]) < 0.5 * first["loss_qvalue"]
            assert float(last["loss_qvalue_cost"]) < 0.5 * first["loss_qvalue_cost"]


def test_sac_with_the_harmonic_wrapper():
    loss = sac_loss("dsac-t", multiplier=PIDLagrangeMultiplier(0.5))
    actor_params = list(loss.actor_network_params.values(True, True))
    opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(actor_params, lr=1e-3))  # default keys = SAC's
    before = [p.detach().clone() for p in actor_params]
    out = loss(transitions())
    opt.step(out)
    assert all(not torch.equal(p, b) for p, b in zip(actor_params, before))
    assert 0.0 <= float(opt.last_stats["alpha"]) <= 1.0
    lam = float(loss.multiplier.value)
    assert float(loss.update_multiplier(torch.tensor(3.0))) > lam  # J_c = 3 > d = 0: lambda grows


def test_sac_bad_arguments():
    actor, q, qc = make_sac_models(OBS, ACT, num_cells=(8,))
    with pytest.raises(ValueError, match="cost_limit must be a finite number >= 0, got -1.0"):
        LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(), cost_limit=-1.0)
    with pytest.raises(ValueError, match=r"critic must be one of \('dsac-t', 'sac'\), got 'td3'"):
        LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(), critic="td3")
    with pytest.raises(ValueError, match="cost_reduction must be one of"):
        LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(), cost_reduction="min")
    with pytest.raises(TypeError, match="multiplier must be a LagrangeMultiplier"):
        LagrangianSACLoss(actor, q, qc, multiplier=0.1)
    with pytest.raises(ValueError, match="scalar multiplier"):
        LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(shape=(3,)))


# --- PPO --------------------------------------------------------------------------------------------------

def ppo_loss(**kwargs):
    torch.manual_seed(0)
    actor, critic, cost_critic = make_ppo_models(OBS, ACT, num_cells=(16,))
    loss = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.4), **kwargs)
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    return loss


def test_ppo_out_keys_and_lagrangian():
    loss = ppo_loss()
    out = loss(transitions())
    for key in ("loss_objective", "objective_cost", "loss_objective_penalty", "loss_critic", "loss_critic_cost", "loss_entropy",
                "lagrange", "discounted_cost_estimate", "clip_fraction", "kl_approx", "ESS", "entropy"):
        assert key in out.keys() and out[key].shape == (), key
    expected = (out["loss_objective"] + out["lagrange"] * out["objective_cost"] + out["loss_critic"]
                + out["loss_critic_cost"] + out["loss_entropy"])
    torch.testing.assert_close(loss.lagrangian(out), expected)
    torch.testing.assert_close(sum(out[k] for k in out.keys() if k.startswith("loss_")), expected)
    assert loss.harmonic_keys == {"reward_key": ["loss_objective", "loss_entropy"], "cost_key": "objective_cost"}


@pytest.mark.parametrize("norm", ["center", "none", "standardize"])
def test_ppo_cost_surrogate_matches_a_hand_computation(norm):
    loss = ppo_loss(normalize_cost_advantage=norm, clip_epsilon=0.1)
    td = transitions(n=24, seed=4)
    out = loss(td.clone())
    # cost advantage: TorchRL's GAE on the cost keys with the loss's cost critic
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=loss.cost_critic_network, differentiable=False)
    gae.set_keys(reward="cost", value="state_cost_value", advantage="cost_advantage", value_target="cost_value_target")
    ref = td.clone()
    gae(ref, params=loss.cost_critic_network_params.detach())
    adv = ref["cost_advantage"]
    if norm != "none":
        adv = adv - adv.mean()
    if norm == "standardize":
        adv = adv / adv.std()
    with loss.actor_network_params.to_module(loss.actor_network):
        dist = loss.actor_network.get_dist(td.clone())
    ratio = (dist.log_prob(td["action"]) - td["action_log_prob"]).exp().unsqueeze(-1)
    expected = torch.maximum(ratio * adv, ratio.clamp(0.9, 1.1) * adv).mean()
    torch.testing.assert_close(out["objective_cost"], expected, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(out["discounted_cost_estimate"], ref["cost_value_target"].mean())


def test_ppo_with_the_harmonic_wrapper_and_precomputed_advantages():
    loss = ppo_loss()
    td = loss.compute_advantages(transitions())
    td["cost_advantage"] = torch.randn(16, 1)
    td["cost_value_target"] = torch.randn(16, 1)
    actor_params = list(loss.actor_network_params.values(True, True))
    opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(actor_params, lr=1e-3), reward_key="loss_objective",
                                           cost_key="objective_cost")
    out = loss(td)
    before = [p.detach().clone() for p in actor_params]
    opt.step(out)
    assert any(not torch.equal(p, b) for p, b in zip(actor_params, before))


def test_ppo_bad_arguments():
    actor, critic, cost_critic = make_ppo_models(OBS, ACT, num_cells=(8,))
    with pytest.raises(ValueError, match="cost_limit must be a finite number >= 0, got -5"):
        LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(), cost_limit=-5)
    with pytest.raises(ValueError, match="normalize_cost_advantage must be one of"):
        LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(), normalize_cost_advantage="z")
    with pytest.raises(ValueError, match=r"cost_gamma must be a finite number in \[0, 1\], got 1.5"):
        LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(), cost_gamma=1.5)


def test_actor_loss_sees_in_place_critic_updates():
    """The cached frozen critic views used by the actor loss follow optimizer steps on the critics."""
    loss = sac_loss("sac")
    td = transitions()
    torch.manual_seed(1)
    before, _, _ = loss.actor_loss(td.clone())
    with torch.no_grad():
        for p in loss.qvalue_network_params.values(True, True):
            p.mul_(2.0)
    torch.manual_seed(1)
    after, _, _ = loss.actor_loss(td.clone())
    fresh = LagrangianSACLoss(loss.actor_network, loss.qvalue_network, loss.cost_qvalue_network,
                              multiplier=LagrangeMultiplier(0.3), critic="sac")
    fresh.load_state_dict(loss.state_dict())
    torch.manual_seed(1)
    expected, _, _ = fresh.actor_loss(td.clone())
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, expected)


@pytest.mark.parametrize("make", ["sac", "ppo"])
def test_tanh_normal_sampler_equals_the_actor_bit_for_bit(make):
    """The collector's fast exploration forward: the actor's outputs, bit for bit, from the same RNG state;
    in deterministic mode it is the actor."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from hcrl_torchrl.envs import make_env
    from hcrl_torchrl.modules import TanhNormalSampler, make_ppo_models, make_sac_models

    actor = (make_sac_models if make == "sac" else make_ppo_models)(11, 3, num_cells=[32, 32])[0]
    sampler = TanhNormalSampler(actor)
    td = make_env("SafetyHopperVelocity-v1", seed=0, num_envs=5).reset()
    td["observation"] = td["observation"] * 40.0  # large inputs: saturated tanh, the clamp matters
    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with torch.no_grad(), set_exploration_type(mode):
            torch.manual_seed(7)
            expected = actor(td.clone())
            torch.manual_seed(7)
            got = sampler(td.clone())
        assert set(got.keys()) == set(expected.keys())
        for key in expected.keys():
            assert torch.equal(got[key], expected[key]), (mode, key)
    assert sampler.actor is actor and not list(sampler.parameters()) == []  # shares the actor's parameters
    assert all(a is b for a, b in zip(sampler.net.parameters(), actor.module[0].module.parameters()))


def test_tanh_normal_sampler_prebound_forward_sees_hooks_and_new_parameters():
    """The sampler runs the actor's network as plain functions (prebound_forward), but never silently skips
    what calling the modules would do: a forward hook registered afterwards is called, and parameters
    loaded or replaced after construction are the ones used; a network with a layer it does not know is
    called as modules."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from hcrl_torchrl.modules import GaussianParams, TanhNormalSampler, make_ppo_models, prebound_forward

    actor = make_ppo_models(11, 3, num_cells=[16, 16], activation=torch.nn.Tanh)[0]
    sampler = TanhNormalSampler(actor)
    assert sampler._steps is not None and len(sampler._steps) == 6  # 3 linear, 2 tanh, the Gaussian head
    td = TensorDict(observation=torch.randn(4, 11), batch_size=[4])

    def draw(module):
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            torch.manual_seed(3)
            return module(td.clone())["action"]

    other = make_ppo_models(11, 3, num_cells=[16, 16], activation=torch.nn.Tanh)[0]
    actor.load_state_dict(other.state_dict())
    assert torch.equal(draw(sampler), draw(other))
    first = actor.module[0].module[0][0]
    first.weight = torch.nn.Parameter(first.weight.detach() * 2.0)  # a new tensor, not an in-place write
    assert torch.equal(draw(sampler), draw(actor)) and not torch.equal(draw(sampler), draw(other))
    seen = []
    handle = actor.module[0].module[0][2].register_forward_hook(lambda m, i, o: seen.append(o.shape))
    draw(sampler)
    assert seen == [torch.Size([4, 16])]
    handle.remove()
    draw(sampler)
    assert len(seen) == 1
    assert prebound_forward(torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Dropout(0.1))) is None
    assert prebound_forward(torch.nn.Sequential(GaussianParams(), torch.nn.Linear(4, 4))) is None


@pytest.mark.parametrize("deactivate_vmap", [None, True, False])
def test_sac_fast_paths_equal_torchrls_distribution_and_vmap(deactivate_vmap):
    """The SAC loss's own evaluation paths against TorchRL's: the actor's draw without distribution objects
    (tanh_normal_rsample, used for TanhNormal actors) against ``get_dist`` + ``rsample`` + ``log_prob``, and
    the critic ensembles through EnsembleLoop (deactivate_vmap None on CPU, or True) against vmap (False):
    the same losses and the same gradients of every parameter, from the same random draws."""
    import copy

    torch.manual_seed(0)
    actor, q, qc = make_sac_models(OBS, ACT, num_cells=(32, 32))
    loss = LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(0.3), deactivate_vmap=deactivate_vmap)
    reference = copy.deepcopy(loss)
    reference.deactivate_vmap = False
    reference._fast_actor = None  # TorchRL's distribution
    assert loss._fast_actor is not None and loss._use_loop(loss.qvalue_network_params) == (deactivate_vmap is not False)
    batch = transitions(64, seed=3)
    results = []
    for module in (loss, reference):
        torch.manual_seed(11)
        out = module(batch.clone())
        total = out["loss_actor"] + out["actor_cost"] + out["loss_qvalue"] + out["loss_qvalue_cost"] + out["loss_alpha"]
        params = [p for p in module.parameters() if p.requires_grad]
        results.append((out, torch.autograd.grad(total, params, allow_unused=True)))
    (got, got_grads), (want, want_grads) = results
    for key in ("loss_actor", "actor_cost", "loss_qvalue", "loss_qvalue_cost", "loss_alpha", "entropy"):
        torch.testing.assert_close(got[key], want[key], rtol=1e-4, atol=1e-5, msg=key)
    assert len(got_grads) == len(want_grads)
    for a, b in zip(got_grads, want_grads):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5)


def test_compiled_critic_loss_follows_copies_of_the_loss(monkeypatch):
    """compile_critic_loss keeps the unbound method compiled: the loss, its forward and a deep copy of it all
    call the compiled function with themselves (a compiled *bound* method would keep computing the copy's
    critic loss with the original's networks, silently)."""
    import copy

    calls = []

    def fake_compile(fn, **kwargs):
        assert fn is LagrangianSACLoss.qvalue_loss and kwargs == {"mode": "default"}

        def compiled(module, tensordict):
            calls.append(module)
            with monkeypatch.context() as m:  # the eager body, as the traced graph would compute it
                m.setattr(torch.compiler, "is_compiling", lambda: True)
                return fn(module, tensordict)

        return compiled

    monkeypatch.setattr(torch, "compile", fake_compile)
    loss = sac_loss()
    td = transitions()

    def seeded(module):
        torch.manual_seed(5)  # the targets sample next actions: the same draws for every call compared
        return module.qvalue_loss(td.clone())[0]

    eager = seeded(loss)
    assert loss.compile_critic_loss(mode="default") is loss
    copied = copy.deepcopy(loss)
    torch.testing.assert_close(seeded(loss), eager)
    loss(td.clone())
    assert calls == [loss, loss]
    torch.testing.assert_close(seeded(copied), eager)  # same weights, same value
    assert calls[-1] is copied
    with torch.no_grad():
        for p in copied.qvalue_network_params.values(True, True):
            p.add_(1.0)
    assert not torch.allclose(seeded(copied), eager)  # the copy's own (moved) networks, not the original's
    assert calls[-1] is copied


def test_a_network_no_optimizer_steps_is_reported_once_by_name():
    """The cost critic left out of the optimizers (as a converted TorchRL script can leave it): its parameters
    get gradients at every call and never change; the loss warns once, naming them, and not the stepped ones."""
    import warnings

    loss = sac_loss("sac")
    stepped = [p for name, p in loss.named_parameters() if not name.startswith("cost_qvalue")]
    optim = torch.optim.Adam(stepped, lr=1e-3, fused=True)  # (a fused step leaves version counters alone)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(4 * loss.unstepped_after + 8):  # (it looks every 4th call)
            optim.zero_grad()
            loss.lagrangian(loss(transitions())).backward()
            optim.step()
    messages = [str(w.message) for w in caught if "no optimizer steps them" in str(w.message)]
    assert len(messages) == 1 and "cost_qvalue_network_params" in messages[0]
    assert "'qvalue_network_params" not in messages[0] and "actor_network_params" not in messages[0]
