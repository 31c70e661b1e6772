"""The two agents of the paper, assembled from the library's pieces and stepped like its Algorithm 1.

Each agent owns its loss module (networks, targets, multiplier), its optimizers and the actor-update rule
chosen by ``constraint``: ``none`` (reward objective only), ``lag`` / ``pid`` (the plain Lagrangian
``loss_r + lambda loss_c``, with a naive or PID multiplier) or ``hlag`` (the harmonic gradient of
:class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper` on the two objectives).
"""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.objectives import SoftUpdate

from ..modules import make_ppo_models, make_sac_models
from ..multipliers import LagrangeMultiplier, PIDLagrangeMultiplier
from ..objectives import LagrangianPPOLoss, LagrangianSACLoss
from ..optim import HarmonicGradientOptimizerWrapper

__all__ = ["PPOAgent", "SACAgent", "make_multiplier"]


def make_multiplier(cfg: DictConfig):
    """The multiplier of ``cfg.constraint`` (``none`` gets a frozen lambda = 0)."""
    c = cfg.constraint
    if c.name == "pid":
        return PIDLagrangeMultiplier(c.lambda0, kp=c.kp, ki=c.ki, kd=c.kd, max_value=c.max_value)
    if c.name == "none":
        return LagrangeMultiplier(0.0, lr=1.0, activation="projection", max_value=c.max_value)
    return LagrangeMultiplier(c.lambda0, lr=c.lr, activation=c.activation, max_value=c.max_value)


def _params(tdparams) -> list:
    return list(tdparams.values(True, True))


def _dims(env) -> tuple[int, int]:
    """(observation size, action size) of a TorchRL env."""
    return env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]


def _linear(start: float, end: float, fraction: float) -> float:
    return start + (end - start) * min(max(fraction, 0.0), 1.0)


class _Agent:
    """Actor-update rule, multiplier update and schedules shared by the SAC and PPO agents."""

    reward_key: str
    cost_key: str
    loss: torch.nn.Module

    def _init_actor_update(self, cfg: DictConfig, actor_params: list, lr: float) -> None:
        self.constraint = cfg.constraint.name
        inner = torch.optim.Adam(actor_params, lr=lr)
        if self.constraint == "hlag":
            self.actor_optim = HarmonicGradientOptimizerWrapper(
                inner, reward_key=self.reward_key, cost_key=self.cost_key, rho0=cfg.rho0,
                adaptive_rho=cfg.constraint.adaptive_rho)
        else:
            self.actor_optim = inner

    def _actor_step(self, loss_r: torch.Tensor, loss_c: torch.Tensor) -> dict[str, torch.Tensor]:
        lam = self.loss.multiplier.value.to(loss_r.device)
        if self.constraint == "hlag":
            self.actor_optim.step(TensorDict({self.reward_key: loss_r, self.cost_key: loss_c, "lagrange": lam}))
            return {f"harmonic/{k}": v for k, v in self.actor_optim.last_stats.items() if k != "finite"}
        self.actor_optim.zero_grad()
        total = loss_r if self.constraint == "none" else loss_r + lam * loss_c
        total.backward()
        self.actor_optim.step()
        return {}

    def update_multiplier(self, data: TensorDictBase) -> float | None:
        """Multiplier step on the mean cost of the episodes that ended in ``data`` (skipped when none did)."""
        if self.constraint == "none":
            return None
        done = data["next", "done"].squeeze(-1)
        if not bool(done.any()):
            return None
        episode_cost = data["next", "episode_cost"].squeeze(-1)[done].mean()
        return float(self.loss.update_multiplier(episode_cost))

    def schedule(self, fraction: float) -> None:
        """Linear learning-rate decay of the paper's Table 8 (start -> end over the run)."""
        for optim, (start, end) in self._schedules:
            for group in optim.param_groups:
                group["lr"] = _linear(start, end, fraction)
        if isinstance(self.loss.multiplier, LagrangeMultiplier) and self.constraint != "none":
            self.loss.multiplier.lr = _linear(self._multiplier_lr[0], self._multiplier_lr[1], fraction)

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(),
                "optimizers": [optim.state_dict() for optim, _ in self._schedules]}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        for (optim, _), optim_state in zip(self._schedules, state["optimizers"]):
            optim.load_state_dict(optim_state)


class SACAgent(_Agent):
    """DSAC-T (or SAC) with a Lagrangian cost critic: DSAC, DSAC-Lag, DSAC-PIDLag, DSAC-HLag by ``constraint``."""

    reward_key, cost_key = "loss_actor", "loss_actor_cost"

    def __init__(self, cfg: DictConfig, env, device) -> None:
        a = cfg.agent
        obs_dim, act_dim = _dims(env)
        actor, critic, cost_critic = make_sac_models(obs_dim, act_dim, num_cells=list(a.num_cells),
                                                     distributional=a.critic == "dsac-t")
        self.loss = LagrangianSACLoss(actor, critic, cost_critic, multiplier=make_multiplier(cfg),
                                      cost_limit=cfg.cost_limit, critic=a.critic, gamma=a.gamma).to(device)
        self.policy = self.loss.actor_network
        self.target_updater = SoftUpdate(self.loss, tau=a.tau)
        self._init_actor_update(cfg, _params(self.loss.actor_network_params), a.actor_lr)
        self.critic_optim = torch.optim.Adam(
            _params(self.loss.qvalue_network_params) + _params(self.loss.cost_qvalue_network_params), lr=a.critic_lr)
        self.alpha_optim = torch.optim.Adam([self.loss.log_alpha], lr=a.alpha_lr)
        self._schedules = [(self.actor_optim, (a.actor_lr, a.actor_lr_end)),
                           (self.critic_optim, (a.critic_lr, a.critic_lr_end)),
                           (self.alpha_optim, (a.alpha_lr, a.alpha_lr))]
        self._multiplier_lr = (cfg.constraint.lr, cfg.constraint.lr_end)
        self.policy_delay = a.policy_delay
        self.updates = 0

    def update(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """One iteration: critics always; actor, temperature and targets every ``policy_delay``-th."""
        loss = self.loss
        loss_q, loss_qc, _ = loss.qvalue_loss(batch)
        self.critic_optim.zero_grad()
        (loss_q + loss_qc).backward()
        # metrics stay tensors (no device sync per update); Run.log reads them once per batch
        metrics = {"loss_qvalue": loss_q.detach(), "loss_qvalue_cost": loss_qc.detach()}
        if self.updates % self.policy_delay == 0:
            loss_r, loss_c, meta = loss.actor_loss(batch)
            metrics.update(self._actor_step(loss_r, loss_c))  # before the critic step: same critic as the loss
            loss_alpha = loss.alpha_loss(meta["log_prob"])
            self.alpha_optim.zero_grad()
            loss_alpha.backward()
            self.alpha_optim.step()
            metrics.update(loss_actor=loss_r.detach(), loss_actor_cost=loss_c.detach(),
                           loss_alpha=loss_alpha.detach(), alpha=loss._alpha)
        self.critic_optim.step()
        if self.updates % self.policy_delay == 0:
            self.target_updater.step()
        self.updates += 1
        return metrics

    def state_dict(self) -> dict:
        return {**super().state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.updates = state["updates"]


class PPOAgent(_Agent):
    """Clipped PPO with a cost critic: PPO, PPO-Lag, PPO-PIDLag, PPO-HLag by ``constraint``."""

    reward_key, cost_key = "loss_objective", "loss_objective_cost"

    def __init__(self, cfg: DictConfig, env, device) -> None:
        a = cfg.agent
        obs_dim, act_dim = _dims(env)
        actor, critic, cost_critic = make_ppo_models(obs_dim, act_dim, num_cells=list(a.num_cells))
        self.loss = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=make_multiplier(cfg),
                                      cost_limit=cfg.cost_limit, clip_epsilon=a.clip_epsilon,
                                      entropy_coeff=a.entropy_coeff, cost_gamma=a.gamma, cost_lmbda=a.lmbda,
                                      normalize_advantage=True).to(device)
        self.loss.make_value_estimator(gamma=a.gamma, lmbda=a.lmbda)
        self.policy = self.loss.actor_network
        self._init_actor_update(cfg, _params(self.loss.actor_network_params), a.actor_lr)
        self.critic_optim = torch.optim.Adam(
            _params(self.loss.critic_network_params) + _params(self.loss.cost_critic_network_params), lr=a.critic_lr)
        self._schedules = [(self.actor_optim, (a.actor_lr, a.actor_lr_end)),
                           (self.critic_optim, (a.critic_lr, a.critic_lr_end))]
        self._multiplier_lr = (cfg.constraint.lr, cfg.constraint.lr_end)
        self.epochs, self.minibatch = a.epochs, a.minibatch_size

    def update(self, data: TensorDictBase) -> dict[str, float]:
        """``epochs`` passes of minibatch updates over one on-policy batch (advantages computed once)."""
        loss = self.loss
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params, target_params=None)
            loss.cost_value_estimator(data, params=loss.cost_critic_network_params)
        flat = data.reshape(-1)
        sums: dict[str, torch.Tensor] = {}
        count = 0
        for _ in range(self.epochs):
            for idx in torch.randperm(flat.shape[0], device=flat.device).split(self.minibatch):
                out = loss(flat[idx])
                self.critic_optim.zero_grad()
                (out["loss_critic"] + out["loss_critic_cost"]).backward()
                # the entropy bonus is part of the reward objective (as the entropy term is for SAC)
                stats = self._actor_step(out["loss_objective"] + out["loss_entropy"], out["loss_objective_cost"])
                self.critic_optim.step()
                for key in ("loss_objective", "loss_objective_cost", "loss_critic", "loss_critic_cost", "kl_approx"):
                    sums[key] = sums.get(key, 0.0) + out[key].detach()
                for key, value in stats.items():
                    sums[key] = sums.get(key, 0.0) + value
                count += 1
        return {k: v / count for k, v in sums.items()}


def make_collector(cfg: DictConfig, env, policy, frames_left: int, device, init_random_frames: int = 0) -> Collector:
    """A TorchRL Collector for the frames still to collect (random actions for the first ``init_random_frames``)."""
    return Collector(env, policy, frames_per_batch=cfg.frames_per_batch, total_frames=max(frames_left, 1),
                     device=device, init_random_frames=init_random_frames or None)


def make_replay_buffer(cfg: DictConfig, device) -> ReplayBuffer:
    return ReplayBuffer(storage=LazyTensorStorage(cfg.agent.buffer_size, device=device),
                        batch_size=cfg.agent.batch_size)
