"""``HarmonicGradientOptimizerWrapper``: step any torch optimizer along the harmonic gradient.

The step itself is :func:`hcrl_torchrl.backward.harmonic_backward` (both gradients, the solve, the write into
``.grad``). This module adds what a training loop needs around it, each piece with one job:

* :class:`LossKeys`: reads the reward loss, the cost loss and the multiplier from a loss TensorDict (or any
  mapping) by key, summing a list of keys, accepting the pre-0.2 cost-objective names with a warning;
* :class:`HarmonicGradientOptimizerWrapper`: the optimizer protocol by composition around the inner optimizer
  (its ``param_groups``, ``state`` and ``defaults`` are the inner optimizer's own objects), so LR schedulers,
  checkpoints, ``GradScaler.step`` and TorchRL's ``group_optimizers`` (through ``.optimizer``) work;
  ``backward(loss_td)`` adds ``h`` to ``.grad`` (autograd's accumulate semantics, like ``torchjd.backward``),
  ``step(loss_td)`` is ``backward(loss_td)`` followed by the inner optimizer's step.
"""

from __future__ import annotations

import warnings
import weakref
from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor
from torch.optim import Optimizer

from . import stepwatch
from .backward import Names, ObjectiveGradients, SkipNonFinite, harmonic_backward, nonfinite_policy
from .harmonic import check_rho
from .validation import check_bool

__all__ = ["HarmonicGradientOptimizerWrapper", "LossKeys"]

# the unscaled cost objectives' names before the losses followed TorchRL's loss_* convention (0.1.x), and back:
# a key missing from the loss mapping is looked up under its other name, with a DeprecationWarning
_RENAMED = {"loss_actor_cost": "actor_cost", "loss_objective_cost": "objective_cost"}
_RENAMED.update({new: old for old, new in list(_RENAMED.items())})


class LossKeys:
    """Where the harmonic step's three inputs are in a loss mapping: the reward loss ``reward`` and the
    unscaled cost loss ``cost`` (a key, or a non-empty *list* of keys whose entries are summed, e.g.
    ``["loss_objective", "loss_entropy"]`` puts PPO's entropy bonus into g_r; a tuple is one nested key) and the
    multiplier ``multiplier``. :meth:`read` returns the three tensors; :meth:`names` says how error messages
    name them (the entry actually read, under a deprecated name too)."""

    def __init__(self, reward: Any = "loss_actor", cost: Any = "actor_cost", multiplier: Any = "lagrange") -> None:
        for name, key in (("reward_key", reward), ("cost_key", cost)):
            if isinstance(key, list) and not key:
                raise ValueError(f"{name} must be a key or a non-empty list of keys, got []")
        self.reward, self.cost, self.multiplier = reward, cost, multiplier
        self._read_as: dict = {}
        self._names: tuple[dict, Names] | None = None

    def __repr__(self) -> str:
        return f"({self.reward!r}, {self.cost!r}, {self.multiplier!r})"

    def read(self, loss_td: Mapping) -> tuple[Tensor, Tensor, Tensor]:
        if callable(loss_td) or not isinstance(loss_td, Mapping) and not hasattr(loss_td, "keys"):
            raise TypeError(
                "HarmonicGradientOptimizerWrapper.backward takes the loss TensorDict (or a mapping) holding the "
                f"reward loss, the cost loss and the multiplier, got {type(loss_td).__name__}"
            )
        return (self._loss(loss_td, "reward", self.reward), self._loss(loss_td, "cost", self.cost, vector=True),
                self._scalar(loss_td, "multiplier", self.multiplier, vector=True))

    def names(self) -> Names:
        """Built once per set of entries read (not per step: only an error message reads it)."""
        if self._names is None or self._names[0] != self._read_as:
            read_as = lambda key: self._read_as.get(key, key) if isinstance(key, str) else key  # noqa: E731
            self._names = (dict(self._read_as), Names(f"reward loss {read_as(self.reward)!r}",
                                                      f"cost loss {read_as(self.cost)!r}",
                                                      f"multiplier {self.multiplier!r}"))
        return self._names[1]

    def _loss(self, loss_td: Mapping, role: str, key, vector: bool = False) -> Tensor:
        """The ``role`` loss: the entry ``key``, or the sum of the entries of a list of keys."""
        total = None
        for k in key if isinstance(key, list) else [key]:
            value = self._scalar(loss_td, f"{role} loss", k, vector)
            if value.grad_fn is None:
                raise ValueError(
                    f"the {role} loss {k!r} does not require grad: compute it with autograd enabled "
                    "from the wrapped optimizer's parameters"
                )
            if total is not None and value.shape != total.shape:
                raise ValueError(f"the {role} losses {key!r} to be summed have different shapes: "
                                 f"{tuple(total.shape)} and {tuple(value.shape)} (at {k!r})")
            total = value if total is None else total + value
        return total

    def _scalar(self, loss_td: Mapping, role: str, key, vector: bool = False) -> Tensor:
        """The entry ``key``: a scalar (reshaped to 0-d), or with ``vector`` a 1-d tensor of K entries (K costs)."""
        try:
            value = loss_td[key]
        except KeyError:
            keys = list(loss_td.keys())
            other = _RENAMED.get(key) if isinstance(key, str) else None
            if other is None or other not in keys:
                raise KeyError(f"the {role} key {key!r} is not in the loss mapping; its keys are {keys}") from None
            warnings.warn(f"the {role} key {key!r} is not in the loss mapping; reading {other!r}, its name "
                          f"{'before' if other.startswith('loss_') else 'since'} the losses' loss_* entries became the "
                          "plain Lagrangian terms (the unscaled cost objective has no loss_ prefix now: 'actor_cost', "
                          "'objective_cost'); the old names are accepted until the next release",
                          DeprecationWarning, stacklevel=5)
            value = loss_td[other]
            self._read_as[key] = other  # error messages name the entry that was read
        if isinstance(value, Tensor) and value.numel() == 1:
            return value.reshape(())
        if vector and isinstance(value, Tensor) and value.dim() == 1:
            return value  # K cost losses, or their K multipliers
        shape = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
        raise ValueError(f"the {role} {key!r} must be a scalar tensor{' or a vector (K,)' if vector else ''}, got "
                         f"{shape}")


class HarmonicGradientOptimizerWrapper(Optimizer):
    """Wrap a torch optimizer so that each step follows HCRL's harmonic gradient (paper Eq. 1, Alg. 1).

    ``backward(loss_td)`` reads the reward loss ``loss_td[reward_key]``, the unscaled cost loss
    ``loss_td[cost_key]`` and the multiplier ``loss_td[multiplier_key]`` (a TensorDict or any mapping; a
    *list* of keys for ``reward_key`` or ``cost_key`` sums those losses, e.g.
    ``reward_key=["loss_objective", "loss_entropy"]`` puts PPO's entropy bonus into g_r; a tuple is one
    nested key), computes both gradients with respect to the wrapped optimizer's parameters, and

    * harmonises them globally over the parameters that both losses reach (the paper's ``h`` lives in the
      whole policy-parameter space): one Gram matrix, one closed-form solve, ``h = w_r g_r + w_c g_c``;
    * gives a parameter reached by one loss only its nominal gradient (``g_r`` or ``lambda g_c``);
    * **adds** the result to ``.grad`` (autograd's accumulate semantics: a gradient another loss already
      put there survives; the caller zeroes, as with any optimizer).

    **K constraints**: ``loss_td[cost_key]`` may hold a vector of K cost losses (shape ``(K,)``, as
    ``LagrangianPPOLoss`` writes ``objective_cost`` for a multiplier of shape ``(K,)``), with
    ``loss_td[multiplier_key]`` of shape ``(K,)``; the step is then the exact K-constraint harmonic step, one
    global solve (:func:`~hcrl_torchrl.backward.harmonic_backward` says which parameters it covers), and
    ``last_stats`` holds vectors (see below). A scalar cost and a scalar multiplier are the one-constraint step,
    unchanged. A list of cost keys still means their *sum* (one cost).

    ``step(loss_td)`` is ``backward(loss_td)`` then the wrapped optimizer's step; ``step()`` alone steps the
    wrapped optimizer on the current ``.grad``. In a TorchRL script the wrapper's ``optimizer`` (the inner
    one) can join ``torchrl.objectives.group_optimizers`` with the critics' optimizers: all losses backward
    (the actor through ``harmonic.backward(loss_td)``), then one ``optimizer.step()``. Every backward must
    come before any step: stepping the critics first modifies weights that the actor's graph saved, which
    raises a ``RuntimeError`` saying so.

    ``rho`` is ``rho0 * sin(phi / 2)`` (paper App. B.4) when ``adaptive_rho`` else ``rho0``. After the step no
    autograd graph is kept alive by the wrapper: the losses' graphs are freed by the last backward.

    The wrapper is an :class:`~torch.optim.Optimizer`: ``param_groups``, ``state``, ``defaults``,
    ``state_dict``, ``load_state_dict``, ``zero_grad`` and ``add_param_group`` are the wrapped optimizer's, so
    LR schedulers and checkpointing work on it directly. ``step()`` without a loss mapping steps the inner
    optimizer on the current ``.grad`` (that is what ``GradScaler.step(wrapper)`` calls).

    Args:
        optimizer: any ``torch.optim.Optimizer``.
        reward_key, cost_key: key of the reward loss / cost loss, or a list of keys whose losses are summed.
        multiplier_key: key of the multiplier lambda (a scalar >= 0, or shape (K,) with K cost losses).
        rho0: trust-region factor in ``[0, 1)`` (paper default 0.9).
        adaptive_rho: use ``rho0 * sin(phi / 2)`` (bool; strings are rejected).
        nonfinite: ``"raise"`` (default) raises ``FloatingPointError`` naming the non-finite loss, before
            any ``.grad`` is written; ``"skip"`` leaves ``.grad`` untouched (and, in ``step``, the parameters:
            no step is taken) and counts the step in ``skipped_steps``. Either costs one host read of a flag per step. With a ``grad_scaler`` the
            scaler's own inf check decides instead and no flag is read.
        backward: how the two gradients are computed. ``"batched"``: one backward over both losses with
            ``is_grads_batched`` (vmap), falling back to sequential with a warning on the first step if vmap
            cannot handle the graph; ``"sequential"``: two backward passes, the second one over both
            graphs with an undefined seed for the reward loss, which frees its saved tensors without
            differentiating the reward-only part again; ``"auto"``
            (default) is sequential on the CPU, where it measures faster, and batched on accelerators.

    Attributes:
        last_stats: dict of 0-d tensors from the last harmonised step, read without a host sync: ``alpha``
            (a*), ``cos`` (cos(g_r, g_c)), ``rho``, ``norm_ratio`` (||h|| / ||g_hat||), ``dot_r``
            (<g_r, h>), ``dot_c`` (<g_c, h>), ``finite``. With K cost losses: ``weights`` and ``alpha`` (K + 1,
            reward first: h = w_r g_r + sum_k w_k g_k and the dual weights), ``cos``, ``dot_c`` and
            ``lambda_eff`` (K: cos(g_r, g_k), <g_k, h>, w_k / w_r), ``rho``, ``norm_ratio``, ``dot_r``, ``value``
            (min_i <g_i, h>) and ``finite``.

    Example:
        >>> net = torch.nn.Linear(3, 1)
        >>> opt = HarmonicGradientOptimizerWrapper(torch.optim.Adam(net.parameters(), lr=1e-3))
        >>> x = torch.randn(8, 3)
        >>> losses = {"loss_actor": net(x).mean(), "actor_cost": (net(x) ** 2).mean(),
        ...           "lagrange": torch.tensor(0.5)}
        >>> opt.zero_grad()
        >>> opt.backward(losses)   # h added to .grad; True unless a non-finite step was skipped
        True
        >>> opt.step()             # the inner Adam step (or, in one call: opt.step(losses))
        >>> sorted(opt.last_stats)[:3]
        ['alpha', 'cos', 'dot_c']
    """

    def __init__(
        self,
        optimizer: Optimizer,
        *,
        reward_key: Any = "loss_actor",
        cost_key: Any = "actor_cost",
        multiplier_key: Any = "lagrange",
        rho0: float = 0.9,
        adaptive_rho: bool = True,
        nonfinite: str = "raise",
        backward: str = "auto",
    ) -> None:
        if not isinstance(optimizer, Optimizer):
            raise TypeError(f"optimizer must be a torch.optim.Optimizer, got {type(optimizer).__name__}")
        if isinstance(optimizer, HarmonicGradientOptimizerWrapper):
            raise TypeError("optimizer is already a HarmonicGradientOptimizerWrapper; wrap the inner optimizer once")
        check_rho(rho0, "rho0")
        check_bool("adaptive_rho", adaptive_rho)
        self.keys = LossKeys(reward_key, cost_key, multiplier_key)
        self.policy = nonfinite_policy(nonfinite)
        self.gradients = ObjectiveGradients(backward)
        self.optimizer = optimizer
        self.rho0 = float(rho0)
        self.adaptive_rho = adaptive_rho
        self.nonfinite = nonfinite
        self.last_stats: dict[str, Tensor] = {}
        self._written: list | None = None  # what the last backward wrote, until the next one checks it was used

    # --- the optimizer protocol: the inner optimizer's -------------------------------------------------
    # An Optimizer by composition: Optimizer.__init__ is not run, as it would build param groups and a state of
    # the wrapper's own beside the inner optimizer's; every part of the protocol is the inner optimizer's
    # (read live, so a load_state_dict on either is seen by both), its hooks included: a step hook registered
    # here runs around the inner optimizer's step, i.e. the step that moves the parameters.
    @property
    def param_groups(self) -> list[dict[str, Any]]:
        return self.optimizer.param_groups

    @property
    def state(self):
        return self.optimizer.state

    @property
    def defaults(self) -> dict[str, Any]:
        return self.optimizer.defaults

    def register_step_pre_hook(self, hook):
        return self.optimizer.register_step_pre_hook(hook)

    def register_step_post_hook(self, hook):
        return self.optimizer.register_step_post_hook(hook)

    def register_state_dict_pre_hook(self, hook, prepend: bool = False):
        return self.optimizer.register_state_dict_pre_hook(hook, prepend=prepend)

    def register_state_dict_post_hook(self, hook, prepend: bool = False):
        return self.optimizer.register_state_dict_post_hook(hook, prepend=prepend)

    def register_load_state_dict_pre_hook(self, hook, prepend: bool = False):
        return self.optimizer.register_load_state_dict_pre_hook(hook, prepend=prepend)

    def register_load_state_dict_post_hook(self, hook, prepend: bool = False):
        return self.optimizer.register_load_state_dict_post_hook(hook, prepend=prepend)

    def state_dict(self) -> dict[str, Any]:
        return self.optimizer.state_dict()

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state_dict)

    def zero_grad(self, set_to_none: bool = True) -> None:
        self.optimizer.zero_grad(set_to_none=set_to_none)

    def add_param_group(self, param_group: dict[str, Any]) -> None:
        self.optimizer.add_param_group(param_group)

    def __getstate__(self) -> dict[str, Any]:
        # not this step's weak references, nor the step counter an LR scheduler patches onto the instance
        # (a scheduler is pickled with its own state; torch's optimizers drop it too)
        return {k: v for k, v in self.__dict__.items() if k != "step"} | {"_written": None}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)  # (not Optimizer.__setstate__: nothing of the wrapper's own to restore)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(rho0={self.rho0}, adaptive_rho={self.adaptive_rho}, "
            f"keys={self.keys!r}, optimizer={self.optimizer!r})"
        )

    # the keys, readable and settable one at a time (TorchRL's Trainer stepper points them at its loss's entries)
    @property
    def reward_key(self):
        return self.keys.reward

    @reward_key.setter
    def reward_key(self, key) -> None:
        self.keys = LossKeys(key, self.keys.cost, self.keys.multiplier)

    @property
    def cost_key(self):
        return self.keys.cost

    @cost_key.setter
    def cost_key(self, key) -> None:
        self.keys = LossKeys(self.keys.reward, key, self.keys.multiplier)

    @property
    def multiplier_key(self):
        return self.keys.multiplier

    @multiplier_key.setter
    def multiplier_key(self, key) -> None:
        self.keys = LossKeys(self.keys.reward, self.keys.cost, key)

    @property
    def backward_mode(self) -> str:
        return self.gradients.mode

    @property
    def skipped_steps(self) -> int:
        """Steps skipped by ``nonfinite="skip"``."""
        return self.policy.skipped if isinstance(self.policy, SkipNonFinite) else 0

    # --- the step ------------------------------------------------------------------------------------
    @torch.compiler.disable
    def backward(self, loss_td: Mapping, *, grad_scaler=None) -> bool:
        """Harmonise the two losses' gradients and **add** the result to ``.grad``; no optimizer step.

        Returns ``False`` when the step was skipped (``nonfinite="skip"`` and something non-finite), else
        ``True``. With a ``torch.amp.GradScaler`` the losses are scaled before the backward, like the caller's
        other ``scaler.scale(loss).backward()`` calls, and ``scaler.step(optimizer)`` unscales the sum; a joint
        scaling of ``(g_r, g_c)`` leaves the harmonic direction unchanged, so this is exact.
        """
        loss_r, loss_c, multiplier = self.keys.read(loss_td)
        self._check_consumed()
        params = [p for group in self.param_groups for p in group["params"]]
        result = harmonic_backward(loss_r, loss_c, multiplier, params, rho0=self.rho0, adaptive=self.adaptive_rho,
                                   gradients=self.gradients, nonfinite=self.policy, grad_scaler=grad_scaler,
                                   names=self.keys.names())
        self.last_stats = result.stats
        if result.written and grad_scaler is None:  # (a scaler may skip a step on purpose: nothing to watch then)
            holding = [p for p in params if p.requires_grad and p.grad is not None]
            stepwatch.watch(holding)
            self._written = [(p, stepwatch.steps_of(p), weakref.ref(p.grad)) for p in holding]
        return result.written

    def _check_consumed(self) -> None:
        """Warn when the gradient the previous :meth:`backward` wrote was discarded unused: every ``.grad`` it
        wrote is gone (zeroed to None or replaced) and no parameter changed since, so no optimizer step read it
        (e.g. the optimizer stepped *before* ``backward`` and zero_grad ran after it: the actor never moves)."""
        written, self._written = self._written, None
        if not written:
            return
        stepped = any(stepwatch.steps_of(p) != steps for p, steps, _ in written)
        discarded = all(p.grad is None or p.grad is not grad() for p, _, grad in written)
        if discarded and not stepped:
            warnings.warn(
                "the harmonic gradient written by the previous backward() was discarded (.grad zeroed) before any "
                "optimizer step used it: the parameters did not move. Call harmonic.backward(loss_td) after the "
                "other losses' backward and before the optimizer step, then zero_grad()", stacklevel=3)

    def step(self, loss_td: Mapping | None = None, *, grad_scaler=None, closure=None):
        """``backward(loss_td)`` then the wrapped optimizer's step (skipped when ``backward`` skipped).

        ``step()`` with no mapping steps the inner optimizer on the current ``.grad``. The gradient is *added*
        to ``.grad``: zero it before (``zero_grad()``) unless another loss's gradient should be part of the
        step. With a ``grad_scaler``, ``grad_scaler.step`` unscales, checks for infs and steps (the caller
        still calls ``grad_scaler.update()``).
        """
        if closure is not None or callable(loss_td):
            raise TypeError(
                "HarmonicGradientOptimizerWrapper.step does not take a closure: it needs the two losses "
                "separately; pass a TensorDict or mapping with the reward loss, cost loss and multiplier"
            )
        if loss_td is None:
            return self.optimizer.step()
        if not self.backward(loss_td, grad_scaler=grad_scaler):
            return None
        if grad_scaler is not None:
            return grad_scaler.step(self.optimizer)
        return self.optimizer.step()
