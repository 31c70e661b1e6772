"""The losses and the harmonic wrapper in a TorchRL user's own script.

Each pipeline is written against TorchRL's public API only (no hcrl_torchrl.training), in the structure of
TorchRL's reference scripts (pytorch/rl sota-implementations/sac/sac.py and ppo/ppo_mujoco.py): models from
TorchRL parts, a Collector, a replay buffer or a GAE pass over the whole batch, one ``loss_td``, every loss
backward (the actor through ``harmonic.backward(loss_td)``), one ``optimizer.step()`` of
``group_optimizers(...)``, ``SoftUpdate``; a few hundred frames of SafetyHopperVelocity-v1.
"""

import copy

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SoftUpdate, group_optimizers

from hcrl_torchrl import (HarmonicGradientOptimizerWrapper, LagrangeMultiplier, LagrangianPPOLoss,
                          LagrangianSACLoss, adaptive_rho, finished_episode_cost, harmonic_gradient)
from hcrl_torchrl.envs import make_env

pytestmark = [pytest.mark.filterwarnings("ignore::UserWarning"), pytest.mark.filterwarnings("ignore::FutureWarning")]
ENV = "SafetyHopperVelocity-v1"  # obs 11, action 3
OBS, ACT = 11, 3


def tanh_normal_actor(cells=(32, 32)):
    net = nn.Sequential(MLP(in_features=OBS, out_features=2 * ACT, num_cells=list(cells)), NormalParamExtractor())
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(module, in_keys=["loc", "scale"], out_keys=["action"], distribution_class=TanhNormal,
                              distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True)


def q_critic(prefix: str, distributional: bool, cells=(32, 32)):
    """A TorchRL Q critic; for DSAC-T a Gaussian one: MLP -> NormalParamExtractor -> (mean, std)."""
    mean_key = f"state_action_{prefix}value"
    if not distributional:
        return ValueOperator(MLP(in_features=OBS + ACT, out_features=1, num_cells=list(cells)),
                             in_keys=["observation", "action"], out_keys=[mean_key])
    return TensorDictSequential(
        TensorDictModule(MLP(in_features=OBS + ACT, out_features=2, num_cells=list(cells)),
                         in_keys=["observation", "action"], out_keys=[f"{prefix}q_param"]),
        TensorDictModule(NormalParamExtractor(), in_keys=[f"{prefix}q_param"], out_keys=[mean_key, f"{mean_key}_std"]),
    )


def sac_setup(critic: str, seed: int = 0):
    torch.manual_seed(seed)
    actor = tanh_normal_actor()
    loss_module = LagrangianSACLoss(actor, q_critic("", critic == "dsac-t"), q_critic("cost_", critic == "dsac-t"),
                                    multiplier=LagrangeMultiplier(0.1, lr=1e-2), critic=critic, delay_qvalue=True)
    loss_module.make_value_estimator(gamma=0.99)
    target_net_updater = SoftUpdate(loss_module, tau=0.05)
    actor_optim = torch.optim.Adam(loss_module.actor_network_params.values(True, True), lr=1e-3)
    critic_optim = torch.optim.Adam([*loss_module.qvalue_network_params.values(True, True),
                                     *loss_module.cost_qvalue_network_params.values(True, True)], lr=3e-3)
    alpha_optim = torch.optim.Adam([loss_module.log_alpha], lr=3e-3)
    harmonic = HarmonicGradientOptimizerWrapper(actor_optim, rho0=0.9)  # default keys: the SAC loss's
    return actor, loss_module, target_net_updater, harmonic, actor_optim, critic_optim, alpha_optim


@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
def test_sac_script_structure(critic):
    """TorchRL's sac.py with the constrained loss: one grouped optimizer, the actor through harmonic.backward."""
    actor, loss_module, target_net_updater, harmonic, actor_optim, critic_optim, alpha_optim = sac_setup(critic)
    optimizer = group_optimizers(harmonic.optimizer, critic_optim, alpha_optim)

    def update(sampled_tensordict):
        loss_td = loss_module(sampled_tensordict)
        (loss_td["loss_qvalue"] + loss_td["loss_qvalue_cost"] + loss_td["loss_alpha"]).backward()
        harmonic.backward(loss_td)  # g_r, g_c -> h, added to the actor's .grad
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        target_net_updater.step()
        return loss_td.detach()

    env = make_env(ENV, seed=0, num_envs=2)
    collector = Collector(env, actor, frames_per_batch=100, total_frames=400, init_random_frames=100)
    replay_buffer = ReplayBuffer(storage=LazyTensorStorage(1_000), batch_size=64)
    actor_before = [p.detach().clone() for p in loss_module.actor_network_params.values(True, True)]
    td_errors, lambdas, stats = [], [], []
    for tensordict in collector:
        replay_buffer.extend(tensordict.reshape(-1))
        for _ in range(15):
            sampled = replay_buffer.sample()
            loss_td = update(sampled)
            assert all(torch.isfinite(v).all() for v in loss_td.values())
            td_errors.append(float(sampled["td_error"].mean()))
            stats.append(float(harmonic.last_stats["alpha"]))
        episode_cost = finished_episode_cost(tensordict)  # J_c: undiscounted cost of the episodes that ended
        if episode_cost is not None:
            lambdas.append(float(loss_module.update_multiplier(episode_cost)))
    collector.shutdown()
    assert sum(td_errors[-10:]) < sum(td_errors[:10])  # the critics fit the replayed transitions
    moved = [not torch.equal(p, b) for p, b in zip(loss_module.actor_network_params.values(True, True), actor_before)]
    assert all(moved)  # every actor tensor stepped along h
    assert all(0.0 <= a <= 1.0 for a in stats)
    assert lambdas and all(0.0 <= v < 20.0 for v in lambdas)


def test_sac_grouped_update_equals_separate_optimizers():
    """loss_td -> every backward -> one grouped step gives bitwise the parameters of separate optimizers
    stepped one by one (critic, harmonic actor, temperature) on the same batches."""
    grouped, separate = sac_setup("dsac-t"), sac_setup("dsac-t")
    _, loss_g, upd_g, harm_g, _, critic_g, alpha_g = grouped
    _, loss_s, upd_s, harm_s, _, critic_s, alpha_s = separate
    optimizer = group_optimizers(harm_g.optimizer, critic_g, alpha_g)
    torch.manual_seed(1)
    for batch in [random_transitions(32) for _ in range(4)]:
        torch.manual_seed(2)
        td = loss_g(batch.clone())
        (td["loss_qvalue"] + td["loss_qvalue_cost"] + td["loss_alpha"]).backward()
        harm_g.backward(td)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        upd_g.step()

        torch.manual_seed(2)
        td = loss_s(batch.clone())
        for opt in (critic_s, alpha_s, harm_s):
            opt.zero_grad(set_to_none=True)
        (td["loss_qvalue"] + td["loss_qvalue_cost"]).backward()
        td["loss_alpha"].backward()
        harm_s.step(td)  # backward + the actor's Adam step
        critic_s.step()
        alpha_s.step()
        upd_s.step()
    for (name, p), q in zip(loss_g.named_parameters(), loss_s.parameters()):
        assert torch.equal(p, q), name


def random_transitions(n: int):
    return TensorDict({"observation": torch.randn(n, OBS), "action": torch.rand(n, ACT) * 2 - 1,
                       "next": {"observation": torch.randn(n, OBS), "reward": torch.randn(n, 1),
                                "cost": (torch.rand(n, 1) > 0.5).float(),
                                "done": torch.zeros(n, 1, dtype=torch.bool),
                                "terminated": torch.zeros(n, 1, dtype=torch.bool)}}, [n])


def ppo_setup(entropy_coeff: float, seed: int = 0, functional: bool = True):
    torch.manual_seed(seed)
    actor = tanh_normal_actor()
    critic = ValueOperator(MLP(in_features=OBS, out_features=1, num_cells=[32, 32]), in_keys=["observation"])
    cost_critic = ValueOperator(MLP(in_features=OBS, out_features=1, num_cells=[32, 32]), in_keys=["observation"],
                                out_keys=["state_cost_value"])
    loss_module = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.5, lr=1e-2),
                                    clip_epsilon=0.2, entropy_coeff=entropy_coeff, normalize_advantage=True,
                                    functional=functional)
    loss_module.make_value_estimator(gamma=0.99, lmbda=0.95)
    if functional:  # TorchRL's scripts' way
        actor_optim = torch.optim.Adam(loss_module.actor_network_params.values(True, True), lr=3e-4)
        critic_optim = torch.optim.Adam([*loss_module.critic_network_params.values(True, True),
                                         *loss_module.cost_critic_network_params.values(True, True)], lr=1e-3)
    else:  # the modules themselves (DDP/FSDP): their parameters, in the same order
        actor_optim = torch.optim.Adam(loss_module.actor_network.parameters(), lr=3e-4)
        critic_optim = torch.optim.Adam([*loss_module.critic_network.parameters(),
                                         *loss_module.cost_critic_network.parameters()], lr=1e-3)
    harmonic = HarmonicGradientOptimizerWrapper(actor_optim, reward_key=["loss_objective", "loss_entropy"],
                                                cost_key="objective_cost")
    return actor, loss_module, harmonic, critic_optim


def test_ppo_script_structure():
    """TorchRL's ppo_mujoco.py with the constrained loss: both GAEs on the whole batch each epoch, minibatches
    from a replay buffer without replacement, the entropy bonus part of g_r."""
    actor, loss_module, harmonic, critic_optim = ppo_setup(entropy_coeff=0.01)
    optimizer = group_optimizers(harmonic.optimizer, critic_optim)
    env = make_env(ENV, seed=0, num_envs=4)
    collector = Collector(env, actor, frames_per_batch=256, total_frames=768)
    data_buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(256), sampler=SamplerWithoutReplacement(),
                                         batch_size=64)
    critic_losses, lambdas = [], []
    for data in collector:
        for _ in range(3):
            data = loss_module.compute_advantages(data)  # reward and cost GAE on the whole batch
            data_buffer.extend(data.reshape(-1))
            for batch in data_buffer:
                loss = loss_module(batch)
                (loss["loss_critic"] + loss["loss_critic_cost"]).backward()
                harmonic.backward(loss)
                optimizer.step()
                optimizer.zero_grad()
                critic_losses.append(float(loss["loss_critic"].detach()))
        episode_cost = finished_episode_cost(data)
        if episode_cost is not None:
            lambdas.append(float(loss_module.update_multiplier(episode_cost)))
    collector.shutdown()
    assert all(torch.isfinite(torch.tensor(critic_losses)))
    assert sum(critic_losses[-8:]) < sum(critic_losses[:8])
    assert lambdas


@pytest.mark.parametrize("functional", [True, False])
def test_ppo_entropy_gradient_reaches_the_policy(functional):
    """With reward_key=[loss_objective, loss_entropy] the actor's .grad is the harmonic combination of
    g_r = grad(objective + entropy bonus) and g_c, rebuilt here by hand; without it, it differs. The same
    with functional=False (the networks' own parameters, as under DDP)."""
    _, loss_module, harmonic, _ = ppo_setup(entropy_coeff=0.5, functional=functional)
    torch.manual_seed(3)
    env = make_env(ENV, seed=1, num_envs=2)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):  # as a collector would
        data = env.rollout(64, loss_module.actor_network, break_when_any_done=False)
    data = loss_module.compute_advantages(data).reshape(-1)
    params = harmonic.param_groups[0]["params"]
    own = loss_module.network_parameters("actor_network")
    assert len(params) == len(own) and all(a is b for a, b in zip(params, own))

    torch.manual_seed(4)  # the entropy is a Monte-Carlo estimate for TanhNormal: the same draw twice
    harmonic.zero_grad()
    harmonic.backward(loss_module(data))
    with_entropy = [p.grad.clone() for p in params]

    torch.manual_seed(4)
    out = loss_module(data)
    g_r = torch.autograd.grad(out["loss_objective"] + out["loss_entropy"], params, retain_graph=True)
    g_c = torch.autograd.grad(out["objective_cost"], params)
    flat_r, flat_c = torch.cat([g.reshape(-1) for g in g_r]), torch.cat([g.reshape(-1) for g in g_c])
    h = harmonic_gradient(flat_r, flat_c, 0.5, adaptive_rho(flat_r, flat_c, 0.9))
    torch.testing.assert_close(torch.cat([g.reshape(-1) for g in with_entropy]), h, rtol=1e-5, atol=1e-7)

    objective_only = HarmonicGradientOptimizerWrapper(copy.copy(harmonic.optimizer), reward_key="loss_objective",
                                                      cost_key="objective_cost")
    objective_only.zero_grad()
    torch.manual_seed(4)
    objective_only.backward(loss_module(data))
    without = torch.cat([p.grad.reshape(-1) for p in params])
    assert not torch.allclose(without, h, rtol=1e-3, atol=1e-6)  # the entropy bonus is in g_r, visibly


def _one_ppo_hlag_step(compile_update=None, compile_loss=None, entropy_coeff=0.0, retain=True):
    """One PPO-HLag minibatch in a TorchRL-style update: the critics' backward, harmonic.backward, the step.
    Returns the actor's gradients and the wrapper's stats."""
    actor, loss_module, harmonic, critic_optim = ppo_setup(entropy_coeff=entropy_coeff)
    torch.manual_seed(1)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        data = make_env(ENV, seed=0, num_envs=4).rollout(32, actor, break_when_any_done=False)
    data = loss_module.compute_advantages(data).reshape(-1)[:64]
    forward = torch.compile(loss_module, **compile_loss) if compile_loss is not None else loss_module

    def update(batch):
        loss = forward(batch)
        (loss["loss_critic"] + loss["loss_critic_cost"]).backward(retain_graph=retain)
        harmonic.backward(loss)
        return loss.detach()

    (torch.compile(update, **compile_update) if compile_update is not None else update)(data)
    grads = [p.grad.clone() for p in harmonic.param_groups[0]["params"]]
    return grads, {k: float(v) for k, v in harmonic.last_stats.items()}


def test_harmonic_backward_inside_a_compiled_update_is_the_eager_step():
    """A user's torch.compile'd update function that calls harmonic.backward: the wrapper runs eagerly on the
    real autograd graph (dynamo tracing it had made every parameter look reached by one loss only, so the
    step was the Lagrangian one, with no error and no stats). Dynamo with the eager backend: its tracing is
    what mattered."""
    want_grads, want_stats = _one_ppo_hlag_step()
    got_grads, got_stats = _one_ppo_hlag_step(compile_update={"backend": "eager"})
    assert set(got_stats) == set(want_stats) and got_stats["cos"] == pytest.approx(want_stats["cos"], abs=1e-6)
    for a, b in zip(got_grads, want_grads):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("compiled", ["loss module", "update function"])
def test_compiled_ppo_hlag_update_matches_eager(compiled):
    """Inductor-compiled PPO-HLag, entropy bonus included (TanhNormal's entropy is sampled): with inductor
    drawing random numbers as eager does, the loss module or the whole update function compiled gives the
    eager harmonic step when the critics' backward keeps the graph; without retain_graph the wrapper's error
    says what to do (the compiled forward is one autograd node shared by every loss)."""
    import torch._inductor.config as inductor_config

    option = {"compile_loss": {}} if compiled == "loss module" else {"compile_update": {}}
    want_grads, want_stats = _one_ppo_hlag_step(entropy_coeff=0.01)
    with inductor_config.patch(fallback_random=True):
        got_grads, got_stats = _one_ppo_hlag_step(entropy_coeff=0.01, **option)
        with pytest.raises(RuntimeError, match=r"retain_graph=True\), then harmonic.backward"):
            _one_ppo_hlag_step(entropy_coeff=0.01, retain=False, **option)
    assert got_stats["cos"] == pytest.approx(want_stats["cos"], abs=1e-5)
    for a, b in zip(got_grads, want_grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_compiled_dsac_hlag_update_function_matches_eager():
    """TorchRL's sac.py update, compiled whole (inductor, eager's random draws), with DSAC-T's critics and the
    harmonic actor step: the same critic and actor gradients as eager."""
    import torch._inductor.config as inductor_config

    results = []
    for compiled in (False, True):
        actor, loss_module, _, harmonic, _, critic_optim, _ = sac_setup("dsac-t")
        torch.manual_seed(5)
        batch = random_transitions(64)

        def update(sampled):
            loss_td = loss_module(sampled)
            (loss_td["loss_qvalue"] + loss_td["loss_qvalue_cost"] + loss_td["loss_alpha"]).backward(retain_graph=True)
            harmonic.backward(loss_td)
            return loss_td.detach()

        torch.manual_seed(7)
        with inductor_config.patch(fallback_random=True):
            (torch.compile(update) if compiled else update)(batch)
        results.append([p.grad.clone() for group in (harmonic.param_groups, critic_optim.param_groups)
                        for p in group[0]["params"]])
    for a, b in zip(*results):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
