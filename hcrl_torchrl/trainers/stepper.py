"""``HarmonicOptimizationStepper``: TorchRL's Trainer step with the harmonic actor update (or the Lagrangian one)."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.trainers import DefaultOptimizationStepper

from ..optim import HarmonicGradientOptimizerWrapper
from ..validation import check_bool

__all__ = ["HarmonicOptimizationStepper"]

# the wrapper's diagnostics that go into the logged loss TensorDict, as harmonic_<name>
_STATS = ("cos", "alpha", "rho", "norm_ratio")


class HarmonicOptimizationStepper(DefaultOptimizationStepper):
    """One optimizer step per sub-batch, the actor's gradient being the harmonic one (``harmonic=True``) or the
    plain Lagrangian one (``harmonic=False``).

    ``harmonic=False`` is TorchRL's :class:`~torchrl.trainers.DefaultOptimizationStepper` unchanged: the sum of
    every ``loss_*`` entry is back-propagated (for ``LagrangianSACLoss`` / ``LagrangianPPOLoss`` that sum is the
    Lagrangian, the cost objective weighted by lambda through the penalty entry), gradients are clipped as the
    trainer says, one ``trainer.optimizer.step()``.

    ``harmonic=True``: every ``loss_*`` entry except the reward objectives and the penalty is back-propagated as
    usual (critics, cost critics, temperature), then ``trainer.optimizer.backward(loss_td)`` (a
    :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper`, the ``optimizer: harmonic`` entry) adds the harmonic
    step h of (g_r, g_c, lambda) to the actor's ``.grad``; then the same clipping and ONE optimizer step over all
    parameters. The wrapper's keys are set from the loss's ``harmonic_keys`` when the stepper is registered.
    The wrapper's ``last_stats`` are added to the returned losses as ``harmonic_cos``, ``harmonic_alpha``,
    ``harmonic_rho`` and ``harmonic_norm_ratio``, so that the Trainer logs them with the losses.
    """

    def __init__(self, harmonic: bool = True) -> None:
        super().__init__(loss_components=None)
        check_bool("harmonic", harmonic)
        self.harmonic = harmonic
        self._skip: set[str] = set()

    def register(self, trainer, name: str = "optimization_stepper") -> None:
        super().register(trainer, name)
        if self.harmonic:
            self._configure(trainer.loss_module, trainer.optimizer)

    def _configure(self, loss, optimizer) -> None:
        """Check the optimizer and point the wrapper at the loss's reward and cost entries."""
        if not isinstance(optimizer, HarmonicGradientOptimizerWrapper):
            raise TypeError(
                "harmonic=True needs the trainer's optimizer to be a HarmonicGradientOptimizerWrapper (the "
                f"'optimizer: harmonic' config entry), got {type(optimizer).__name__}; with harmonic=False "
                "(constraint=lag) any optimizer works"
            )
        # the loss declares its roles (LagrangianMixin): the wrapper's keys and the actor's loss_* entries
        try:
            wrapper_keys, actor_keys = loss.harmonic_keys, loss.actor_loss_keys
        except AttributeError:
            raise TypeError(f"{type(loss).__name__} does not declare harmonic_keys / actor_loss_keys: "
                            "HarmonicOptimizationStepper needs a loss that names its reward, cost and penalty "
                            "entries (LagrangianSACLoss, LagrangianPPOLoss)") from None
        optimizer.reward_key = wrapper_keys["reward_key"]
        optimizer.cost_key = wrapper_keys["cost_key"]
        self._skip = set(actor_keys)

    def step(self, trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        if not self.harmonic:
            return super().step(trainer, sub_batch)
        if not self._skip:  # used without register (e.g. by hand): configure from the trainer now
            self._configure(trainer.loss_module, trainer.optimizer)
        losses_td = trainer.compute_loss(sub_batch)
        others = [value for key, value in losses_td.items()
                  if isinstance(key, str) and key.startswith("loss") and key not in self._skip]
        if others:
            sum(others).backward()
        optimizer = trainer.optimizer
        optimizer.backward(losses_td)
        grad_norm = self._compute_and_clip_grad_norm(optimizer, trainer.clip_grad_norm, trainer.clip_norm)
        losses_td["grad_norm"] = torch.tensor(grad_norm)
        for name in _STATS:
            value = optimizer.last_stats.get(name)
            if value is not None:
                losses_td[f"harmonic_{name}"] = value.to(torch.float32)
        optimizer.step()
        optimizer.zero_grad()
        return losses_td.detach()

    def state_dict(self) -> dict[str, Any]:
        return {"harmonic": self.harmonic}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if "harmonic" in state_dict and bool(state_dict["harmonic"]) != self.harmonic:
            raise ValueError(f"the checkpoint was written with harmonic={state_dict['harmonic']}, this stepper has "
                             f"harmonic={self.harmonic}")
