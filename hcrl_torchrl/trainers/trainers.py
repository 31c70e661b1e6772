"""TorchRL Trainers for DSAC-HLag / PPO-HLag: TorchRL's SACTrainer and PPOTrainer whose optimization step is the
agent's own update (:class:`~hcrl_torchrl.training.SACAgent` / :class:`~hcrl_torchrl.training.PPOAgent`: the
per-module Adam optimizers, their linear learning-rate schedules, DSAC-T's policy delay, the constraint method's
actor step, the multiplier cadence), and their config factories."""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.checkpoint import Checkpoint
from torchrl.collectors import BaseCollector
from torchrl.objectives.common import LossModule
from torchrl.trainers import OptimizationStepper, TrainerHookBase
from torchrl.trainers.algorithms import PPOTrainer, SACTrainer
from torchrl.trainers.trainers import TargetNetUpdaterHook

from ..training.agents import ActorRule, PPOAgent, PPOSettings, SACAgent, SACSettings
from ..validation import check_bool, check_choice
from .hooks import MultiplierUpdateHook
from .stepper import AgentOptimizationStepper

__all__ = ["LagrangianPPOTrainer", "LagrangianSACTrainer", "make_lagrangian_ppo_trainer",
           "make_lagrangian_sac_trainer"]

_KEY_ARGS = ("done_key", "terminated_key", "reward_key", "episode_reward_key", "action_key", "observation_key")
_CONSTRAINTS = ("hlag", "lag")  # the methods whose multiplier is the loss entry's LagrangeMultiplier
# the agent settings of the trainer entries (conf/dsac_hlag.yaml's / conf/ppo_hlag.yaml's agent.* and constraint)
_COMMON = {"constraint": "hlag", "rho0": 0.9, "adaptive_rho": True, "normalize": False, "actor_lr": 1e-4,
           "actor_lr_end": 1e-6, "critic_lr": 3e-4, "critic_lr_end": 1e-6, "multiplier_lr": 1e-5,
           "multiplier_lr_end": 1e-6, "schedule_frames": None}
SAC_AGENT = {**_COMMON, "alpha_lr": 3e-4, "tau": 0.005, "policy_delay": 2}
PPO_AGENT = dict(_COMMON)


class _AgentTrainerMixin:
    """What both trainers add to TorchRL's: the agent, its stepper, the multiplier hook sharing its cadence, the
    collector's policy synchronised with the agent's actor, and resume from ``save_trainer_file``."""

    agent: SACAgent | PPOAgent

    def _finish_init(self, agent, optimization_stepper, hooks, resume: bool) -> None:
        self.agent = agent
        self.schedule_frames = agent.schedule_frames
        stepper = AgentOptimizationStepper() if optimization_stepper is None else optimization_stepper
        if not isinstance(stepper, OptimizationStepper):
            raise TypeError(f"optimization_stepper must be a torchrl OptimizationStepper, got {type(stepper).__name__}")
        self.optimization_stepper = stepper
        stepper.register(self, name="optimization_stepper")
        for hook in hooks:
            hook.register(self)
        self.register_module("agent", agent)  # optimizers, update count, cost window: in the checkpoint
        # Hydra builds the collector's policy and the loss's actor as two modules: same weights from the start
        self.collector.update_policy_weights_(TensorDict.from_module(agent.loss.actor_network))
        file = self.save_trainer_file
        if check_bool("resume", resume) and file is not None and Checkpoint.is_checkpoint(str(file)):
            self.load_from_file(file)


def _without_target_hook(trainer) -> None:
    """Drop TorchRL's per-step TargetNetUpdaterHook: the agent updates its targets every policy_delay-th update."""
    trainer._post_optim_ops[:] = [(op, kw) for op, kw in trainer._post_optim_ops
                                  if not isinstance(getattr(op, "__wrapped__", op), TargetNetUpdaterHook)]


class LagrangianSACTrainer(_AgentTrainerMixin, SACTrainer):
    """TorchRL's :class:`~torchrl.trainers.algorithms.SACTrainer` (collection, weight sync, logging,
    checkpoints) around a :class:`~hcrl_torchrl.training.SACAgent`:

    * every collected batch goes into the agent's replay buffer (``batch_process``), the random warm-up's too, so
      the first update samples from all ``init_random_frames`` frames as in the scripts;
    * each optimization step samples as :meth:`SACAgent.sample` (importance weights with a prioritized sampler)
      and is :meth:`SACAgent.gradient_step`; priorities are updated after it (:class:`AgentOptimizationStepper`);
    * the agent's own SoftUpdate moves the targets (every ``policy_delay``-th update), not TorchRL's hook.
    """

    def __init__(self, *, agent: SACAgent, hooks: Sequence[TrainerHookBase],
                 optimization_stepper: OptimizationStepper | None = None, resume: bool = True, **kwargs) -> None:
        super().__init__(loss_module=agent.loss, optimizer=None, replay_buffer=None,
                         target_net_updater=agent.target_updater, **kwargs)
        _without_target_hook(self)
        self.replay_buffer = agent.replay_buffer
        self.register_op("batch_process", self._store)
        self.register_op("process_optim_batch", self._sample)
        self._finish_init(agent, optimization_stepper, hooks, resume)

    def _store(self, batch: TensorDictBase) -> None:
        self.replay_buffer.extend(batch.reshape(-1))

    def _sample(self, batch: TensorDictBase) -> TensorDictBase:
        sample, index = self.agent.sample()
        if index is not None:
            sample.set("index", torch.as_tensor(index))
        return sample


class LagrangianPPOTrainer(_AgentTrainerMixin, PPOTrainer):
    """TorchRL's :class:`~torchrl.trainers.algorithms.PPOTrainer` around a :class:`~hcrl_torchrl.training.PPOAgent`:
    the reward and cost GAE once per collected batch, on the whole batch (``PPOAgent.advantages``, as
    ``PPOAgent.update``), before it goes into the buffer the minibatches are drawn from; each optimization step is
    :meth:`PPOAgent.minibatch_step`. ``gamma`` / ``lmbda`` set the loss's reward GAE."""

    def __init__(self, *, agent: PPOAgent, hooks: Sequence[TrainerHookBase],
                 optimization_stepper: OptimizationStepper | None = None, resume: bool = True, gamma: float = 0.99,
                 lmbda: float = 0.95, **kwargs) -> None:
        for name in ("gae", "add_gae"):
            if kwargs.pop(name, None) not in (None, True):
                raise ValueError(f"LagrangianPPOTrainer computes its advantages with the agent (the loss's reward and "
                                 f"cost GAE); {name} cannot be set")
        agent.loss.make_value_estimator(gamma=gamma, lmbda=lmbda)
        super().__init__(loss_module=agent.loss, optimizer=None, gamma=gamma, lmbda=lmbda, add_gae=False, **kwargs)
        self.register_op("batch_process", self._advantages)
        self._finish_init(agent, optimization_stepper, hooks, resume)

    def _advantages(self, batch: TensorDictBase) -> None:
        self.agent.advantages(batch)


def _normalize_key(key):
    if isinstance(key, Sequence) and not isinstance(key, str):
        return tuple(key)
    return key


def _settings(node: Mapping | None, defaults: dict, where: str) -> dict:
    given = dict(node or {})
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known: {sorted(defaults)}")
    settings = {**defaults, **given}
    check_choice(f"{where}.constraint", settings["constraint"], _CONSTRAINTS)
    return settings


def _multiplier_hook(hooks) -> tuple[list, MultiplierUpdateHook]:
    hooks = list(hooks or [])
    for index, hook in enumerate(hooks):
        if not isinstance(hook, TrainerHookBase):
            raise TypeError(f"trainer hooks must be TrainerHookBase instances, got {type(hook).__name__} at index "
                            f"{index}")
    found = [hook for hook in hooks if isinstance(hook, MultiplierUpdateHook)]
    if len(found) > 1:
        raise ValueError(f"trainer hooks hold {len(found)} MultiplierUpdateHooks; the agent has one multiplier cadence")
    if not found:
        found = [MultiplierUpdateHook()]
        hooks.insert(0, found[0])  # a Lagrangian trainer always moves its multiplier
    return hooks, found[0]


def _build(kwargs: dict[str, Any], name: str) -> dict[str, Any]:
    """Resolve the partial entries (the collector), refuse the entries the agent replaces, normalise keys."""
    kwargs.pop("build_seed", None)  # already called: Hydra instantiates it first, before any module
    for entry, why in (("optimizer", "the agent builds its per-module Adam optimizers (trainer.agent.actor_lr, "
                                     "critic_lr, ...)"),
                       ("target_net_updater", "the agent's SoftUpdate (trainer.agent.tau) moves the targets every "
                                              "policy_delay-th update"),
                       ("lr_scheduler", "the agent's linear schedules (trainer.agent.*_lr_end) set the rates")):
        if kwargs.pop(entry, None) is not None:
            raise ValueError(f"trainer {name}: {entry} must be null ({why}); remove the {entry} entry")
    collector = kwargs["collector"]
    if not isinstance(collector, BaseCollector):
        collector = kwargs["collector"] = collector()
    if kwargs.get("total_frames") is None:
        kwargs["total_frames"] = collector.total_frames
    loss = kwargs["loss_module"]
    if not isinstance(loss, LossModule):
        raise TypeError("loss_module must be an instantiated loss (the Lagrangian losses take three networks: give "
                        f"them in the loss entry), got {type(loss).__name__}")
    if kwargs.get("save_trainer_file") is not None:
        kwargs["save_trainer_file"] = str(pathlib.Path(kwargs["save_trainer_file"]).expanduser())
        if kwargs.get("checkpoint") is None:  # torchrl.checkpoint: replay buffer and RNG states included
            kwargs["checkpoint"] = Checkpoint()
    for key in _KEY_ARGS:
        if key in kwargs:
            kwargs[key] = _normalize_key(kwargs[key])
    for key in ("create_env_fn", "actor_network", "critic_network"):  # TorchRL config fields with no use here
        kwargs.pop(key, None)
    return kwargs


def _rule(a: dict, hook: MultiplierUpdateHook, default_window: int) -> ActorRule:
    window = default_window if hook.cost_window is None else hook.cost_window
    return ActorRule(a["constraint"], float(a["rho0"]), bool(a["adaptive_rho"]),
                     (a["multiplier_lr"], a["multiplier_lr_end"]), hook.multiplier_cadence, window,
                     bool(a["normalize"]))


def _horizon(a: dict, kwargs: dict) -> int:
    return int(kwargs["total_frames"] if a["schedule_frames"] is None else a["schedule_frames"])


def _device(loss) -> torch.device:
    return next(loss.parameters()).device


def _trainer(cls, agent, hooks, kwargs: dict):
    """``cls(agent=agent, hooks=hooks, **kwargs)``; the collector is shut down when that fails."""
    try:
        return cls(agent=agent, hooks=hooks, **kwargs)
    except Exception:
        kwargs["collector"].shutdown()
        raise


def make_lagrangian_sac_trainer(*, agent: Mapping | None = None, hooks=None, **kwargs) -> LagrangianSACTrainer:
    """The ``trainer: lagrangian_sac`` entry: a :class:`~hcrl_torchrl.training.SACAgent` of the loss and replay
    buffer entries with ``agent``'s settings (defaults: conf/dsac_hlag.yaml's), in :class:`LagrangianSACTrainer`."""
    kwargs = _build(kwargs, "lagrangian_sac")
    a = _settings(agent, SAC_AGENT, "trainer.agent")
    hooks, hook = _multiplier_hook(hooks)
    replay_buffer = kwargs.pop("replay_buffer", None)
    if replay_buffer is None:
        raise ValueError("trainer lagrangian_sac needs a replay_buffer entry")
    collector, loss = kwargs["collector"], kwargs["loss_module"]
    settings = SACSettings((a["actor_lr"], a["actor_lr_end"]), (a["critic_lr"], a["critic_lr_end"]), a["alpha_lr"],
                           a["tau"], int(a["policy_delay"]), 1, int(getattr(collector, "init_random_frames", 0) or 0),
                           hook.warmup, _horizon(a, kwargs))
    sac = SACAgent(kwargs.pop("loss_module"), replay_buffer, settings, _rule(a, hook, 10), _device(loss))
    sac.cadence = hook.make_cadence(sac.loss, 10)
    return _trainer(LagrangianSACTrainer, sac, hooks, kwargs)


def make_lagrangian_ppo_trainer(*, agent: Mapping | None = None, hooks=None, **kwargs) -> LagrangianPPOTrainer:
    """The ``trainer: lagrangian_ppo`` entry: a :class:`~hcrl_torchrl.training.PPOAgent` of the loss entry with
    ``agent``'s settings (defaults: conf/ppo_hlag.yaml's), in :class:`LagrangianPPOTrainer`."""
    kwargs = _build(kwargs, "lagrangian_ppo")
    a = _settings(agent, PPO_AGENT, "trainer.agent")
    hooks, hook = _multiplier_hook(hooks)
    loss = kwargs["loss_module"]
    if not hasattr(loss, "compute_advantages"):
        raise TypeError(f"trainer lagrangian_ppo needs a LagrangianPPOLoss, got {type(loss).__name__}")
    replay_buffer = kwargs.get("replay_buffer")
    settings = PPOSettings((a["actor_lr"], a["actor_lr_end"]), (a["critic_lr"], a["critic_lr_end"]),
                           int(kwargs.get("num_epochs") or 1),
                           int(getattr(replay_buffer, "batch_size", None) or PPOSettings.minibatch_size),
                           _horizon(a, kwargs))
    ppo = PPOAgent(kwargs.pop("loss_module"), settings, _rule(a, hook, 0), _device(loss))
    ppo.cadence = hook.make_cadence(ppo.loss, 0)
    return _trainer(LagrangianPPOTrainer, ppo, hooks, kwargs)
