"""The losses' TorchRL contract: ClipPPOLoss's reward side exactly, SACLoss's conventions, and a clear error
for each silent trap of a user's own script (half-given advantages, missing critic outputs, wrong keywords)."""

import copy

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives import ClipPPOLoss, SoftUpdate
from torchrl.objectives.utils import ValueEstimators

from hcrl_torchrl import LagrangeMultiplier, LagrangianPPOLoss, LagrangianSACLoss, finished_episode_cost
from hcrl_torchrl.modules import make_ppo_models, make_sac_models

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")
OBS, ACT = 5, 2


def transitions(n=32, seed=0, done_every=None):
    g = torch.Generator().manual_seed(seed)
    done = torch.zeros(n, 1, dtype=torch.bool)
    if done_every:
        done[done_every - 1::done_every] = True
    return TensorDict({
        "observation": torch.randn(n, OBS, generator=g), "action": torch.rand(n, ACT, generator=g) * 1.8 - 0.9,
        "action_log_prob": torch.randn(n, generator=g) - 2.0,
        "next": {"observation": torch.randn(n, OBS, generator=g), "reward": torch.randn(n, 1, generator=g),
                 "cost": (torch.rand(n, 1, generator=g) > 0.6).float(), "done": done, "terminated": done.clone(),
                 "episode_cost": torch.arange(n, dtype=torch.float32).reshape(n, 1)}}, [n])


# --- PPO ----------------------------------------------------------------------------------------------------

def ppo_pair(seed=0, **kwargs):
    """LagrangianPPOLoss and a ClipPPOLoss with the same options over copies of the same networks."""
    torch.manual_seed(seed)
    actor, critic, cost_critic = make_ppo_models(OBS, ACT, num_cells=(16,))
    ours = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.3), **kwargs)
    ref = ClipPPOLoss(copy.deepcopy(actor), copy.deepcopy(critic), **kwargs)
    for loss in (ours, ref):
        loss.make_value_estimator(gamma=0.97, lmbda=0.9)
    return ours, ref


@pytest.mark.parametrize("kwargs", [
    {"entropy_coeff": 0.01, "normalize_advantage": True},
    {"entropy_coeff": 0.1, "clip_value": 0.5, "clip_epsilon": 0.1, "critic_coeff": 0.7},
    {"clip_epsilon": (0.1, 0.3), "loss_critic_type": "l2"},
])
@pytest.mark.parametrize("precomputed", [True, False])
@pytest.mark.parametrize("functional", [True, False])
def test_ppo_reward_side_is_clip_ppo_loss_exactly(kwargs, precomputed, functional):
    ours, ref = ppo_pair(functional=functional, **kwargs)
    data = transitions(seed=1, done_every=8)
    if precomputed:
        data = ours.compute_advantages(data)
    torch.manual_seed(5)  # TanhNormal's entropy is a Monte-Carlo estimate: the same draws for both
    out = ours(data.clone())
    torch.manual_seed(5)
    expected = ref(data.clone())
    for key in expected.keys():
        assert torch.equal(out[key], expected[key]), key
    grads = torch.autograd.grad(out["loss_objective"], ours.network_parameters("actor_network"))
    ref_params = ref.actor_network_params.values(True, True) if functional else ref.actor_network.parameters()
    ref_grads = torch.autograd.grad(expected["loss_objective"], list(ref_params))
    assert len(grads) == len(ref_grads) > 0 and all(torch.equal(a, b) for a, b in zip(grads, ref_grads))


def test_ppo_functional_false_is_the_same_loss_and_state_dicts_load_across():
    """functional=False (the modules themselves, as DDP needs) gives the functional loss's outputs and every
    network's gradients; a state dict of either setting loads into the other."""
    kwargs = {"entropy_coeff": 0.01, "clip_value": 0.5}
    func, _ = ppo_pair(functional=True, **kwargs)
    plain, _ = ppo_pair(seed=1, functional=False, **kwargs)  # other initial weights: the load must set them
    assert not torch.equal(plain.network_parameters("actor_network")[0], func.network_parameters("actor_network")[0])
    plain.load_state_dict(func.state_dict())
    data = transitions(seed=6, done_every=8)
    outs, grads = [], []
    for loss in (func, plain):
        torch.manual_seed(7)
        out = loss(loss.compute_advantages(data.clone()))
        total = out["loss_objective"] + out["loss_entropy"] + out["loss_critic"] + out["loss_critic_cost"] \
            + out["objective_cost"]
        params = [p for name in loss._NETWORKS for p in loss.network_parameters(name)]
        outs.append(out)
        grads.append(torch.autograd.grad(total, params))
    for key in outs[0].keys():
        torch.testing.assert_close(outs[1][key], outs[0][key], msg=key)  # equal up to float32 rounding
    assert len(grads[0]) == len(grads[1]) > 0
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b)
    back, _ = ppo_pair(seed=2, functional=True, **kwargs)
    back.load_state_dict(plain.state_dict())
    for a, b in zip(back.network_parameters("cost_critic_network"), func.network_parameters("cost_critic_network")):
        assert torch.equal(a, b)


def test_ppo_compute_advantages_writes_both_on_the_whole_batch():
    ours, ref = ppo_pair()
    data = ours.compute_advantages(transitions(seed=2, done_every=8))
    for key in ("advantage", "value_target", "state_value", "cost_advantage", "cost_value_target",
                "state_cost_value"):
        assert key in data.keys() and data[key].shape == (32, 1), key
    ref_data = transitions(seed=2, done_every=8)
    ref.value_estimator(ref_data)
    torch.testing.assert_close(data["advantage"], ref_data["advantage"])
    assert not data["cost_advantage"].requires_grad


@pytest.mark.parametrize("given", ["advantage", "cost_advantage"])
def test_ppo_half_given_advantages_raise(given):
    """A reward advantage from the whole batch next to a cost advantage the loss would compute on a shuffled
    minibatch is the silent error this refuses."""
    ours, _ = ppo_pair()
    data = ours.compute_advantages(transitions(seed=3)).exclude(
        "cost_advantage" if given == "advantage" else "advantage")
    with pytest.raises(KeyError, match=rf"holds '{given}' but not .*compute_advantages\(data\)"):
        ours(data[torch.randperm(32)[:16]])


def test_ppo_unsupported_options_are_named():
    actor, critic, cost_critic = make_ppo_models(OBS, ACT, num_cells=(8,))
    with pytest.raises(ValueError, match="delay_actor=True"):
        LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(), delay_actor=True)
    with pytest.raises(ValueError, match="both a reward critic and a cost critic"):
        LagrangianPPOLoss(actor, critic, None, multiplier=LagrangeMultiplier())


# --- SAC ----------------------------------------------------------------------------------------------------

def sac(**kwargs):
    torch.manual_seed(0)
    actor, q, qc = make_sac_models(OBS, ACT, num_cells=(16,), distributional=kwargs.pop("distributional", True))
    return LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(0.2), **kwargs)


def test_sac_make_value_estimator_sets_both_discounts():
    batch = transitions(seed=4)
    by_ctor = sac(gamma=0.5, cost_gamma=0.8)
    by_estimator = sac().make_value_estimator(gamma=0.5, cost_gamma=0.8)
    torch.manual_seed(1)
    a = by_ctor(batch.clone())
    torch.manual_seed(1)
    b = by_estimator(batch.clone())
    for key in ("loss_qvalue", "loss_qvalue_cost"):
        assert torch.equal(a[key], b[key]), key
    loss = sac().make_value_estimator(ValueEstimators.TD0, gamma=0.9)
    assert loss.gamma == loss.cost_gamma == 0.9  # the cost discount follows gamma unless given
    with pytest.raises(ValueError, match="one-step TD targets"):
        sac().make_value_estimator(ValueEstimators.GAE, gamma=0.9)
    with pytest.raises(ValueError, match="gamma must be a finite number in"):
        sac().make_value_estimator(gamma=1.5)


def test_sac_takes_sac_loss_keywords():
    loss = sac(delay_qvalue=False, delay_actor=False, num_qvalue_nets=3, alpha_init=0.5, min_alpha=0.6,
               max_alpha=2.0, target_entropy=-1.0, deactivate_vmap=True, reduction="mean", loss_function="l2")
    out = loss(transitions(seed=5))
    assert out["loss_qvalue"].shape == ()
    assert float(out["alpha"]) == pytest.approx(0.6)  # alpha_init 0.5 clamped to min_alpha
    # without delayed critics the targets are the online critics themselves (as in SACLoss)
    online, target = loss.qvalue_network_params, loss.target_qvalue_network_params
    with torch.no_grad():  # an optimizer step on the critics moves the "targets" too (a copy would not)
        for p in online.values(True, True):
            p.add_(1.0)
    assert all(torch.equal(a, b) for a, b in zip(online.values(True, True), target.values(True, True)))
    with pytest.raises(TypeError, match="separate_losses"):
        sac(separate_losses=True)
    with pytest.raises(TypeError, match=r"unexpected keyword arguments \['qvalue_lr'\]"):
        sac(qvalue_lr=1e-3)


@pytest.mark.parametrize("critic", ["sac", "dsac-t"])
def test_sac_cost_critic_count_is_its_own(critic):
    """num_cost_qvalue_nets: one cost critic beside twin reward critics (OmniSafe's SAC-Lag layout). The cost
    ensemble and its targets have that many nets; with one net its reduction (max or mean) is the net itself,
    so both reductions give the same losses; the cost critic's target is r_c + gamma (1 - terminated) Q_c'."""
    batch = transitions(seed=7)
    losses = {}
    for reduction in ("max", "mean"):
        loss = sac(critic=critic, distributional=critic == "dsac-t", num_cost_qvalue_nets=1,
                   cost_reduction=reduction)
        assert loss.qvalue_network_params.batch_size == (2,)
        assert loss.cost_qvalue_network_params.batch_size == loss.target_cost_qvalue_network_params.batch_size == (1,)
        torch.manual_seed(1)
        losses[reduction] = loss(batch.clone())
    for key in ("loss_qvalue", "loss_qvalue_cost", "loss_actor", "actor_cost"):
        assert torch.equal(losses["max"][key], losses["mean"][key]), key
    if critic == "sac":  # the TD loss against an independently computed target
        nxt = batch["next"]
        with torch.no_grad():
            torch.manual_seed(1)  # the same next-action draw as the loss's (its first random draw)
            next_action, _ = loss._sample(nxt.copy(), loss.actor_network_params)
        with loss.target_cost_qvalue_network_params[0].to_module(loss.cost_qvalue_network):
            qc_next = loss.cost_qvalue_network(TensorDict({"observation": nxt["observation"], "action": next_action},
                                                          batch.batch_size))["state_action_cost_value"].squeeze(-1)
        with loss.cost_qvalue_network_params[0].to_module(loss.cost_qvalue_network):
            qc = loss.cost_qvalue_network(batch.select("observation", "action").clone())["state_action_cost_value"]
        target = nxt["cost"].squeeze(-1) + 0.99 * (~nxt["terminated"].squeeze(-1)).float() * qc_next
        assert torch.allclose(losses["mean"]["loss_qvalue_cost"], ((qc.squeeze(-1) - target) ** 2).mean(), rtol=1e-5)
    with pytest.raises(ValueError, match="num_cost_qvalue_nets must be"):
        sac(num_cost_qvalue_nets=0)


def test_sac_action_spec_sets_the_target_entropy():
    from torchrl.data import Bounded

    loss = sac(action_spec=Bounded(-1.0, 1.0, shape=(ACT,)))
    assert float(loss.target_entropy) == -ACT


def test_sac_set_vmap_randomness():
    loss = sac()
    loss.set_vmap_randomness("different")
    assert loss.vmap_randomness == "different"
    out = loss(transitions(seed=6))
    assert torch.isfinite(out["loss_qvalue"])
    params = loss.qvalue_network_params
    assert loss._use_loop(params)  # CPU: the member-by-member loop, whose draws differ per member
    loss.set_vmap_randomness("same")  # the loop cannot share draws: vmap evaluates the ensemble
    assert not loss._use_loop(params) and torch.isfinite(loss(transitions(seed=6))["loss_qvalue"])


def test_sac_dsac_t_critic_from_torchrl_parts():
    """The documented recipe: MLP -> NormalParamExtractor writes the mean and std DSAC-T needs."""
    torch.manual_seed(0)
    actor, _, _ = make_sac_models(OBS, ACT, num_cells=(16,))

    def gaussian_critic(prefix):
        return TensorDictSequential(
            TensorDictModule(MLP(in_features=OBS + ACT, out_features=2, num_cells=[16]),
                             in_keys=["observation", "action"], out_keys=[f"{prefix}param"]),
            TensorDictModule(NormalParamExtractor(), in_keys=[f"{prefix}param"],
                             out_keys=[f"state_action_{prefix}value", f"state_action_{prefix}value_std"]))

    loss = LagrangianSACLoss(actor, gaussian_critic(""), gaussian_critic("cost_"), multiplier=LagrangeMultiplier())
    SoftUpdate(loss, tau=0.1)
    out = loss(transitions(seed=7))
    assert all(torch.isfinite(out[k]) for k in ("loss_qvalue", "loss_qvalue_cost", "loss_actor"))


def test_sac_critic_without_std_is_named():
    torch.manual_seed(0)
    actor, _, _ = make_sac_models(OBS, ACT, num_cells=(16,))
    plain = ValueOperator(MLP(in_features=OBS + ACT, out_features=1, num_cells=[16]), in_keys=["observation", "action"])
    loss = LagrangianSACLoss(actor, plain, copy.deepcopy(plain), multiplier=LagrangeMultiplier())
    with pytest.raises(KeyError, match=r"qvalue_network did not write 'state_action_value_std'.*NormalParamExtractor"):
        loss(transitions(seed=8))


def test_sac_missing_cost_names_the_key_and_its_writer():
    data = transitions(seed=9).exclude(("next", "cost"))
    with pytest.raises(KeyError, match=r"\('next', 'cost'\) is missing .*set_keys\(cost=...\)"):
        sac()(data)


# --- the multiplier's input ----------------------------------------------------------------------------------

def test_finished_episode_cost_is_the_mean_over_ended_episodes():
    data = transitions(n=12, done_every=4)  # episodes end at steps 3, 7, 11 with running costs 3, 7, 11
    assert float(finished_episode_cost(data)) == pytest.approx(7.0)
    assert finished_episode_cost(transitions(n=12)) is None  # no episode ended: no J_c, no update
    with pytest.raises(KeyError, match="RewardSum"):
        finished_episode_cost(data.exclude(("next", "episode_cost")))


def test_update_multiplier_moves_lambda_by_the_violation():
    loss = sac(cost_limit=5.0)
    lam = float(loss.multiplier.value)
    assert float(loss.update_multiplier(torch.tensor(2.0))) < lam  # J_c below d: lambda shrinks


def test_sac_critic_step_before_the_harmonic_backward_says_which_order_to_use():
    """docs/objectives.md's old order: the critic stepped between loss(batch) and the actor's backward."""
    from hcrl_torchrl import HarmonicGradientOptimizerWrapper

    loss = sac()
    harmonic = HarmonicGradientOptimizerWrapper(torch.optim.Adam(loss.actor_network_params.values(True, True)))
    critic_optim = torch.optim.Adam(loss.qvalue_network_params.values(True, True), lr=1e-3)
    out = loss(transitions(seed=10))
    out["loss_qvalue"].backward()
    critic_optim.step()
    with pytest.raises(RuntimeError, match=r"before stepping any optimizer: loss_td = loss\(batch\)"):
        harmonic.backward(out)


@pytest.mark.parametrize("functional", [True, False])
def test_ppo_one_actor_forward_serves_both_surrogates(functional):
    ours, _ = ppo_pair(entropy_coeff=0.01, functional=functional)
    data = ours.compute_advantages(transitions(seed=11))
    calls = []
    handle = ours.actor_network.module[0].register_forward_hook(lambda *a: calls.append(1))
    out = ours(data)
    handle.remove()
    assert len(calls) == 1 and torch.isfinite(out["objective_cost"])
    log_probs = []
    dist_class = ours.actor_network.module[-1].distribution_class
    original, own = dist_class.log_prob, "log_prob" in vars(dist_class)
    dist_class.log_prob = lambda self, value: log_probs.append(1) or original(self, value)
    try:
        ours(data)
    finally:  # the class as it was: an inherited log_prob is not left set on it
        if own:
            dist_class.log_prob = original
        else:
            del dist_class.log_prob
    assert len(log_probs) == 1  # and one log-probability of the actions: ClipPPOLoss's ratio is the cost one's
    assert "get_dist" not in vars(ours.actor_network)  # the shared forward leaves the actor as it was


def test_sac_eval_mode_forward_leaves_dsac_t_statistics_alone():
    loss = sac()
    loss(transitions(seed=12))  # training mode: sigma-bar starts from the first batch
    before = (loss.sigma_bar.clone(), loss.cost_sigma_bar.clone())
    loss.eval()
    out = loss(transitions(seed=13))
    assert torch.equal(loss.sigma_bar, before[0]) and torch.equal(loss.cost_sigma_bar, before[1])
    assert torch.isfinite(out["loss_qvalue"])
    loss.train()
    loss(transitions(seed=13))
    assert not torch.equal(loss.sigma_bar, before[0])
