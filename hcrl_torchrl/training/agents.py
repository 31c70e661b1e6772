"""The two agents of the paper, assembled from the library's pieces and stepped like its Algorithm 1.

Each agent owns its loss module (networks, targets, multiplier), its optimizers and the actor update of its
constraint method (:mod:`hcrl_torchrl.constraints`, a strategy object): a weighted sum of the two objectives
(``none``, ``lag``, ``pid``, ``rcpo``, ``ipo``), the harmonic gradient (``hlag``) or, through
:class:`CPOAgent`, CPO's trust-region step (``cpo``). The agents call the method; they do not ask what it is.
Both agents have one shape: ``train_on_batch(data, frames) -> metrics`` consumes one collected batch
(learning-rate schedules, gradient steps, the multiplier step) and returns the mean of each metric over its
gradient steps, with ``lagrange`` the multiplier after the batch.
"""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass

import torch
from omegaconf import DictConfig, ListConfig
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer
from torchrl.objectives import SoftUpdate, group_optimizers

from ..cadence import MultiplierCadence
from ..constraints import ConstraintMethod, TrustRegion, constraint_method, penalized_reward
from ..cpo import cpo_direction, line_search
from ..modules import ACTIVATIONS, TanhNormalSampler, make_ppo_models, make_sac_models
from ..multipliers import Multiplier
from ..schedules import linear
from ..objectives import LagrangianPPOLoss, LagrangianSACLoss, finished_episode_cost
from .components import is_prioritized, make_collector, make_replay_buffer
from .config import ADDED_KEYS
from .ppo_step import CompiledPPOStep

__all__ = ["ActorRule", "CPOAgent", "PPOAgent", "PPOSettings", "SACAgent", "SACSettings", "make_agent", "make_multiplier", "make_onpolicy_agent",
           "penalized_reward"]


#: the methods that take K cost components (one multiplier each); the others take the env's one cost
VECTOR_COST_METHODS = ("lag", "pid", "hlag")


def make_multiplier(cfg: DictConfig, num_costs: int = 1) -> Multiplier:
    """The multiplier of ``cfg.constraint``, built by its method (``none`` and ``cpo``: a constant lambda = 0
    that no update moves; ``ipo``: the barrier weight); shape ``(num_costs,)`` for several cost components."""
    return constraint_method(cfg.constraint.name).make_multiplier(cfg.constraint, () if num_costs == 1 else (num_costs,))


def _cost_limit(cfg: DictConfig):
    """``cfg.cost_limit``: a number, or a list of one limit per cost component."""
    return list(cfg.cost_limit) if isinstance(cfg.cost_limit, (list, ListConfig)) else cfg.cost_limit


def num_costs(cfg: DictConfig, env, algorithm: str) -> int:
    """K, the env's cost components (the last dimension of its ``cost`` spec: 1 for every task, more with a
    transform such as ``action_energy_cost``); a ValueError when the method or algorithm takes one cost only."""
    spec = env.reward_spec["cost"]
    count = int(spec.shape[-1]) if len(spec.shape) else 1
    if count > 1 and (algorithm not in ("ppo", "dsac") or cfg.constraint.name not in VECTOR_COST_METHODS):
        raise ValueError(f"the env has {count} cost components (cost spec {tuple(spec.shape)}): "
                         f"{algorithm} with constraint={cfg.constraint.name} takes one; several costs are taken by "
                         f"ppo or dsac with constraint in {VECTOR_COST_METHODS}")
    return count


class _Mean:
    """Per-key means of the metrics of a batch's gradient steps (tensors summed on their device: no sync)."""

    def __init__(self) -> None:
        self.sums: dict[str, torch.Tensor] = {}
        self.counts: dict[str, int] = {}

    def add(self, metrics: dict) -> None:
        for key, value in metrics.items():
            self.sums[key] = self.sums.get(key, 0.0) + value
            self.counts[key] = self.counts.get(key, 0) + 1

    def result(self) -> dict:
        return {k: v / self.counts[k] for k, v in self.sums.items()}


def _params(tdparams) -> list:
    return list(tdparams.values(True, True))


def _dims(env) -> tuple[int, int]:
    """(observation size, action size) of a TorchRL env."""
    return env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]


def _activation(agent_cfg) -> type:
    """The hidden-layer activation of ``agent.activation`` (GELU, the paper's, when the key is absent)."""
    return ACTIVATIONS[agent_cfg.get("activation", "gelu")]


def _adam(params: list, lr: float) -> torch.optim.Adam:
    """Adam with the fused multi-tensor kernel where the parameters' device has one (CPU and CUDA): one
    kernel over all tensors instead of a Python loop of per-tensor ops (bench.micro.train_step)."""
    fused_devices = torch.utils._foreach_utils._get_fused_kernels_supported_devices()
    fused = all(p.device.type in fused_devices and p.is_floating_point() for p in params)
    return torch.optim.Adam(params, lr=lr, fused=fused or None)


class _Agent:
    """Actor-update rule, multiplier update and schedules shared by the SAC and PPO agents.

    Each update follows TorchRL's reference scripts: ``optimizer.zero_grad()``, every loss backward (the actor
    through the constraint method's :class:`~hcrl_torchrl.constraints.ActorUpdate`),
    then one ``optimizer.step()`` of the ``group_optimizers`` of all the agent's Adam optimizers.
    """

    loss: torch.nn.Module  # a Lagrangian loss: its reward_objective_keys / cost_objective_key name g_r, g_c
    reward_keys: list[str]  # the losses summed into the reward objective (g_r)

    def _init_actor_update(self, rule: "ActorRule", actor_optim: torch.optim.Optimizer) -> None:
        self.rule, self.method = rule, constraint_method(rule.constraint)
        self.actor_optim = actor_optim
        self.actor_update = self.method.actor_update(actor_optim, reward_keys=self.reward_keys,
                                                     cost_key=self.loss.cost_objective_key, rho0=rule.rho0,
                                                     adaptive_rho=rule.adaptive_rho, normalize=rule.normalize,
                                                     inactive_step=rule.inactive_step)
        self.cadence = MultiplierCadence(self.loss, rule.multiplier_cadence, rule.cost_window)

    def _group(self, *optimizers) -> None:
        """One optimizer over every param group (the groups are shared: the schedules set their lr)."""
        self.optimizer = group_optimizers(*optimizers)
        self._grouped = optimizers

    def _share_groups(self) -> None:
        """Make each optimizer's param groups the grouped optimizer's again. ``Optimizer.load_state_dict``
        replaces the group dicts, after which a learning rate set on ``actor_optim`` (the schedules) would no
        longer reach the optimizer that steps."""
        start = 0
        for optim in self._grouped:
            count = len(optim.param_groups)
            optim.param_groups[:] = self.optimizer.param_groups[start:start + count]
            start += count

    @property
    def harmonic(self):
        """The actor's HarmonicGradientOptimizerWrapper when its method steps along the harmonic gradient, else None."""
        return getattr(self.actor_update, "wrapper", None)

    @property
    def spec(self) -> ConstraintMethod:
        """Deprecated (0.1 name): the constraint method, :attr:`method`."""
        return self.method

    def _observe(self, data: TensorDictBase) -> None:
        """The cost window takes the batch's finished episodes; an actor step that depends on it hears whether
        J_c > d."""
        self.cadence.observe(data)
        if self.actor_update.uses_constraint_state:
            self.actor_update.set_constraint_active(self.cadence.constraint_active())

    def update_multiplier(self, data: TensorDictBase) -> torch.Tensor:
        """The cost window takes ``data``'s finished episodes, then one multiplier step on its J_c (none while
        there is no J_c), whatever the cadence; returns lambda after it."""
        self._observe(data)
        return self.cadence.step()

    def schedule(self, fraction: float) -> None:
        """Linear learning-rate decay of the paper's Table 8 (start -> end over the run)."""
        for optim, (start, end) in self._schedules:
            for group in optim.param_groups:
                group["lr"] = linear(start, end, fraction)
        self.method.schedule_multiplier(self.loss.multiplier, self.rule.multiplier_lr, fraction)

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict(),
                "cadence": self.cadence.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        if "cadence" in state:  # (checkpoints of earlier versions: per-batch J_c, nothing kept between batches)
            self.cadence.load_state_dict(state["cadence"])
        # checkpoints of earlier versions hold one state per optimizer, in the order they are grouped here
        optimizer = state["optimizer"] if "optimizer" in state else _grouped_state(state["optimizers"])
        self.optimizer.load_state_dict(optimizer)
        self._share_groups()


def schedule_horizon(cfg: DictConfig) -> int:
    """The env steps over which the learning-rate (and multiplier-rate) schedules decay: ``schedule_frames``, or
    ``total_frames`` when it is unset. A run with ``total_frames=300_000, schedule_frames=1_000_000`` is the
    first 30% of a 1M-step run (rates still near 70% of their start), resumable to the full budget later."""
    horizon = cfg.get("schedule_frames")
    return int(cfg.total_frames if horizon is None else horizon)


@dataclass(frozen=True)
class ActorRule:
    """How the actor and its multiplier step: the constraint method (a registered name,
    :func:`~hcrl_torchrl.constraints.constraint_method`, or a :class:`~hcrl_torchrl.constraints.ConstraintMethod`
    object), the harmonic trust region (methods that use ``rho0``), the multiplier's step size ``(start, end)``
    (methods with a multiplier rate), its cadence and cost window (:mod:`hcrl_torchrl.cadence`: ``"update"``, the
    paper's Algorithm 1, or ``"batch"``; J_c over the last ``cost_window`` finished episodes, 0: the latest
    batch's) and ``normalize`` (the actor's objective divided by 1 + lambda, OmniSafe's Lagrangian surrogate)."""

    constraint: str | ConstraintMethod = "hlag"
    rho0: float = 0.9
    adaptive_rho: bool = False
    multiplier_lr: tuple[float | None, float | None] = (None, None)  # (start, end)
    multiplier_cadence: str = "update"
    cost_window: int = 0
    normalize: bool = False
    inactive_step: str = "harmonic"  # the harmonic step's rule while J_c <= d (constraints.HarmonicUpdate)

    @classmethod
    def from_cfg(cls, cfg: DictConfig) -> "ActorRule":
        c = cfg.constraint
        return cls(c.name, float(cfg.rho0), bool(c.get("adaptive_rho", False)),
                   constraint_method(c.name).multiplier_rates(c),
                   cfg.get("multiplier_cadence", ADDED_KEYS["multiplier_cadence"]),
                   int(cfg.get("cost_window", ADDED_KEYS["cost_window"])), bool(c.get("normalize", False)),
                   c.get("inactive_step", "harmonic"))


@dataclass(frozen=True)
class SACSettings:
    """A DSAC-T run's schedule: learning rates (start, end) decaying linearly over ``schedule_frames`` env steps,
    one iteration per ``frames_per_update`` env steps after ``init_random_frames`` random ones, the actor,
    temperature and targets every ``policy_delay``-th iteration."""

    actor_lr: tuple[float, float] = (1e-4, 1e-6)
    critic_lr: tuple[float, float] = (3e-4, 1e-6)
    alpha_lr: float = 3e-4
    tau: float = 0.005
    policy_delay: int = 2
    frames_per_update: int = 20
    init_random_frames: int = 10_000
    multiplier_warmup: bool = False
    schedule_frames: int = 1_000_000
    compile: bool = False

    @classmethod
    def from_cfg(cls, cfg: DictConfig) -> "SACSettings":
        a = cfg.agent
        return cls((a.actor_lr, a.actor_lr_end), (a.critic_lr, a.critic_lr_end), a.alpha_lr, a.tau, a.policy_delay,
                   cfg.frames_per_update, cfg.init_random_frames, cfg.multiplier_warmup, schedule_horizon(cfg),
                   bool(a.get("compile", False)))


@dataclass(frozen=True)
class PPOSettings:
    """A PPO run's schedule: learning rates (start, end) decaying linearly over ``schedule_frames`` env steps,
    ``epochs`` passes of ``minibatch_size`` minibatches over each batch."""

    actor_lr: tuple[float, float] = (1e-4, 1e-6)
    critic_lr: tuple[float, float] = (3e-4, 1e-6)
    epochs: int = 10
    minibatch_size: int = 64
    schedule_frames: int = 10_000_000
    compile: bool = False
    cudagraphs: bool = False  # the compiled step captured as a CUDA graph (mode="reduce-overhead"; needs compile)

    def __post_init__(self) -> None:
        if self.cudagraphs and not self.compile:
            raise ValueError("agent.cudagraphs=true captures the compiled minibatch step: it needs agent.compile=true "
                             "(got agent.compile=false)")

    @classmethod
    def from_cfg(cls, cfg: DictConfig) -> "PPOSettings":
        a = cfg.agent
        return cls((a.actor_lr, a.actor_lr_end), (a.critic_lr, a.critic_lr_end), a.epochs, a.minibatch_size,
                   schedule_horizon(cfg), bool(a.get("compile", False)), bool(a.get("cudagraphs", False)))


def _grouped_state(states: list[dict]) -> dict:
    """The state dict of ``group_optimizers(*optims)`` from the optimizers' own state dicts."""
    grouped: dict = {"state": {}, "param_groups": []}
    offset = 0
    for state in states:
        for group in state["param_groups"]:
            grouped["param_groups"].append({**group, "params": [i + offset for i in group["params"]]})
        grouped["state"].update({i + offset: s for i, s in state["state"].items()})
        offset += sum(len(group["params"]) for group in state["param_groups"])
    return grouped


class SACAgent(_Agent):
    """DSAC-T (or SAC) with a Lagrangian cost critic: DSAC, DSAC-Lag, DSAC-PIDLag, DSAC-HLag by ``constraint``."""

    def __init__(self, loss: LagrangianSACLoss, replay_buffer: ReplayBuffer, settings: SACSettings = SACSettings(),
                 rule: ActorRule = ActorRule(), device="cpu") -> None:
        """The agent of a loss module (networks, critics, multiplier: e.g. from :func:`make_sac_models`) and a
        TorchRL replay buffer (a prioritized sampler gets the critics' TD errors); Adam optimizers are made for the
        actor, the critics and the temperature. ``SACAgent.from_cfg`` builds all of it from the script's config."""
        self.loss, self.settings = loss, settings
        self.policy = self.loss.actor_network
        self.exploration_policy = TanhNormalSampler(self.policy)  # the collector's: same outputs, less overhead
        self.target_updater = SoftUpdate(self.loss, tau=settings.tau)
        self.reward_keys = list(self.loss.reward_objective_keys)
        self._init_actor_update(rule, _adam(_params(self.loss.actor_network_params), settings.actor_lr[0]))
        self.critic_optim = _adam(
            _params(self.loss.qvalue_network_params) + _params(self.loss.cost_qvalue_network_params),
            settings.critic_lr[0])
        self.alpha_optim = _adam([self.loss.log_alpha], settings.alpha_lr)
        self._group(self.actor_optim, self.critic_optim, self.alpha_optim)
        self._schedules = [(self.actor_optim, settings.actor_lr), (self.critic_optim, settings.critic_lr),
                           (self.alpha_optim, (settings.alpha_lr, settings.alpha_lr))]
        if settings.compile:
            self.loss.compile_critic_loss()  # the critics' losses, most of a DSAC-T update
        self.policy_delay = settings.policy_delay
        self.updates = 0
        self.replay_buffer = replay_buffer
        self._prioritized, self.device = is_prioritized(self.replay_buffer), torch.device(device)
        self.init_random_frames, self.schedule_frames = settings.init_random_frames, settings.schedule_frames
        self.frames_per_update, self.multiplier_warmup = settings.frames_per_update, settings.multiplier_warmup

    @classmethod
    def from_cfg(cls, cfg: DictConfig, env, device) -> "SACAgent":
        """The agent of the DSAC script's config (``agent.*``, ``constraint``, ``replay_buffer``) for ``env``."""
        a = cfg.agent
        obs_dim, act_dim = _dims(env)
        costs = num_costs(cfg, env, "dsac")
        actor, critic, cost_critic = make_sac_models(obs_dim, act_dim, num_cells=list(a.num_cells),
                                                     activation=_activation(a),
                                                     distributional=a.critic == "dsac-t", num_costs=costs)
        loss = LagrangianSACLoss(actor, critic, cost_critic, multiplier=make_multiplier(cfg, costs),
                                 cost_limit=_cost_limit(cfg), critic=a.critic, gamma=a.gamma,
                                 num_cost_qvalue_nets=a.get("num_cost_qvalue_nets")).to(device)
        return cls(loss, make_replay_buffer(cfg, device), SACSettings.from_cfg(cfg), ActorRule.from_cfg(cfg), device)

    def random_frames(self, frames: int) -> int:
        """Random-action frames still to collect after ``frames`` (the warm-up; none once it is done)."""
        return max(self.init_random_frames - frames, 0)

    def train_on_batch(self, data: TensorDictBase, frames: int) -> dict[str, torch.Tensor]:
        """Store the batch; after the warm-up, one gradient step per ``frames_per_update`` frames of it; then
        the multiplier step of the ``batch`` cadence (during the warm-up too with ``multiplier_warmup``; the ``update``
        cadence steps in :meth:`gradient_step`). ``frames``: the run's total after this batch."""
        self.replay_buffer.extend(data.reshape(-1))
        metrics = _Mean()
        warm = frames >= self.init_random_frames
        if warm or self.multiplier_warmup:  # J_c from the policy's episodes (and the warm-up's, if asked)
            self._observe(data)
        if warm:
            self.schedule(frames / self.schedule_frames)
            for _ in range(max(data.numel() // self.frames_per_update, 1)):
                batch, index = self.sample()
                metrics.add(self.gradient_step(batch))
                if index is not None:  # prioritized replay: the reward critics' TD error after this update
                    self.replay_buffer.update_priority(index, batch.get(self.loss.tensor_keys.priority))
        lam = self.cadence.on_batch() if warm or self.multiplier_warmup else self.loss.multiplier.value
        return {**metrics.result(), "lagrange": lam}

    def sample(self) -> tuple[TensorDictBase, torch.Tensor | None]:
        """A batch on the agent's device, with (prioritized sampler) the importance weights the critics' losses
        read and the indices whose priorities the update sets; index None for a uniform sampler."""
        index = None
        if self._prioritized:
            batch, info = self.replay_buffer.sample(return_info=True)
            index = info["index"]
            batch.set(self.loss.tensor_keys.priority_weight, torch.as_tensor(info["priority_weight"], device=batch.device))
        else:
            batch = self.replay_buffer.sample()
        if batch.device != self.device:  # a storage off the run's device (lazy_memmap)
            batch = batch.to(self.device)
        return batch, index

    def gradient_step(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """One iteration: critics always; actor, temperature and targets every ``policy_delay``-th.

        Parameters whose loss is not computed this iteration keep ``.grad = None``, so the grouped Adam
        step leaves them (and their moments) alone.
        """
        loss = self.loss
        actor_turn = self.updates % self.policy_delay == 0
        self.cadence.on_update()  # Algorithm 1: lambda steps in each iteration, before the losses read it
        self.optimizer.zero_grad(set_to_none=True)
        if actor_turn:
            out = loss(batch)
            (out["loss_qvalue"] + out["loss_qvalue_cost"] + out["loss_alpha"]).backward()
            metrics = self.actor_update.backward(out)
            metrics.update({k: out[k].detach() for k in ("loss_actor", "actor_cost", "loss_alpha", "alpha")})
        else:
            loss_q, loss_qc, meta = loss.qvalue_loss(batch)
            (loss_q + loss_qc).backward()
            if self._prioritized:
                batch.set(loss.tensor_keys.priority, meta["td_error"])
            out, metrics = {"loss_qvalue": loss_q, "loss_qvalue_cost": loss_qc}, {}
        # metrics stay tensors (no device sync per update); Run.log reads them once per batch
        metrics.update(loss_qvalue=out["loss_qvalue"].detach(), loss_qvalue_cost=out["loss_qvalue_cost"].detach())
        self.optimizer.step()  # after every backward: the actor's graph read the critics' weights
        if actor_turn:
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

    def __init__(self, loss: LagrangianPPOLoss, settings: PPOSettings = PPOSettings(), rule: ActorRule = ActorRule(),
                 device="cpu") -> None:
        """The agent of a loss module (actor, critics, multiplier, value estimator: e.g. from
        :func:`make_ppo_models`); Adam optimizers are made for the actor and the critics. RCPO's rule makes the
        critic and the advantage read the penalised reward. ``PPOAgent.from_cfg`` builds it from the config."""
        self.loss, self.settings, self.device = loss, settings, torch.device(device)
        reward_key = constraint_method(rule.constraint).reward_key
        if reward_key is not None:  # RCPO: the critic and advantage see r - lambda c
            self.loss.set_keys(reward=reward_key)
        self.policy = self.loss.actor_network
        self.exploration_policy = TanhNormalSampler(self.policy)  # the collector's: same outputs, less overhead
        # the entropy bonus is part of the reward objective (as the entropy term is for SAC)
        self.reward_keys = list(self.loss.reward_objective_keys)
        self._init_actor_update(rule, _adam(self.loss.network_parameters("actor_network"), settings.actor_lr[0]))
        self.critic_optim = _adam(self.loss.network_parameters("critic_network")
                                  + self.loss.network_parameters("cost_critic_network"), settings.critic_lr[0])
        self._group(self.actor_optim, self.critic_optim)
        self._schedules = [(self.actor_optim, settings.actor_lr), (self.critic_optim, settings.critic_lr)]
        self.epochs, self.minibatch = settings.epochs, settings.minibatch_size
        # compile: the whole minibatch update (forward, backward, harmonic solve) as one compiled graph where it
        # applies (ppo_step.CompiledPPOStep). Whatever it does not run (a declined step, the eager redo of a
        # non-finite harmonic step) runs on the loss forward compiled alone (``compiled``: the forward's graphs'
        # backward computes every input's gradient at each call, so the update below makes as few backward calls
        # as the actor rule allows, AOTAutograd's donated buffers off), or fully eager where that is slower
        # (CompiledPPOStep.declines_to_eager)
        self._compiled_step = CompiledPPOStep(self, cudagraphs=settings.cudagraphs) if settings.compile else None
        self.compiled = self._compiled_step is not None and not self._compiled_step.declines_to_eager
        self._loss_forward = torch.compile(self.loss) if self.compiled else self.loss
        self.schedule_frames = settings.schedule_frames
        self.replay_buffer = None  # on-policy: nothing is kept between batches

    @staticmethod
    def loss_from_cfg(cfg: DictConfig, env, device) -> LagrangianPPOLoss:
        """The PPO script's loss module (``agent.*``, ``constraint``, ``cost_limit``) for ``env``."""
        a = cfg.agent
        obs_dim, act_dim = _dims(env)
        costs = num_costs(cfg, env, "ppo")
        actor, critic, cost_critic = make_ppo_models(obs_dim, act_dim, num_cells=list(a.num_cells),
                                                     activation=_activation(a), num_costs=costs)
        loss = LagrangianPPOLoss(actor, critic, cost_critic, multiplier=make_multiplier(cfg, costs),
                                 cost_limit=_cost_limit(cfg), clip_epsilon=a.clip_epsilon,
                                 entropy_coeff=a.entropy_coeff, cost_gamma=a.gamma, cost_lmbda=a.lmbda,
                                 # no bonus at coefficient 0: its Monte-Carlo entropy estimate (a TanhNormal
                                 # has no closed form) would be computed and differentiated for nothing
                                 entropy_bonus=a.entropy_coeff > 0, normalize_advantage=True,
                                 functional=a.get("functional", False)).to(device)
        loss.make_value_estimator(gamma=a.gamma, lmbda=a.lmbda)
        return loss

    @classmethod
    def from_cfg(cls, cfg: DictConfig, env, device) -> "PPOAgent":
        """The agent of the PPO script's config for ``env``."""
        return cls(cls.loss_from_cfg(cfg, env, device), PPOSettings.from_cfg(cfg), ActorRule.from_cfg(cfg), device)

    def random_frames(self, frames: int) -> int:
        return 0

    def train_on_batch(self, data: TensorDictBase, frames: int) -> dict[str, torch.Tensor]:
        """Schedules, then ``epochs`` passes of minibatch updates over the batch (advantages computed once),
        then the multiplier step of the ``batch`` cadence (the ``update`` cadence steps before each minibatch
        update of the actor)."""
        self.schedule(frames / self.schedule_frames)
        self._observe(data)
        metrics = self.update(data)
        return {**metrics, "lagrange": self.cadence.on_batch()}

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        """The policy and critic updates of one on-policy batch (no schedule, no multiplier step)."""
        self.advantages(data)
        return self._fit(data.reshape(-1), actor=True)  # CPOAgent overrides update: critics only, then its step

    @torch.no_grad()
    def advantages(self, data: TensorDictBase) -> None:
        """Reward and cost GAE on the whole batch (RCPO: the reward is the penalised one)."""
        self.method.penalize(data, self.loss.multiplier.value)
        self.loss.compute_advantages(data)

    def _fit(self, flat: TensorDictBase, *, actor: bool) -> dict[str, torch.Tensor]:
        """Minibatch epochs: both critics, and the actor by the constraint rule when ``actor``."""
        metrics = _Mean()
        # the compiled step takes views of one permuted copy; the eager step was measured ~8% slower on those
        # views than on per-minibatch copies (bench.micro.ppo_floor, docs/training.md), so it keeps the copies
        split = actor and self._compiled_step is not None and self._compiled_step.active
        for _ in range(self.epochs):
            for minibatch in epoch_minibatches(flat, self.minibatch, split=split):
                metrics.add(self.minibatch_step(minibatch, actor=actor))
        return metrics.result()

    def minibatch_step(self, minibatch: TensorDictBase, *, actor: bool = True) -> dict[str, torch.Tensor]:
        """One minibatch update (its advantages already computed): the multiplier step of the ``update`` cadence
        when ``actor``, both critics, the actor by the constraint rule when ``actor``, one grouped Adam step;
        returns the update's metrics (tensors, no device sync)."""
        if actor:  # Algorithm 1's iteration: lambda steps, then the minibatch's g_r, g_c and policy step
            self.cadence.on_update()
        if actor and self._compiled_step is not None:
            metrics = self._compiled_step.step(minibatch)  # None: declined, the gradients zeroed, nothing stepped
            if metrics is not None:
                self.optimizer.step()
                return metrics
            if self._compiled_step.compile_failed and self.compiled:  # compiling fails here: fully eager from now
                self.compiled, self._loss_forward = False, self.loss
        self.optimizer.zero_grad(set_to_none=True)
        # compiled: AOTAutograd's donated buffers off while the graphs are built, the backward included
        # (built at its first call; with donated buffers a compiled backward may run only once)
        with _no_donated_buffers() if self.compiled else contextlib.nullcontext():
            out = self._loss_forward(minibatch)
            critics = out["loss_critic"] + out["loss_critic_cost"]
            objective = self.actor_update.objective(out) if self.compiled and actor else None
            if objective is not None:  # one backward through the compiled graph
                (critics + objective).backward()
                stats = {}
            else:  # a compiled graph's saved tensors must outlive the critics' backward for the actor's
                critics.backward(retain_graph=self.compiled and actor)
                stats = self.actor_update.backward(out) if actor else {}
        self.optimizer.step()  # after every backward (one grouped Adam step)
        return {**{key: out[key].detach() for key in ("loss_objective", "objective_cost", "loss_critic",
                                                      "loss_critic_cost", "kl_approx")}, **stats}


def epoch_minibatches(flat: TensorDictBase, size: int, *, split: bool = True):
    """One epoch's minibatches of ``flat`` from one permutation (``torch.randperm``): with ``split``, one index
    of the whole batch by it, then views of ``size`` rows each (the last one shorter), no index per minibatch;
    else ``flat[idx]`` for each ``idx`` of ``randperm(n).split(size)`` (a copy each). The same rows in the same
    order, from the same random draw, either way."""
    perm = torch.randperm(flat.shape[0], device=flat.device)
    return flat[perm].split(size) if split else (flat[idx] for idx in perm.split(size))


def _no_donated_buffers():
    """AOTAutograd's donated buffers off, for graphs built inside (with them, a compiled backward may run
    only once)."""
    import torch._functorch.config as functorch_config

    return functorch_config.patch(donated_buffer=False)


class CPOAgent(PPOAgent):
    """CPO (Achiam et al. 2017): the PPO agent's critics and GAE, with the actor moved by the CPO trust-region
    step (conjugate gradient on the Fisher matrix, the dual case analysis, a backtracking line search)."""

    def __init__(self, loss: LagrangianPPOLoss, settings: PPOSettings = PPOSettings(), *, target_kl: float = 0.01,
                 cg_iterations: int = 10, cg_damping: float = 0.1, cost_limit: float = 0.0, device="cpu") -> None:
        super().__init__(loss, settings, ActorRule("cpo"), device)
        self.target_kl, self.cg_iterations, self.damping = target_kl, cg_iterations, cg_damping
        self.cost_limit = cost_limit
        self.episode_cost = 0.0  # J_c: mean cost of the episodes that ended in the last batch

    @classmethod
    def from_cfg(cls, cfg: DictConfig, env, device) -> "CPOAgent":
        c = cfg.constraint
        return cls(cls.loss_from_cfg(cfg, env, device), PPOSettings.from_cfg(cfg), target_kl=c.target_kl,
                   cg_iterations=c.cg_iterations, cg_damping=c.cg_damping, cost_limit=cfg.cost_limit, device=device)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "episode_cost": self.episode_cost}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.episode_cost = state.get("episode_cost", 0.0)  # absent in checkpoints of earlier versions

    def _flat_params(self) -> list:
        return self.loss.network_parameters("actor_network")

    def update(self, data: TensorDictBase) -> dict[str, torch.Tensor]:
        self.advantages(data)
        metrics = self._fit(data.reshape(-1), actor=False)  # critics over epochs of minibatches
        episode_cost = finished_episode_cost(data)
        if episode_cost is not None:
            self.episode_cost = float(episode_cost)
        metrics.update(self.cpo_step(data.reshape(-1)))
        return metrics

    def cpo_step(self, flat: TensorDictBase) -> dict:
        """One CPO actor step on the batch: g, b, the Fisher-vector product, the CPO direction, the line search."""
        params = self._flat_params()
        surrogates = self._surrogates(flat)
        reward_s, cost_s, _ = surrogates(True)
        g = _flat(torch.autograd.grad(reward_s, params, retain_graph=True))
        b = _flat(torch.autograd.grad(cost_s, params))

        def fvp(v: torch.Tensor) -> torch.Tensor:
            grads = _flat(torch.autograd.grad(surrogates(True)[2], params, create_graph=True))
            return _flat(torch.autograd.grad(grads @ v, params)) + self.damping * v

        c = self.episode_cost - self.cost_limit
        direction = cpo_direction(g, b, fvp, c, self.target_kl, self.cg_iterations)

        def evaluate():
            r, cs, kl = surrogates(False)
            return float(r), float(cs), float(kl)

        theta = _flat([p.detach() for p in params])
        accepted, stats = line_search(functools.partial(_set_flat, params), theta, direction, evaluate, c,
                                      self.target_kl)
        return {"cpo/case": float(direction.case), "cpo/accepted_step": float(accepted), "cpo/kl": stats["kl"],
                "cpo/nu": direction.nu}

    def _surrogates(self, flat: TensorDictBase):
        """``surrogates(with_grad) -> (reward surrogate, cost surrogate, mean KL)`` against the batch's policy."""
        keys = self.loss.tensor_keys
        adv = flat.get(keys.advantage)
        adv = (adv - adv.mean()) / adv.std().clamp_min(1e-8)
        cost_adv = flat.get(keys.cost_advantage)
        cost_adv = cost_adv - cost_adv.mean()
        old_log_prob = flat.get(keys.sample_log_prob).detach()
        with torch.no_grad():
            old = self._dist(flat)
            old = torch.distributions.Normal(old.loc.detach(), old.scale.detach())

        def surrogates(with_grad: bool):
            with torch.set_grad_enabled(with_grad):
                dist = self._dist(flat)
                ratio = (dist.log_prob(flat.get(keys.action)) - old_log_prob).exp().unsqueeze(-1)
                kl = torch.distributions.kl_divergence(old, torch.distributions.Normal(dist.loc, dist.scale)).sum(-1)
                return (ratio * adv).mean(), (ratio * cost_adv).mean(), kl.mean()

        return surrogates

    def _dist(self, td: TensorDictBase):
        with self.loss._params_in("actor_network"):
            return self.loss.actor_network.get_dist(td.select(*self.loss.actor_network.in_keys, strict=False))


def _flat(tensors) -> torch.Tensor:
    return torch.cat([t.reshape(-1) for t in tensors])


def _set_flat(params: list, vector: torch.Tensor) -> None:
    """Write the flat ``vector`` into ``params`` (in order)."""
    offset = 0
    for p in params:
        p.data.copy_(vector[offset:offset + p.numel()].view_as(p))
        offset += p.numel()


def make_onpolicy_agent(cfg: DictConfig, env, device) -> PPOAgent:
    """CPOAgent for a trust-region method (cpo), PPOAgent for the others."""
    trust_region = isinstance(constraint_method(cfg.constraint.name), TrustRegion)
    return (CPOAgent if trust_region else PPOAgent).from_cfg(cfg, env, device)


def make_agent(cfg: DictConfig, algorithm: str, env, device) -> SACAgent | PPOAgent:
    """The agent of ``algorithm`` (``"dsac"`` or ``"ppo"``) for ``cfg``."""
    return SACAgent.from_cfg(cfg, env, device) if algorithm == "dsac" else make_onpolicy_agent(cfg, env, device)
