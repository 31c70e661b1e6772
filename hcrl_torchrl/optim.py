"""``HarmonicGradientOptimizerWrapper``: step any torch optimizer along the harmonic gradient.

The wrapper separates the two jobs of a multi-objective step: computing the per-objective gradients
(one batched backward when autograd supports it, two plain backward passes otherwise) and combining them
(:func:`hcrl_torchrl.harmonic.harmonic_weights`, one closed-form solve over all parameters at once).
``backward(loss_td)`` adds the combined gradient to ``.grad`` (autograd's accumulate semantics, like
``torchjd.backward``), so it joins any training loop, TorchRL's ``group_optimizers`` included;
``step(loss_td)`` is ``backward(loss_td)`` followed by the wrapped optimizer's step.
"""

from __future__ import annotations

import warnings
import weakref
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor
from torch.optim import Optimizer

from . import stepwatch
from .harmonic import check_rho, combination_weights, combine, gram_sum, harmonic_weights
from .validation import check_bool, check_choice

__all__ = ["HarmonicGradientOptimizerWrapper"]

_ORDER_HINT = (
    "compute every backward before stepping any optimizer: loss_td = loss(batch); "
    "(critic and temperature losses).backward(); harmonic.backward(loss_td); optimizer.step() "
    "(the losses' graphs read the critics' weights, which an earlier critic step modified in place)"
)

_FREED_HINT = (
    "their graph was freed by an earlier backward. When the loss forward is torch.compile'd (e.g. a "
    "compiled update function, as in TorchRL's scripts), its whole graph is one autograd node shared by "
    "every loss, so the other losses' backward must keep it: (critic losses).backward(retain_graph=True), "
    "then harmonic.backward(loss_td), which frees it"
)

_BACKWARD_MODES = ("auto", "batched", "sequential")
# the unscaled cost objectives' names before the losses followed TorchRL's loss_* convention (0.1.x), and back:
# a key missing from the loss mapping is looked up under its other name, with a DeprecationWarning
_RENAMED = {"loss_actor_cost": "actor_cost", "loss_objective_cost": "objective_cost"}
_RENAMED.update({new: old for old, new in list(_RENAMED.items())})
_NONFINITE_POLICIES = ("raise", "skip")


def _reached_leaves(loss: Tensor) -> set[int]:
    """ids of the leaf tensors that ``loss``'s autograd graph accumulates gradient into."""
    seen: set = set()
    leaves: set[int] = set()
    stack = [loss.grad_fn]
    while stack:
        fn = stack.pop()
        if fn is None or fn in seen:
            continue
        seen.add(fn)
        variable = getattr(fn, "variable", None)
        if variable is not None:  # AccumulateGrad
            leaves.add(id(variable))
        else:
            stack.extend(next_fn for next_fn, _ in fn.next_functions)
    return leaves


def _unseeded(loss: Tensor) -> Tensor:
    """A private alias of ``loss`` whose backward passes an undefined gradient on: a backward from it visits
    (and, without ``retain_graph``, frees) ``loss``'s graph without computing anything."""
    alias = loss.view_as(loss)
    alias.grad_fn.register_prehook(lambda grad_outputs: (None,) * len(grad_outputs))
    return alias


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
        multiplier_key: key of the multiplier lambda (a scalar >= 0).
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
            (<g_r, h>), ``dot_c`` (<g_c, h>), ``finite``.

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
        check_choice("nonfinite", nonfinite, _NONFINITE_POLICIES)
        check_choice("backward", backward, _BACKWARD_MODES)
        for name, key in (("reward_key", reward_key), ("cost_key", cost_key)):
            if isinstance(key, list) and not key:
                raise ValueError(f"{name} must be a key or a non-empty list of keys, got []")
        self.optimizer = optimizer
        self.reward_key = reward_key
        self.cost_key = cost_key
        self.multiplier_key = multiplier_key
        self.rho0 = float(rho0)
        self.adaptive_rho = adaptive_rho
        self.nonfinite = nonfinite
        self.backward_mode = backward
        self.skipped_steps = 0
        self._read_as: dict = {}
        self._written: list | None = None  # what the last backward wrote, until the next one checks it was used
        self.last_stats: dict[str, Tensor] = {}
        self._batched_ok: bool | None = None if backward != "sequential" else False  # None: not yet probed
        # What Optimizer.__init__ sets up for hooks, without copying the inner optimizer's param groups.
        self._optimizer_step_pre_hooks = OrderedDict()
        self._optimizer_step_post_hooks = OrderedDict()
        self._optimizer_state_dict_pre_hooks = OrderedDict()
        self._optimizer_state_dict_post_hooks = OrderedDict()
        self._optimizer_load_state_dict_pre_hooks = OrderedDict()
        self._optimizer_load_state_dict_post_hooks = OrderedDict()
        self._patch_step_function()

    # --- the inner optimizer's state is the wrapper's state -------------------------------------------
    @property
    def param_groups(self) -> list[dict[str, Any]]:
        return self.optimizer.param_groups

    @property
    def state(self):
        return self.optimizer.state

    @property
    def defaults(self) -> dict[str, Any]:
        return self.optimizer.defaults

    def state_dict(self) -> dict[str, Any]:
        return self.optimizer.state_dict()

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state_dict)

    def zero_grad(self, set_to_none: bool = True) -> None:
        self.optimizer.zero_grad(set_to_none=set_to_none)

    def add_param_group(self, param_group: dict[str, Any]) -> None:
        self.optimizer.add_param_group(param_group)

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_written": None}  # (weak references to this step's gradients)

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._patch_step_function()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(rho0={self.rho0}, adaptive_rho={self.adaptive_rho}, "
            f"keys=({self.reward_key!r}, {self.cost_key!r}, {self.multiplier_key!r}), optimizer={self.optimizer!r})"
        )

    # --- the step ------------------------------------------------------------------------------------
    # Never traced: inside a torch.compile'd update, dynamo would trace the walk of the cost loss's graph
    # (grad_fn objects) and the two gradient passes into something else than what runs eagerly, and the
    # step taken would silently not be the harmonic one. Disabled, it runs as it does eagerly, on the real
    # autograd graph of the compiled forward (a graph break in the caller's compiled function).
    @torch.compiler.disable
    def backward(self, loss_td: Mapping, *, grad_scaler=None) -> bool:
        """Harmonise the two losses' gradients and **add** the result to ``.grad``; no optimizer step.

        Returns ``False`` when the step was skipped (``nonfinite="skip"`` and something non-finite), else
        ``True``. With a ``torch.amp.GradScaler`` the losses are scaled before the backward, like the caller's
        other ``scaler.scale(loss).backward()`` calls, and ``scaler.step(optimizer)`` unscales the sum; a joint
        scaling of ``(g_r, g_c)`` leaves the harmonic direction unchanged, so this is exact.
        """
        if callable(loss_td) or not isinstance(loss_td, Mapping) and not hasattr(loss_td, "keys"):
            raise TypeError(
                "HarmonicGradientOptimizerWrapper.backward takes the loss TensorDict (or a mapping) holding the "
                f"reward loss, the cost loss and the multiplier, got {type(loss_td).__name__}"
            )
        self._check_consumed()
        loss_r, loss_c, multiplier = self._read(loss_td)
        if grad_scaler is not None:
            loss_r, loss_c = grad_scaler.scale(loss_r), grad_scaler.scale(loss_c)
        params = [p for group in self.param_groups for p in group["params"] if p.requires_grad]
        try:
            grads_r, grads_c = self._gradients(loss_r, loss_c, params)
        except RuntimeError as err:
            if "modified by an inplace operation" in str(err):
                raise RuntimeError(f"cannot differentiate the losses: {_ORDER_HINT}. Autograd said: {err}") from err
            if "backward through the graph a second time" in str(err):
                raise RuntimeError(f"cannot differentiate the losses: {_FREED_HINT}. Autograd said: {err}") from err
            raise
        with torch.no_grad():
            written = self._write_grads(params, loss_r, loss_c, grads_r, grads_c, multiplier, check=grad_scaler is None)
        if written and grad_scaler is None:  # (a scaler may skip a step on purpose: nothing to watch then)
            holding = [p for p in params if p.grad is not None]
            stepwatch.watch(holding)
            self._written = [(p, stepwatch.steps_of(p), weakref.ref(p.grad)) for p in holding]
        return written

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

    def _read(self, loss_td: Mapping) -> tuple[Tensor, Tensor, Tensor]:
        loss_r = self._loss(loss_td, "reward", self.reward_key)
        loss_c = self._loss(loss_td, "cost", self.cost_key)
        multiplier = self._scalar(loss_td, "multiplier", self.multiplier_key)
        if _cpu_value_negative(multiplier):
            raise ValueError(f"the multiplier {self.multiplier_key!r} must be >= 0, got {float(multiplier)!r}")
        return loss_r, loss_c, multiplier.detach()

    def _loss(self, loss_td: Mapping, role: str, key) -> Tensor:
        """The ``role`` loss: the entry ``key``, or the sum of the entries of a list of keys."""
        total = None
        for k in key if isinstance(key, list) else [key]:
            value = self._scalar(loss_td, f"{role} loss", k)
            if value.grad_fn is None:
                raise ValueError(
                    f"the {role} loss {k!r} does not require grad: compute it with autograd enabled "
                    "from the wrapped optimizer's parameters"
                )
            total = value if total is None else total + value
        return total

    def _scalar(self, loss_td: Mapping, role: str, key) -> Tensor:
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
                          DeprecationWarning, stacklevel=4)
            value = loss_td[other]
            self._read_as[key] = other  # error messages name the entry that was read
        if not isinstance(value, Tensor) or value.numel() != 1:
            shape = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
            raise ValueError(f"the {role} {key!r} must be a scalar tensor, got {shape}")
        return value.reshape(())

    def _gradients(self, loss_r: Tensor, loss_c: Tensor, params: list[Tensor]):
        """Per-parameter gradients of both losses; ``None`` where a loss does not reach a parameter."""
        if self._batched_ok is None and self.backward_mode == "auto" and loss_r.device.type == "cpu":
            self._batched_ok = False  # on the CPU, two passes beat vmap's batched backward (bench/harmonic.py)
        if self._batched_ok is not False:
            probing = self._batched_ok is None
            try:
                stacked = torch.stack((loss_r, loss_c.to(loss_r.dtype)))
                eye = torch.eye(2, dtype=stacked.dtype, device=stacked.device)
                reached_r, reached_c = _reached_leaves(loss_r), _reached_leaves(loss_c)
                both = torch.autograd.grad(
                    stacked, params, grad_outputs=eye, is_grads_batched=True, allow_unused=True,
                    retain_graph=probing,  # keep the graph for the fallback only while probing
                )
            except RuntimeError as err:
                if not probing:
                    raise
                warnings.warn(
                    f"batched backward failed ({str(err).splitlines()[0]}); using two backward passes from now on",
                    stacklevel=3,
                )
                self._batched_ok = False
            else:
                self._batched_ok = True
                grads_r = [g[0] if g is not None and id(p) in reached_r else None for p, g in zip(params, both)]
                grads_c = [g[1] if g is not None and id(p) in reached_c else None for p, g in zip(params, both)]
                return grads_r, grads_c
        # Two passes. The first keeps the graph, as the second needs the shared part (e.g. SAC's actor forward);
        # the second differentiates loss_c and sends an *undefined* gradient into loss_r's graph: autograd skips
        # the arithmetic of nodes that receive only undefined gradients but still frees their saved tensors, so
        # every saved tensor of both graphs is released and the reward-only part (SAC's reward critics) is not
        # differentiated a second time. A custom autograd.Function turns an undefined gradient into zeros, which
        # would then reach parameters that loss_c does not: those are told apart by a walk of loss_c's graph.
        reached_c = _reached_leaves(loss_c)
        grads_r = torch.autograd.grad(loss_r, params, retain_graph=True, allow_unused=True)
        grads_c = torch.autograd.grad((_unseeded(loss_r), loss_c), params, allow_unused=True)
        return list(grads_r), [g if id(p) in reached_c else None for p, g in zip(params, grads_c)]

    def _write_grads(self, params, loss_r, loss_c, grads_r, grads_c, multiplier: Tensor, *, check: bool) -> bool:
        shared = [i for i, (a, b) in enumerate(zip(grads_r, grads_c)) if a is not None and b is not None]
        single = [(i, a, b) for i, (a, b) in enumerate(zip(grads_r, grads_c))
                  if (a is None) != (b is None)]
        new_grads: dict[int, Tensor] = {}
        finite_flags = []
        self.last_stats = {}  # no stale diagnostics when no parameter is reached by both losses
        if shared:
            # the Gram over all shared parameter tensors without concatenating them; h never materialised whole
            gram = gram_sum([grads_r[i] for i in shared], [grads_c[i] for i in shared])
            stats = harmonic_weights(gram, multiplier, self.rho0, adaptive=self.adaptive_rho)
            self.last_stats = {name: getattr(stats, name).detach() for name in
                               ("alpha", "cos", "rho", "norm_ratio", "dot_r", "dot_c", "finite")}
            finite_flags.append(stats.finite)
        for i, g_r, g_c in single:
            grad = g_r if g_r is not None else multiplier.to(g_c.dtype) * g_c
            new_grads[i] = grad.to(params[i].dtype)
        if single:
            finite_flags.append(torch.stack(torch._foreach_norm([new_grads[i] for i, _, _ in single])).isfinite().all())
        if check and finite_flags and not bool(torch.stack(finite_flags).all()):
            bad = self._nonfinite_source(loss_r, loss_c, grads_r, grads_c, multiplier)
            if self.nonfinite == "raise":
                raise FloatingPointError(
                    f"non-finite {bad}; no .grad was written and no step was taken "
                    "(use nonfinite='skip' to skip such steps)"
                )
            self.skipped_steps += 1
            return False
        if shared:
            _add_combination([params[i] for i in shared], [grads_r[i] for i in shared],
                             [grads_c[i] for i in shared], stats.w_r, stats.w_c)
        for i, grad in new_grads.items():
            _accumulate(params[i], grad)
        return True

    def _nonfinite_source(self, loss_r, loss_c, grads_r, grads_c, multiplier: Tensor) -> str:
        """Name what is non-finite, for the error message (runs only once something is)."""
        if not bool(torch.isfinite(multiplier)):
            return f"multiplier {self.multiplier_key!r} ({float(multiplier)})"
        read_as = lambda key: self._read_as.get(key, key) if isinstance(key, str) else key  # noqa: E731
        for name, key, loss in (("reward", read_as(self.reward_key), loss_r), ("cost", read_as(self.cost_key), loss_c)):
            if not bool(torch.isfinite(loss)):
                return f"value of the {name} loss {key!r} ({float(loss)})"
        bad = [
            f"the {name} loss {key!r}"
            for name, key, grads in (("reward", read_as(self.reward_key), grads_r), ("cost", read_as(self.cost_key), grads_c))
            if any(g is not None and not bool(torch.isfinite(g).all()) for g in grads)
        ]
        # a batched backward spreads a NaN of one loss's graph to both rows, so several may be named
        return "gradient of " + " and of ".join(bad) if bad else "harmonic solve"


def _add_combination(params: list[Tensor], grads_r: list[Tensor], grads_c: list[Tensor], w_r: Tensor, w_c: Tensor):
    """``p.grad += w_r g_r + w_c g_c`` for every parameter (``p.grad = ...`` where it is None), with one fused
    multi-tensor op per term; mixed dtypes take the per-tensor path (computed in at least float32)."""
    dtype = grads_r[0].dtype
    if dtype not in (torch.float32, torch.float64) or any(
        t.dtype != dtype for group in (params, grads_r, grads_c) for t in group
    ):
        work = shared_dtype(params)
        w_r, w_c = w_r.to(work), w_c.to(work)
        for p, g_r, g_c in zip(params, grads_r, grads_c):
            grad = combine(w_r, w_c, g_r, g_c).to(p.dtype)
            _accumulate(p, grad)
        return
    w_r, w_c = combination_weights(w_r, w_c, dtype)
    fresh = [j for j, p in enumerate(params) if p.grad is None]
    held = [j for j, p in enumerate(params) if p.grad is not None]
    if fresh:
        h = [grads_r[j] for j in fresh]
        if all(g.is_contiguous() and not g._is_view() for g in h):
            torch._foreach_mul_(h, w_r)  # g_r is this step's own buffer (from autograd.grad): h is written into it
        else:  # a view (a batched backward's row, an expanded gradient) is not ours to write into
            h = torch._foreach_mul(h, w_r)
        _foreach_add_scaled(h, [grads_c[j] for j in fresh], w_c)
        for j, grad in zip(fresh, h):
            _accumulate(params[j], grad)
    if held:
        into = [params[j].grad for j in held]
        _foreach_add_scaled(into, [grads_r[j] for j in held], w_r)
        _foreach_add_scaled(into, [grads_c[j] for j in held], w_c)


def _foreach_add_scaled(into: list[Tensor], xs: list[Tensor], w) -> None:
    """``into[k] += w * xs[k]`` for a Python-number or 0-d tensor ``w``."""
    if isinstance(w, float):
        torch._foreach_add_(into, xs, alpha=w)
    else:
        torch._foreach_add_(into, torch._foreach_mul(xs, w))


def _accumulate(p: Tensor, grad: Tensor) -> None:
    """Add ``grad`` to ``p.grad`` as autograd's backward does (set it when there is none)."""
    if p.grad is None:
        p.grad = grad if grad.is_contiguous() else grad.contiguous()
    else:
        p.grad.add_(grad)


def shared_dtype(params: list[Tensor]) -> torch.dtype:
    """The floating dtype every parameter's gradient can be represented in (at least float32)."""
    dtype = torch.float32
    for p in params:
        dtype = torch.promote_types(dtype, p.dtype)
    return dtype


def _cpu_value_negative(x: Tensor) -> bool:
    return x.device.type == "cpu" and not torch.compiler.is_compiling() and bool(x < 0)
