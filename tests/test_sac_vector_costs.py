"""K cost objectives through ``LagrangianSACLoss`` (issue 40 item 3): with a multiplier of shape (K,) and one cost
critic of K outputs, each cost column is the one-cost loss built with a one-output copy of that critic (targets,
critic loss, DSAC-T sigma_bar, actor_cost and its actor gradient), and the penalty is sum_k lambda_k actor_cost[k]."""

import copy

import pytest
import torch
from tensordict import TensorDict

from hcrl_torchrl import HarmonicGradientOptimizerWrapper
from hcrl_torchrl.modules import make_sac_models
from hcrl_torchrl.multipliers import LagrangeMultiplier
from hcrl_torchrl.objectives import LagrangianSACLoss

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

T, OBS, ACT, K = 24, 5, 2, 2
LAM = torch.tensor([0.4, 1.5])
SETTINGS = dict(tau_b=0.5, clip_z=1.0, num_cost_qvalue_nets=2)  # a visible sigma_bar move, a clip that acts


def batch(seed=0, columns=K):
    gen = torch.Generator().manual_seed(seed)
    terminated = torch.zeros(T, 1, dtype=torch.bool)
    terminated[[5, 17]] = True
    return TensorDict({"observation": torch.randn(T, OBS, generator=gen),
                       "action": torch.rand(T, ACT, generator=gen) * 1.8 - 0.9,
                       "next": {"observation": torch.randn(T, OBS, generator=gen),
                                "reward": torch.randn(T, 1, generator=gen),
                                "cost": torch.rand(T, columns, generator=gen) * 2.0,
                                "done": terminated.clone(), "terminated": terminated}}, [T])


def column_rows(critic, k):
    """The rows of the cost critic's last layer that make column k: its mean (and its std for dsac-t)."""
    return [k, K + k] if critic == "dsac-t" else [k]


def one_cost_critic(cost_critic, critic, k):
    """A copy of the K-output cost critic that outputs column k only."""
    single = copy.deepcopy(cost_critic)
    mlp = single.module.mlp if critic == "dsac-t" else single.module
    last = mlp[-1]
    head = torch.nn.Linear(last.in_features, len(column_rows(critic, k)))
    with torch.no_grad():
        head.weight.copy_(last.weight[column_rows(critic, k)])
        head.bias.copy_(last.bias[column_rows(critic, k)])
    mlp[-1] = head
    return single


@torch.no_grad()
def copy_params(dst, src, rows=None):
    """``src``'s ensemble parameters into ``dst``'s; where the shapes differ (the last layer), the rows ``rows``."""
    for key, value in src.items(True, True):
        target = dst.get(key)
        target.copy_(value if value.shape == target.shape else value[:, rows])


def vector_and_singles(critic):
    """The K = 2 loss and, for each column k, the one-cost loss of column k with the same parameters."""
    torch.manual_seed(0)
    actor, q, qc = make_sac_models(OBS, ACT, num_cells=[16], distributional=critic == "dsac-t", num_costs=K)
    multiplier = LagrangeMultiplier(0.1, shape=(K,))
    multiplier.raw.data.copy_(LAM.expm1().log())  # softplus^-1
    vector = LagrangianSACLoss(actor, q, qc, multiplier=multiplier, critic=critic, cost_limit=[1.0, 2.0], **SETTINGS)
    singles = []
    for k in range(K):
        single = LagrangianSACLoss(actor, q, one_cost_critic(qc, critic, k), multiplier=LagrangeMultiplier(float(LAM[k])),
                                   critic=critic, **SETTINGS)
        for name in ("qvalue_network_params", "target_qvalue_network_params"):
            copy_params(getattr(single, name), getattr(vector, name))
        for name in ("cost_qvalue_network_params", "target_cost_qvalue_network_params"):
            copy_params(getattr(single, name), getattr(vector, name), column_rows(critic, k))
        if vector.delay_actor:
            copy_params(single.target_actor_network_params, vector.target_actor_network_params)
        singles.append(single)
    return vector, singles


def column(data, k):
    single = data.clone()
    single["next", "cost"] = data["next", "cost"][:, k:k + 1]
    return single


@pytest.fixture
def fixed_noise(monkeypatch):
    """DSAC-T's sampled-return noise as a fixed function of the critic's mean: column k of the K-column draw is
    then the one-cost loss's draw, and no generator state is consumed (the actor's draws stay aligned)."""
    monkeypatch.setattr(torch, "randn_like", lambda x, **kwargs: torch.sin(7.0 * x) * 1.5)


@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
def test_each_cost_column_is_the_one_cost_loss_of_that_column(critic, fixed_noise):
    vector, singles = vector_and_singles(critic)
    assert vector.num_costs == K and vector.cost_limit == (1.0, 2.0)
    data = batch()
    nxt = data["next"]
    reward, not_terminal = nxt["reward"].squeeze(-1), (~nxt["terminated"].squeeze(-1)).float()
    torch.manual_seed(1)
    (vy_q, vy_z), (vyc_q, vyc_z) = vector._targets(nxt.copy(), reward, nxt["cost"], not_terminal)
    assert vyc_q.shape == (T, K)
    for k, single in enumerate(singles):  # the targets (mean and sampled return) per column
        torch.manual_seed(1)
        (y_q, y_z), (yc_q, yc_z) = single._targets(nxt.copy(), reward, nxt["cost"][:, k], not_terminal)
        torch.testing.assert_close(vy_q, y_q)
        torch.testing.assert_close(vyc_q[:, k], yc_q)
        if critic == "dsac-t":
            torch.testing.assert_close(vy_z, y_z)
            torch.testing.assert_close(vyc_z[:, k], yc_z)
        else:
            assert vyc_z is None and yc_z is None

    torch.manual_seed(2)
    out = vector(data.clone())
    for key in ("actor_cost", "lagrange", "discounted_cost_estimate"):
        assert out[key].shape == (K,), key
    assert out["loss_qvalue_cost"].shape == out["loss_actor_penalty"].shape == ()
    torch.testing.assert_close(out["lagrange"], LAM)
    torch.testing.assert_close(out["discounted_cost_estimate"], out["actor_cost"].detach())
    torch.testing.assert_close(out["loss_actor_penalty"], (out["lagrange"] * out["actor_cost"]).sum())

    actor_params = list(vector.actor_network_params.values(True, True))
    cost_keys = list(vector.cost_qvalue_network_params.keys(True, True))
    cost_params = [vector.cost_qvalue_network_params.get(key) for key in cost_keys]
    g_cost = dict(zip(cost_keys, torch.autograd.grad(out["loss_qvalue_cost"], cost_params, retain_graph=True)))
    trunk_sum = {key: 0.0 for key in cost_keys}
    loss_qc_sum = 0.0
    for k, single in enumerate(singles):
        torch.manual_seed(2)
        sout = single(column(data, k))
        for key in ("loss_actor", "loss_qvalue", "loss_alpha", "entropy"):  # the reward side is unchanged
            torch.testing.assert_close(out[key], sout[key])
        torch.testing.assert_close(out["actor_cost"][k], sout["actor_cost"])
        torch.testing.assert_close(out["lagrange"][k], sout["lagrange"])
        g_vector = torch.autograd.grad(out["actor_cost"][k], actor_params, retain_graph=True)
        g_single = torch.autograd.grad(sout["actor_cost"], list(single.actor_network_params.values(True, True)),
                                       retain_graph=True)
        for a, b in zip(g_vector, g_single):
            torch.testing.assert_close(a, b)
        # the critic loss of column k: the gradient of the summed loss on column k's rows of the last layer is
        # the one-cost loss's, and the shared layers get the sum of the columns' gradients
        loss_qc_sum = loss_qc_sum + sout["loss_qvalue_cost"]
        single_params = [single.cost_qvalue_network_params.get(key) for key in cost_keys]
        g_one = dict(zip(cost_keys, torch.autograd.grad(sout["loss_qvalue_cost"], single_params)))
        for key in cost_keys:
            if g_one[key].shape == g_cost[key].shape:
                trunk_sum[key] = trunk_sum[key] + g_one[key]
            else:
                torch.testing.assert_close(g_cost[key][:, column_rows(critic, k)], g_one[key])
        if critic == "dsac-t":
            torch.testing.assert_close(vector.cost_sigma_bar[:, k], single.cost_sigma_bar)
    torch.testing.assert_close(out["loss_qvalue_cost"], loss_qc_sum)  # the columns' losses, summed
    for key in cost_keys:
        if not isinstance(trunk_sum[key], float):
            torch.testing.assert_close(g_cost[key], trunk_sum[key])
    total = vector.lagrangian(out)
    torch.testing.assert_close(total, sum(out[key] for key in out.keys() if key.startswith("loss_")))


def test_dsac_t_cost_sigma_bar_is_a_moving_average_per_net_and_per_column(fixed_noise):
    vector, singles = vector_and_singles("dsac-t")
    assert vector.cost_sigma_bar.shape == (2, K) and bool(vector.cost_sigma_bar.isnan().all())
    assert vector.sigma_bar.shape == (2,)

    def batch_mean_std(data):  # each cost net's batch-mean std per column at the replayed (s, a): (nets, K)
        with torch.no_grad():
            _, std = vector._critic_outputs("cost", vector.cost_qvalue_network_params, data, data["action"])
        assert std.shape == (2, T, K)
        return std.mean(1)

    first, second = batch(0), batch(1)
    vector(first.clone())
    expected = batch_mean_std(first)  # the first batch sets it
    torch.testing.assert_close(vector.cost_sigma_bar, expected)
    vector.eval()
    vector(second.clone())  # an eval-mode forward reads it and leaves it
    torch.testing.assert_close(vector.cost_sigma_bar, expected)
    vector.train()
    vector(second.clone())
    expected = (1 - SETTINGS["tau_b"]) * expected + SETTINGS["tau_b"] * batch_mean_std(second)
    torch.testing.assert_close(vector.cost_sigma_bar, expected)
    for k, single in enumerate(singles):  # the one-cost loss of each column moves its own the same way
        single(column(first, k))
        single(column(second, k))
        torch.testing.assert_close(single.cost_sigma_bar, expected[:, k])


def test_bad_vector_cost_shapes_are_named():
    torch.manual_seed(0)
    actor, q, qc = make_sac_models(OBS, ACT, num_cells=[8], num_costs=K)
    loss = LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(shape=(K,)))
    with pytest.raises(ValueError, match=r"\('next', 'cost'\) has shape \(24, 3\): 3 cost column\(s\), but the "
                                         r"multiplier has shape \(2,\)"):
        loss(batch(columns=3))
    three = LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(shape=(3,)))
    with pytest.raises(ValueError, match=r"cost_qvalue_network wrote 'state_action_cost_value' of shape \(2, 24, 2\) "
                                         r"\(ensemble first\): 3 columns expected"):
        three(batch(columns=3))
    for critic in ("dsac-t", "sac"):  # a one-cost critic with a vector multiplier: refused when built
        one = make_sac_models(OBS, ACT, num_cells=[8], distributional=critic == "dsac-t")
        with pytest.raises(ValueError, match=r"needs a scalar multiplier \(one cost objective\) with a one-cost "
                                             r"cost_qvalue_network, got shape \(2,\).*num_costs=2"):
            LagrangianSACLoss(*one, multiplier=LagrangeMultiplier(shape=(K,)), critic=critic)
    with pytest.raises(ValueError, match=r"cost_limit must be one number or 2 \(one per cost\)"):
        LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(shape=(K,)), cost_limit=[1.0, 2.0, 3.0])


def test_the_harmonic_wrapper_takes_the_k_cost_sac_loss_with_its_default_keys():
    vector, _ = vector_and_singles("dsac-t")
    params = list(vector.actor_network_params.values(True, True))
    opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(params, lr=1e-3), **vector.harmonic_keys)
    before = [p.detach().clone() for p in params]
    opt.step(vector(batch()))
    assert any(not torch.equal(p, b) for p, b in zip(params, before))
    assert opt.last_stats["weights"].shape == (K + 1,) and opt.last_stats["dot_c"].shape == (K,)
    lam = vector.multiplier.value.clone()
    after = vector.update_multiplier(torch.tensor([3.0, 0.0]))  # J_c against d = (1, 2): lambda_1 up, lambda_2 down
    assert after[0] > lam[0] and after[1] < lam[1]
