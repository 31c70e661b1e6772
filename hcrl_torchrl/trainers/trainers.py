"""TorchRL Trainers for DSAC-HLag / PPO-HLag: TorchRL's SACTrainer and PPOTrainer with the harmonic stepper, the
multiplier hook and, for PPO, the reward and cost GAE on the whole batch; and their config factories."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.collectors import BaseCollector
from torchrl.objectives.common import LossModule
from torchrl.objectives.utils import TargetNetUpdater
from torchrl.trainers import OptimizationStepper, TrainerHookBase
from torchrl.trainers.algorithms import PPOTrainer, SACTrainer

from .hooks import MultiplierUpdateHook
from .stepper import HarmonicOptimizationStepper

__all__ = ["LagrangianPPOTrainer", "LagrangianSACTrainer", "make_lagrangian_ppo_trainer",
           "make_lagrangian_sac_trainer"]

_KEY_ARGS = ("done_key", "terminated_key", "reward_key", "episode_reward_key", "action_key", "observation_key")


class _LagrangianTrainerMixin:
    """What both trainers add to TorchRL's: the optimization stepper (SACTrainer and PPOTrainer take none), the
    multiplier hook and the collector's policy synchronised with the loss's actor before the first batch."""

    def _finish_init(self, optimization_stepper, hooks) -> None:
        stepper = HarmonicOptimizationStepper() if optimization_stepper is None else optimization_stepper
        if not isinstance(stepper, OptimizationStepper):
            raise TypeError(f"optimization_stepper must be a torchrl OptimizationStepper, got {type(stepper).__name__}")
        # Trainer.__init__ registered an OptimizerHook (no stepper was given to it): with a stepper it never runs
        self._optimizer_ops.clear()
        self._modules.pop("optimizer", None)
        self.optimization_stepper = stepper
        stepper.register(self, name="optimization_stepper")
        hooks = list(hooks or [])
        for index, hook in enumerate(hooks):
            if not isinstance(hook, TrainerHookBase):
                raise TypeError(f"trainer hooks must be TrainerHookBase instances, got {type(hook).__name__} at "
                                f"index {index}")
        if not any(isinstance(hook, MultiplierUpdateHook) for hook in hooks):
            hooks.insert(0, MultiplierUpdateHook())  # a Lagrangian trainer always moves its multiplier
        for hook in hooks:
            hook.register(self)
        # Hydra builds the collector's policy and the loss's actor as two modules: same weights from the start
        # (TorchRL's UpdateWeights hook syncs them only after the first batch's optimisation)
        self.collector.update_policy_weights_(TensorDict.from_module(self.loss_module.actor_network))


class LagrangianSACTrainer(_LagrangianTrainerMixin, SACTrainer):
    """TorchRL's :class:`~torchrl.trainers.algorithms.SACTrainer` (replay buffer, target updates, weight sync,
    logging) for :class:`~hcrl_torchrl.LagrangianSACLoss`, stepping with ``optimization_stepper`` (default
    :class:`HarmonicOptimizationStepper`) and registering ``hooks`` (a :class:`MultiplierUpdateHook` is added
    when none is given)."""

    def __init__(self, *, optimization_stepper: OptimizationStepper | None = None,
                 hooks: list[TrainerHookBase] | None = None, **kwargs) -> None:
        super().__init__(**kwargs)
        self._finish_init(optimization_stepper, hooks)


class LagrangianPPOTrainer(_LagrangianTrainerMixin, PPOTrainer):
    """TorchRL's :class:`~torchrl.trainers.algorithms.PPOTrainer` for :class:`~hcrl_torchrl.LagrangianPPOLoss`.

    The advantage pass is ``loss_module.compute_advantages``: the reward and the cost GAE on the whole collected
    batch, at each epoch before the batch goes into the buffer and is split into minibatches (PPOTrainer's own
    GAE computes the reward advantage only, and the loss refuses a minibatch without the cost one). ``gamma`` and
    ``lmbda`` set the loss's reward GAE (the cost GAE has the loss's ``cost_gamma`` / ``cost_lmbda``).
    """

    def __init__(self, *, loss_module, optimization_stepper: OptimizationStepper | None = None,
                 hooks: list[TrainerHookBase] | None = None, gamma: float = 0.99, lmbda: float = 0.95,
                 **kwargs) -> None:
        for name in ("gae", "add_gae"):
            if kwargs.pop(name, None) not in (None, True):
                raise ValueError(f"LagrangianPPOTrainer computes its advantages with loss.compute_advantages; "
                                 f"{name} cannot be set")
        if not hasattr(loss_module, "compute_advantages"):
            raise TypeError(f"LagrangianPPOTrainer needs a LagrangianPPOLoss, got {type(loss_module).__name__}")
        loss_module.make_value_estimator(gamma=gamma, lmbda=lmbda)
        super().__init__(loss_module=loss_module, gamma=gamma, lmbda=lmbda, add_gae=True,
                         gae=loss_module.compute_advantages, **kwargs)
        self._finish_init(optimization_stepper, hooks)


def _normalize_key(key):
    if isinstance(key, Sequence) and not isinstance(key, str):
        return tuple(key)
    return key


def _build(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Resolve the partial entries of a config (collector, optimizer, target updater), as TorchRL's factories do."""
    collector = kwargs["collector"]
    if not isinstance(collector, BaseCollector):
        collector = kwargs["collector"] = collector()
    if kwargs.get("total_frames") is None:
        kwargs["total_frames"] = collector.total_frames
    loss = kwargs["loss_module"]
    if not isinstance(loss, LossModule):
        raise TypeError("loss_module must be an instantiated loss (the Lagrangian losses take three networks: give "
                        f"them in the loss entry), got {type(loss).__name__}")
    optimizer = kwargs.get("optimizer")
    if optimizer is not None and not isinstance(optimizer, torch.optim.Optimizer):
        kwargs["optimizer"] = optimizer(params=loss.parameters())
    updater = kwargs.get("target_net_updater")
    if updater is not None and not isinstance(updater, TargetNetUpdater):
        kwargs["target_net_updater"] = updater(loss)
    lr_scheduler = kwargs.get("lr_scheduler")
    if lr_scheduler is not None and not isinstance(lr_scheduler, torch.optim.lr_scheduler.LRScheduler):
        kwargs["lr_scheduler"] = lr_scheduler(kwargs["optimizer"])
    for name in _KEY_ARGS:
        if name in kwargs:
            kwargs[name] = _normalize_key(kwargs[name])
    for name in ("create_env_fn", "actor_network", "critic_network"):  # TorchRL config fields with no use here
        kwargs.pop(name, None)
    return kwargs


def make_lagrangian_sac_trainer(**kwargs) -> LagrangianSACTrainer:
    """The ``trainer: lagrangian_sac`` entry: :class:`LagrangianSACTrainer` from config values (partials resolved)."""
    return LagrangianSACTrainer(**_build(kwargs))


def make_lagrangian_ppo_trainer(**kwargs) -> LagrangianPPOTrainer:
    """The ``trainer: lagrangian_ppo`` entry: :class:`LagrangianPPOTrainer` from config values (partials resolved)."""
    return LagrangianPPOTrainer(**_build(kwargs))
