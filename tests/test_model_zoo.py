"""Models built the way users build them (TorchRL's reference scripts, TorchRL's config system, ours, and
variations), run through the losses, the harmonic wrapper and the collection sampler. For each model every
shortcut either runs with outputs and gradients equal to the public path it replaces (the same object built
inside ``hcrl_torchrl.fastpath.declining()``, same seed), or declines and runs the public path; none raises."""

from __future__ import annotations

import contextlib
import copy

import pytest
import torch
from hydra.utils import instantiate
from tensordict import TensorDict
from tensordict.nn import InteractionType, NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, TanhNormal, TruncatedNormal, ValueOperator
from torchrl.trainers.algorithms.configs.modules import MLPConfig, TanhNormalModelConfig

from hcrl_torchrl import HarmonicGradientOptimizerWrapper, LagrangeMultiplier, LagrangianPPOLoss, LagrangianSACLoss
from hcrl_torchrl.fastpath import declining
from hcrl_torchrl.modules import TanhNormalSampler, make_ppo_models, make_sac_models

USES_TORCHRL_CONFIGS = True  # TorchRL's ConfigStore entries (tests/conftest.py)

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

OBS, ACT = 5, 3


def action_spec(low=-1.0, high=1.0):
    return Bounded(torch.full((ACT,), low), torch.full((ACT,), high), (ACT,))


# --- actors ------------------------------------------------------------------------------------------------

def script_actor(low=-1.0, high=1.0, *, tanh_loc=False, dtype=torch.float32, return_log_prob=False,
                 distribution=TanhNormal):
    """As TorchRL's sota-implementations/sac/utils.py builds it: MLP + NormalParamExtractor (biased softplus),
    bounds from the action spec (tensors), a spec on the actor, RANDOM default interaction."""
    spec = action_spec(low, high)
    net = nn.Sequential(MLP(num_cells=[16, 16], out_features=2 * ACT, activation_class=nn.ReLU),
                        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4))
    kwargs = {"low": spec.space.low, "high": spec.space.high, "tanh_loc": tanh_loc} if distribution is TanhNormal \
        else {"low": spec.space.low, "high": spec.space.high} if distribution is TruncatedNormal else {}
    actor = ProbabilisticActor(TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
                               spec=spec, in_keys=["loc", "scale"], distribution_class=distribution,
                               distribution_kwargs=kwargs, default_interaction_type=InteractionType.RANDOM,
                               return_log_prob=return_log_prob)
    actor(TensorDict(observation=torch.zeros(1, OBS), batch_size=[1]))  # the scripts initialise the lazy layers
    return actor.to(dtype)


def config_actor(low=None, high=None, return_log_prob=True):
    """As TorchRL's config system builds it: the ``tanh_normal`` model over an ``mlp`` network."""
    cfg = TanhNormalModelConfig(network=MLPConfig(in_features=OBS, out_features=2 * ACT, num_cells=[16, 16]),
                                in_keys=["observation"], low=low, high=high, return_log_prob=return_log_prob)
    return instantiate(cfg)


def ours():
    return make_sac_models(OBS, ACT, num_cells=(16, 16))[0]


def with_extra_module():
    """An observation normaliser before the network: the actor's first module is a TensorDictSequential."""
    actor = script_actor()
    params = actor.module[0]
    scaled = TensorDictSequential(TensorDictModule(lambda x: x / 2, in_keys=["observation"], out_keys=["obs_scaled"]),
                                  TensorDictModule(params.module, in_keys=["obs_scaled"], out_keys=["loc", "scale"]))
    return ProbabilisticActor(scaled, in_keys=["loc", "scale"], distribution_class=TanhNormal,
                              distribution_kwargs=dict(actor.module[1].distribution_kwargs), return_log_prob=True)


ACTORS = {
    "torchrl_script_tensor_bounds": lambda: script_actor(),
    "torchrl_script_log_prob": lambda: script_actor(return_log_prob=True),
    "torchrl_config_tanh_normal": lambda: config_actor(),
    "torchrl_config_tensor_bounds": lambda: config_actor(low=[-1.0] * ACT, high=[1.0] * ACT),
    "bounds_other_than_unit": lambda: script_actor(-2.0, 0.5, return_log_prob=True),
    "tanh_loc": lambda: script_actor(tanh_loc=True, return_log_prob=True),
    "float64": lambda: script_actor(dtype=torch.float64, return_log_prob=True),
    "extra_module": with_extra_module,
    "ours": ours,
}
# which shortcut recognises which actor: the draw of the losses, and the sampler (which also needs the log-prob)
FAST_DRAW = {"torchrl_script_tensor_bounds", "torchrl_script_log_prob", "torchrl_config_tanh_normal",
             "torchrl_config_tensor_bounds", "float64", "ours"}
FAST_SAMPLER = FAST_DRAW - {"torchrl_script_tensor_bounds"}


# --- critics -----------------------------------------------------------------------------------------------

def script_critic(prefix="", distributional=False, dtype=torch.float32):
    """TorchRL-style critics: a ValueOperator over an MLP (action first, as TorchRL's SAC script), or for DSAC-T
    an MLP with out_features=2 then NormalParamExtractor writing (mean, std)."""
    mean_key = f"state_action_{prefix}value"
    if not distributional:
        return ValueOperator(MLP(in_features=OBS + ACT, out_features=1, num_cells=[16]),
                             in_keys=["action", "observation"], out_keys=[mean_key]).to(dtype)
    return TensorDictSequential(
        TensorDictModule(MLP(in_features=OBS + ACT, out_features=2, num_cells=[16]),
                         in_keys=["observation", "action"], out_keys=["param"]),
        TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=[mean_key, f"{mean_key}_std"]),
    ).to(dtype)


def transitions(n=12, dtype=torch.float32, seed=0):
    gen = torch.Generator().manual_seed(seed)
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[::4] = True
    return TensorDict({
        "observation": torch.randn(n, OBS, generator=gen, dtype=dtype),
        "action": (torch.rand(n, ACT, generator=gen, dtype=dtype) * 1.6 - 0.8),
        "action_log_prob": torch.randn(n, generator=gen, dtype=dtype) * 0.1 - 1.0,
        "next": {"observation": torch.randn(n, OBS, generator=gen, dtype=dtype),
                 "reward": torch.randn(n, 1, generator=gen, dtype=dtype),
                 "cost": (torch.rand(n, 1, generator=gen) > 0.5).to(dtype), "done": done.clone(), "terminated": done},
    }, [n])


def assert_same(got, want, exact: bool, what):
    if exact:
        assert torch.equal(got, want), what
    else:
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6, msg=what)


def sac_update(loss, batch, seed):
    """The loss, a harmonic actor step's gradients and the critics' gradients."""
    torch.manual_seed(seed)
    out = loss(batch.clone())
    actor_params = list(loss.actor_network_params.values(True, True))
    wrapper = HarmonicGradientOptimizerWrapper(torch.optim.SGD(actor_params, lr=0.1), **loss.harmonic_keys)
    (out["loss_qvalue"] + out["loss_qvalue_cost"] + out["loss_alpha"]).backward()
    wrapper.backward(out)
    grads = [p.grad for p in loss.parameters() if p.requires_grad]
    return out, grads


@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
@pytest.mark.parametrize("name", sorted(ACTORS))
def test_sac_loss_shortcuts_equal_the_public_path_or_decline(name, critic):
    dtype = torch.float64 if name == "float64" else torch.float32
    torch.manual_seed(0)
    actor = ACTORS[name]()
    q, qc = (script_critic(p, critic == "dsac-t", dtype) for p in ("", "cost_"))
    results, losses = [], []
    for decline in (False, True):
        models = copy.deepcopy((actor, q, qc))
        torch.manual_seed(1)  # the ensemble's extra members are initialised from the RNG
        kwargs = dict(multiplier=LagrangeMultiplier(0.4), critic=critic, deactivate_vmap=False)
        if decline:
            with declining():
                loss = LagrangianSACLoss(*models, **kwargs)
        else:
            loss = LagrangianSACLoss(*models, **kwargs)
        losses.append(loss)
        results.append(sac_update(loss, transitions(dtype=dtype), seed=5))
    fast, public = losses
    assert bool(fast.actor_fast_path) == (name in FAST_DRAW), fast.actor_fast_path
    assert not public.actor_fast_path and "declining()" in public.actor_fast_path.reason
    (out, grads), (ref_out, ref_grads) = results
    assert sorted(out.keys()) == sorted(ref_out.keys())
    for key in out.keys():  # the same kernels on the same values: bit for bit
        assert_same(out[key], ref_out[key], True, key)
    # the gradients flow through other backward formulas (our arithmetic's against the distribution's
    # transforms): equal up to float rounding
    assert len(grads) == len(ref_grads)
    for i, (a, b) in enumerate(zip(grads, ref_grads)):
        assert (a is None) == (b is None), i
        if a is not None:
            assert_same(a, b, False, i)


@pytest.mark.parametrize("name", sorted(ACTORS))
def test_sampler_equals_the_actor_or_declines(name):
    torch.manual_seed(1)
    actor = ACTORS[name]()
    sampler = TanhNormalSampler(actor)
    assert bool(sampler.fast_path) == (name in FAST_SAMPLER), sampler.fast_path
    dtype = torch.float64 if name == "float64" else torch.float32
    obs = TensorDict(observation=torch.randn(4, OBS, dtype=dtype), batch_size=[4])
    outs = []
    for module in (sampler, actor):
        torch.manual_seed(9)
        with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
            outs.append(module(obs.clone()))
    got, want = outs
    assert sorted(got.keys()) == sorted(want.keys())
    for key in want.keys():
        assert torch.equal(got[key], want[key]), key


def test_a_submodule_swapped_after_construction_is_seen():
    """The shortcuts decide at construction; a structure changed afterwards makes them decide again: a
    swapped-in layer is used, and a distribution the shortcut does not know sends them to the public path."""
    torch.manual_seed(2)
    actor = script_actor(return_log_prob=True)
    sampler = TanhNormalSampler(actor)
    loss = LagrangianSACLoss(actor, script_critic(), script_critic("cost_"), multiplier=LagrangeMultiplier(0.4),
                             critic="sac", deactivate_vmap=False)
    assert sampler.fast_path and loss.actor_fast_path
    mlp = actor.module[0].module[0]
    mlp[0] = nn.Linear(OBS, 16)  # a new first layer, in the sampler's actor and (the same module) the loss's
    obs = TensorDict(observation=torch.randn(4, OBS), batch_size=[4])
    outs = []
    for module in (sampler, actor):
        torch.manual_seed(3)
        with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
            outs.append(module(obs.clone()))
    assert torch.equal(outs[0]["action"], outs[1]["action"])
    actor.module[1].distribution_class = IndependentNormal
    actor.module[1].distribution_kwargs = {}
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        sampler(obs.clone())
    assert not sampler.fast_path and "IndependentNormal" in sampler.fast_path.reason
    loss(transitions())
    assert not loss.actor_fast_path


def test_a_changed_upstream_tanh_normal_makes_the_draw_decline(monkeypatch):
    from hcrl_torchrl import modules

    monkeypatch.setattr(modules.TANH_NORMAL_PIN, "digests", frozenset({"not-this-one"}))
    modules.TANH_NORMAL_PIN.reset()
    try:
        sampler = TanhNormalSampler(ours())
        assert not sampler.fast_path and "not the code this shortcut mirrors" in sampler.fast_path.reason
    finally:
        monkeypatch.undo()
        modules.TANH_NORMAL_PIN.reset()
    assert TanhNormalSampler(ours()).fast_path


# --- PPO ---------------------------------------------------------------------------------------------------

PPO_ACTORS = {
    "tanh_normal_tensor_bounds": lambda: script_actor(return_log_prob=True),
    "independent_normal": lambda: script_actor(distribution=IndependentNormal, return_log_prob=True),
    "truncated_normal": lambda: script_actor(distribution=TruncatedNormal, return_log_prob=True),
    "ours": lambda: make_ppo_models(OBS, ACT, num_cells=(16,))[0],
}


@pytest.mark.parametrize("name", sorted(PPO_ACTORS))
def test_ppo_loss_shared_forward_equals_the_public_path(name):
    torch.manual_seed(4)
    actor = PPO_ACTORS[name]()
    critic = ValueOperator(MLP(in_features=OBS, out_features=1, num_cells=[16]), in_keys=["observation"])
    cost_critic = ValueOperator(MLP(in_features=OBS, out_features=1, num_cells=[16]), in_keys=["observation"],
                                out_keys=["state_cost_value"])
    batch = transitions(16)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        batch.update(actor(batch.select("observation")).select("action", "action_log_prob"))
    results, losses = [], []
    for decline in (False, True):
        models = copy.deepcopy((actor, critic, cost_critic))
        torch.manual_seed(1)
        with declining() if decline else contextlib.nullcontext():
            loss = LagrangianPPOLoss(*models, multiplier=LagrangeMultiplier(0.4), entropy_coeff=0.01)
        loss.make_value_estimator(gamma=0.99, lmbda=0.95)
        losses.append(loss)
        torch.manual_seed(6)
        out = loss(loss.compute_advantages(batch.clone()))
        params = [p for n in loss._NETWORKS for p in loss.network_parameters(n)]
        results.append((out, torch.autograd.grad(loss.lagrangian(out), params, allow_unused=True)))
    assert losses[0].policy_sharing and not losses[1].policy_sharing
    (out, grads), (ref_out, ref_grads) = results
    for key in ref_out.keys():
        assert_same(out[key], ref_out[key], True, key)
    for a, b in zip(grads, ref_grads):  # one shared log-probability node against two: rounding apart
        assert (a is None) == (b is None)
        if a is not None:
            assert_same(a, b, False, "grad")


def test_ppo_policy_sharing_is_scoped_and_reentrant():
    """The shared (dist, log-prob) answers only calls on the tensors it was computed for, inside its block;
    nested blocks answer their own tensordicts; a clone (new tensors) is computed afresh; after the block
    nothing is shared."""
    torch.manual_seed(4)
    actor, critic, cost_critic = make_ppo_models(OBS, ACT, num_cells=(16,))
    loss = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.4))
    a, b = transitions(8, seed=1), transitions(8, seed=2)
    fresh = {name: loss._get_cur_log_prob(td)[0] for name, td in (("a", a), ("b", b))}
    marker_a, marker_b = torch.full((8,), -1.0), torch.full((8,), -2.0)
    with loss.sharing_policy(a, None, marker_a):
        assert loss._get_cur_log_prob(a.copy())[0] is marker_a  # a shallow copy holds the same tensors
        with loss.sharing_policy(b, None, marker_b):
            assert loss._get_cur_log_prob(b)[0] is marker_b and loss._get_cur_log_prob(a)[0] is marker_a
        assert torch.equal(loss._get_cur_log_prob(b)[0], fresh["b"])  # b's block has ended
        assert torch.equal(loss._get_cur_log_prob(a.clone())[0], fresh["a"])  # new tensors: computed
    assert torch.equal(loss._get_cur_log_prob(a)[0], fresh["a"]) and not loss._shared_policies


def test_a_changed_upstream_clip_ppo_loss_makes_the_sharing_decline(monkeypatch):
    from hcrl_torchrl.objectives import ppo

    monkeypatch.setattr(ppo.CLIP_PPO_PIN, "digests", frozenset({"not-this-one"}))
    ppo.CLIP_PPO_PIN.reset()
    try:
        loss = LagrangianPPOLoss(*make_ppo_models(OBS, ACT, num_cells=(16,)), multiplier=LagrangeMultiplier(0.4))
        assert not loss.policy_sharing and "not the code this shortcut mirrors" in loss.policy_sharing.reason
    finally:
        monkeypatch.undo()
        ppo.CLIP_PPO_PIN.reset()


def test_pins_see_a_patched_method_but_not_an_inherited_one_set_again(monkeypatch):
    """A method replaced on TanhNormal changes the pinned digest; the base class's own function set on the class
    again (what a patch-and-restore leaves behind) does not."""
    from torch.distributions import TransformedDistribution

    from hcrl_torchrl import modules

    pin = modules.TANH_NORMAL_PIN
    before = pin.digest()
    monkeypatch.setattr(TanhNormal, "log_prob", TransformedDistribution.log_prob, raising=False)
    assert pin.digest() == before

    def log_prob(self, value):
        return TransformedDistribution.log_prob(self, value)

    monkeypatch.setattr(TanhNormal, "log_prob", log_prob, raising=False)
    assert pin.digest() != before
