"""The losses in a plain TorchRL pipeline: make_env -> Collector -> replay buffer / GAE -> updates."""

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.objectives import SoftUpdate

from hcrl_torchrl import (HarmonicGradientOptimizerWrapper, LagrangeMultiplier, LagrangianPPOLoss,
                          LagrangianSACLoss)
from hcrl_torchrl.envs import make_env
from hcrl_torchrl.modules import make_ppo_models, make_sac_models

pytestmark = [pytest.mark.filterwarnings("ignore::UserWarning"), pytest.mark.filterwarnings("ignore::DeprecationWarning")]
ENV = "SafetyHopperVelocity-v1"  # obs 11, action 3


@pytest.mark.parametrize("critic", ["dsac-t", "sac"])
def test_sac_lag_pipeline_on_a_velocity_task(critic):
    torch.manual_seed(0)
    env = make_env(ENV, seed=0, num_envs=2)
    actor, q, qc = make_sac_models(11, 3, num_cells=(32, 32), distributional=critic == "dsac-t")
    loss = LagrangianSACLoss(actor, q, qc, multiplier=LagrangeMultiplier(0.1, lr=1e-2), critic=critic)
    updater = SoftUpdate(loss, tau=0.05)
    actor_opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(loss.actor_network_params.values(True, True), lr=1e-3))
    critic_opt = torch.optim.Adam([*loss.qvalue_network_params.values(True, True),
                                   *loss.cost_qvalue_network_params.values(True, True), loss.log_alpha], lr=3e-3)
    buffer = ReplayBuffer(storage=LazyTensorStorage(2_000), batch_size=64)
    collector = Collector(env, actor, frames_per_batch=200, total_frames=600)
    errors, lambdas = [], []
    for data in collector:
        buffer.extend(data.reshape(-1))
        for _ in range(20):
            batch = buffer.sample()
            out = loss(batch)
            critic_opt.zero_grad()
            (out["loss_qvalue"] + out["loss_qvalue_cost"] + out["loss_alpha"]).backward(retain_graph=True)
            actor_opt.step(out)  # harmonic actor step; frees the actor graph
            critic_opt.step()
            updater.step()
            errors.append(float(batch["td_error"].mean()))
        lambdas.append(float(loss.update_multiplier(data["next", "cost"].mean())))
    collector.shutdown()
    assert all(torch.isfinite(torch.tensor(errors)))
    assert sum(errors[-10:]) < sum(errors[:10])  # the critics fit the replayed transitions
    assert all(0.0 < v < 20.0 for v in lambdas)


def test_ppo_lag_pipeline_on_a_velocity_task():
    torch.manual_seed(0)
    env = make_env(ENV, seed=0, num_envs=4)
    actor, critic, cost_critic = make_ppo_models(11, 3, num_cells=(32, 32))
    loss = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=LagrangeMultiplier(0.1, lr=1e-2))
    loss.make_value_estimator(gamma=0.99, lmbda=0.95)
    actor_opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(loss.actor_network_params.values(True, True), lr=3e-4),
                                                 reward_key="loss_objective", cost_key="loss_objective_cost")
    critic_opt = torch.optim.Adam([*loss.critic_network_params.values(True, True),
                                   *loss.cost_critic_network_params.values(True, True)], lr=1e-3)
    collector = Collector(env, actor, frames_per_batch=256, total_frames=768)
    critic_losses = []
    for data in collector:
        with torch.no_grad():  # advantages once per batch, as in TorchRL's PPO recipes
            loss.value_estimator(data, params=loss.critic_network_params, target_params=None)
            loss.cost_value_estimator(data, params=loss.cost_critic_network_params)
        flat = data.reshape(-1)
        for _ in range(4):
            for idx in torch.randperm(flat.shape[0]).split(64):
                out = loss(flat[idx])
                critic_opt.zero_grad()
                (out["loss_critic"] + out["loss_critic_cost"] + out["loss_entropy"]).backward(retain_graph=True)
                actor_opt.step(out)
                critic_opt.step()
                critic_losses.append(float(out["loss_critic"].detach()))
        loss.update_multiplier(data["next", "episode_cost"].mean())
    collector.shutdown()
    assert all(torch.isfinite(torch.tensor(critic_losses)))
    assert sum(critic_losses[-8:]) < sum(critic_losses[:8])
