"""Factories behind the config entries: the networks, the harmonic optimizer and the env."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import torch
from torch.optim import Optimizer

from ..modules import ACTIVATIONS, make_ppo_models, make_sac_models
from ..optim import HarmonicGradientOptimizerWrapper
from ..validation import check_choice

__all__ = ["make_harmonic_optimizer", "qvalue_model", "tanh_normal_actor", "value_model"]


def _activation(name: str) -> type:
    check_choice("activation", name, tuple(ACTIVATIONS))
    return ACTIVATIONS[name]


def tanh_normal_actor(obs_dim: int, action_dim: int, *, num_cells: Sequence[int] = (256, 256, 256),
                      activation: str = "gelu", low: float = -1.0, high: float = 1.0, obs_key: str = "observation"):
    """The paper's TanhNormal actor (``hcrl_torchrl.modules.make_sac_models``'s), writing ``action`` and its
    log-probability; SAC and PPO use the same one."""
    return make_sac_models(int(obs_dim), int(action_dim), num_cells=tuple(num_cells), activation=_activation(activation),
                           low=low, high=high, obs_key=obs_key)[0]


def qvalue_model(obs_dim: int, action_dim: int, *, critic: str = "dsac-t", cost: bool = False,
                 num_cells: Sequence[int] = (256, 256, 256), activation: str = "gelu", obs_key: str = "observation"):
    """A reward (``cost=False``) or cost Q critic for ``LagrangianSACLoss``: Gaussian (a mean and a std) for
    ``critic="dsac-t"``, a plain Q for ``critic="sac"``; writes ``state_action_[cost_]value`` (and ``..._std``)."""
    check_choice("critic", critic, ("dsac-t", "sac"))
    models = make_sac_models(int(obs_dim), int(action_dim), num_cells=tuple(num_cells),
                             activation=_activation(activation), distributional=critic == "dsac-t", obs_key=obs_key)
    return models[2] if cost else models[1]


def value_model(obs_dim: int, *, cost: bool = False, num_cells: Sequence[int] = (256, 256, 256),
                activation: str = "gelu", obs_key: str = "observation"):
    """A state-value critic for ``LagrangianPPOLoss``: ``state_value`` or (``cost=True``) ``state_cost_value``."""
    models = make_ppo_models(int(obs_dim), 1, num_cells=tuple(num_cells), activation=_activation(activation),
                             obs_key=obs_key)
    return models[2] if cost else models[1]


def make_harmonic_optimizer(params: Iterable[torch.Tensor] | Iterable[dict], *,
                            optimizer: Callable[..., Optimizer] | Optimizer, rho0: float = 0.9,
                            adaptive_rho: bool = True, nonfinite: str = "raise",
                            backward: str = "auto") -> HarmonicGradientOptimizerWrapper:
    """A :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper` around ``optimizer(params)``.

    ``optimizer`` is the inner optimizer as a partial taking the parameters (a config's nested ``optimizer`` entry,
    e.g. TorchRL's ``optimizer: adam``). TorchRL's trainer factories call ``optimizer(params=loss.parameters())``:
    the inner optimizer holds every parameter of the loss and the one step moves them all; the harmonic step only
    touches the parameters the two actor objectives reach (the actor). The reward and cost keys are set by
    :class:`~hcrl_torchrl.trainers.HarmonicOptimizationStepper` from the loss.
    """
    if isinstance(optimizer, HarmonicGradientOptimizerWrapper):
        raise TypeError("the inner optimizer is already a HarmonicGradientOptimizerWrapper")
    inner = optimizer if isinstance(optimizer, Optimizer) else optimizer(params=list(params))
    return HarmonicGradientOptimizerWrapper(inner, rho0=rho0, adaptive_rho=adaptive_rho, nonfinite=nonfinite,
                                            backward=backward)
