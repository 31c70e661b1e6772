"""Factories behind the config entries: the seed, the networks (sized from the env's specs), the prioritized
sampler and the harmonic optimizer."""

from __future__ import annotations

import functools
import logging
import random
from collections.abc import Callable, Iterable, Sequence

import numpy as np
import torch
from torch.optim import Optimizer

from ..modules import ACTIVATIONS, make_ppo_models, make_sac_models
from ..optim import HarmonicGradientOptimizerWrapper
from ..replay import prioritized_sampler as _prioritized_sampler
from ..replay import torchrl_segment_trees_load
from ..validation import check_choice

__all__ = ["env_dims", "make_harmonic_optimizer", "prioritized_sampler", "qvalue_model", "seed_everything",
           "tanh_normal_actor", "value_model"]

log = logging.getLogger(__name__)


def seed_everything(seed: int | None) -> int | None:
    """Seed Python's, NumPy's and torch's global generators (``None``: leave them). The trainer entries name it as
    their first key (``build_seed``), so Hydra calls it before it builds any network, buffer or collector."""
    if seed is not None:
        seed = int(seed)
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)
    return seed


@functools.lru_cache(maxsize=None)
def env_dims(name: str) -> tuple[int, int]:
    """(observation size, action size) of ``hcrl_torchrl.envs.make_env(name)``, read from its specs (the env is
    built once per name and closed)."""
    from ..envs import make_env

    env = make_env(name, num_envs=1)
    try:
        return int(env.observation_spec["observation"].shape[-1]), int(env.action_spec.shape[-1])
    finally:
        env.close()


def _dims(obs_dim, action_dim, env_name, what: str) -> tuple[int, int]:
    """The sizes given, the missing ones from ``env_name``'s specs; an error names what is missing."""
    if obs_dim is None or action_dim is None:
        if env_name is None:
            raise ValueError(f"{what}: obs_dim / action_dim are null and no env_name is given to read them from "
                             "(set env_name to a make_env id, e.g. ${training_env.base_env.name}, or both sizes)")
        env_obs, env_act = env_dims(str(env_name))
        obs_dim = env_obs if obs_dim is None else obs_dim
        action_dim = env_act if action_dim is None else action_dim
    return int(obs_dim), int(action_dim)


def _activation(name: str) -> type:
    check_choice("activation", name, tuple(ACTIVATIONS))
    return ACTIVATIONS[name]


def tanh_normal_actor(obs_dim: int | None = None, action_dim: int | None = None, *, env_name: str | None = None,
                      num_cells: Sequence[int] = (256, 256, 256), activation: str = "gelu", low: float = -1.0,
                      high: float = 1.0, obs_key: str = "observation"):
    """The paper's TanhNormal actor (``hcrl_torchrl.modules.make_sac_models``'s), writing ``action`` and its
    log-probability; SAC and PPO use the same one. A null size is read from ``env_name``'s specs."""
    obs_dim, action_dim = _dims(obs_dim, action_dim, env_name, "model hcrl_tanh_normal")
    return make_sac_models(obs_dim, action_dim, num_cells=tuple(num_cells), activation=_activation(activation),
                           low=low, high=high, obs_key=obs_key)[0]


def qvalue_model(obs_dim: int | None = None, action_dim: int | None = None, *, env_name: str | None = None,
                 critic: str = "dsac-t", cost: bool = False, num_cells: Sequence[int] = (256, 256, 256),
                 activation: str = "gelu", obs_key: str = "observation", num_costs: int = 1):
    """A reward (``cost=False``) or cost Q critic for ``LagrangianSACLoss``: Gaussian (a mean and a std) for
    ``critic="dsac-t"``, a plain Q for ``critic="sac"``; writes ``state_action_[cost_]value`` (and ``..._std``), one
    per cost component for the cost critic (``num_costs``). A null size is read from ``env_name``'s specs."""
    check_choice("critic", critic, ("dsac-t", "sac"))
    obs_dim, action_dim = _dims(obs_dim, action_dim, env_name, "model hcrl_qvalue")
    models = make_sac_models(obs_dim, action_dim, num_cells=tuple(num_cells), activation=_activation(activation),
                             distributional=critic == "dsac-t", obs_key=obs_key, num_costs=num_costs)
    return models[2] if cost else models[1]


def value_model(obs_dim: int | None = None, *, env_name: str | None = None, cost: bool = False,
                num_cells: Sequence[int] = (256, 256, 256), activation: str = "gelu", obs_key: str = "observation",
                num_costs: int = 1):
    """A state-value critic for ``LagrangianPPOLoss``: ``state_value`` or (``cost=True``) ``state_cost_value``, one
    per cost component (``num_costs``). A null ``obs_dim`` is read from ``env_name``'s specs."""
    obs_dim, _ = _dims(obs_dim, 1, env_name, "model hcrl_value")
    models = make_ppo_models(obs_dim, 1, num_cells=tuple(num_cells), activation=_activation(activation),
                             obs_key=obs_key, num_costs=num_costs)
    return models[2] if cost else models[1]


def prioritized_sampler(max_capacity: int, alpha: float | None = None, beta: float | None = None,
                        eps: float | None = None, reduction: str | None = None, **kwargs):
    """The ``sampler: hcrl_prioritized`` entry (and TorchRL's ``sampler: prioritized`` entry with this
    ``_target_``): TorchRL's PrioritizedSampler where its C++ segment trees load, else
    :class:`~hcrl_torchrl.replay.TensorPrioritizedSampler` (same rule in plain torch), the fallback logged with
    its reason. TorchRL's entry's nulls take the scripts' values (alpha 0.7, beta 0.5, eps 1e-8); ``reduction``
    other than null / ``"max"`` (TorchRL's default) is refused where the fallback is used."""
    alpha = 0.7 if alpha is None else alpha
    beta = 0.5 if beta is None else beta
    eps = 1e-8 if eps is None else eps
    if reduction is not None:
        kwargs["reduction"] = reduction
    if not torchrl_segment_trees_load():
        if kwargs.pop("reduction", "max") != "max":
            raise ValueError(f"sampler reduction={reduction!r}: TorchRL's PrioritizedSampler cannot be built here "
                             "(its C++ extension torchrl._torchrl, which holds SumSegmentTreeFp32, does not load) "
                             "and the fallback TensorPrioritizedSampler keeps the max priority only (reduction: max)")
        log.warning("TorchRL's C++ extension torchrl._torchrl (SumSegmentTreeFp32 / MinSegmentTreeFp32) does not "
                    "load: prioritized replay uses hcrl_torchrl.replay.TensorPrioritizedSampler (the same "
                    "proportional rule in plain torch)")
    return _prioritized_sampler(int(max_capacity), float(alpha), float(beta), float(eps), **kwargs)


class _LossesRequired(HarmonicGradientOptimizerWrapper):
    """The ``optimizer: harmonic`` entry's wrapper: a ``step()`` without the loss TensorDict (TorchRL's plain
    trainers' OptimizerHook / DefaultOptimizationStepper after ``sum(losses).backward()``) raises instead of
    stepping the inner optimizer on the plain Lagrangian gradient."""

    def step(self, loss_td=None, **kwargs):
        if loss_td is None:
            raise RuntimeError(
                "optimizer: harmonic was stepped without its losses (optimizer.step() with no loss TensorDict): "
                "TorchRL's plain trainers (trainer: sac / ppo) back-propagate the summed loss and step on it, which "
                "is the Lagrangian step, not the harmonic one. Use trainer: lagrangian_sac / lagrangian_ppo "
                "(hcrl_torchrl, with constraint: hlag), whose agent makes the harmonic step, and drop the "
                "optimizer entry")
        return super().step(loss_td, **kwargs)


def make_harmonic_optimizer(params: Iterable[torch.Tensor] | Iterable[dict], *,
                            optimizer: Callable[..., Optimizer] | Optimizer, rho0: float = 0.9,
                            adaptive_rho: bool = True, nonfinite: str = "raise",
                            backward: str = "auto") -> HarmonicGradientOptimizerWrapper:
    """A :class:`~hcrl_torchrl.HarmonicGradientOptimizerWrapper` around ``optimizer(params)``, for a loop of your
    own that calls ``step(loss_td)`` (set ``reward_key`` / ``cost_key`` from ``loss.harmonic_keys``).

    ``optimizer`` is the inner optimizer as a partial taking the parameters (a config's nested ``optimizer`` entry,
    e.g. TorchRL's ``optimizer: adam``). ``step()`` without the loss TensorDict raises (TorchRL's plain trainers
    step that way: they would train the Lagrangian method under the harmonic name); the trainer entries
    ``lagrangian_sac`` / ``lagrangian_ppo`` take no optimizer entry: their agent builds its own.
    """
    if isinstance(optimizer, HarmonicGradientOptimizerWrapper):
        raise TypeError("the inner optimizer is already a HarmonicGradientOptimizerWrapper")
    inner = optimizer if isinstance(optimizer, Optimizer) else optimizer(params=list(params))
    return _LossesRequired(inner, rho0=rho0, adaptive_rho=adaptive_rho, nonfinite=nonfinite, backward=backward)
