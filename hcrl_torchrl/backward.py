"""The harmonic step as a function: both objectives' gradients, the closed-form solve, the write into ``.grad``.

:func:`harmonic_backward` is to HCRL what ``torchjd.autojac.backward`` is to Jacobian descent: it computes the
reward loss's and the cost loss's gradients with respect to ``params``, harmonises them
(:func:`~hcrl_torchrl.harmonic.harmonic_weights`, one solve over every parameter both losses reach) and
**adds** ``h = w_r g_r + w_c g_c`` to ``.grad``; the optimizer is not touched. Its pieces, each with one job:

* :class:`ObjectiveGradients`: the two gradients, by one batched backward (vmap) or two passes, remembering
  which works for the graphs it is given;
* :class:`NonFinitePolicy` (:class:`RaiseOnNonFinite`, :class:`SkipNonFinite`): what a non-finite loss,
  gradient or solve does, decided before anything is written;
* the ``grad_scaler`` path: the losses are scaled like the caller's other ``scaler.scale(loss).backward()``
  calls and the scaler's own inf check decides (:class:`DeferToGradScaler`);
* the write: fused multi-tensor ops into ``.grad`` with autograd's accumulate semantics.

This module imports only torch. :class:`~hcrl_torchrl.optim.HarmonicGradientOptimizerWrapper` is this
function behind the optimizer protocol, reading the three inputs from a loss TensorDict.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field
from typing import Callable, Sequence

import torch
from torch import Tensor

from .harmonic import (check_rho, combination_weights, combine, combine_k, gram_matrix_lists, gram_sum,
                       harmonic_weights, harmonic_weights_k)
from .validation import check_bool, check_choice

__all__ = ["DeferToGradScaler", "HarmonicStep", "NonFinitePolicy", "ObjectiveGradients", "RaiseOnNonFinite",
           "SkipNonFinite", "harmonic_backward", "nonfinite_policy"]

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

STAT_NAMES = ("alpha", "cos", "rho", "norm_ratio", "dot_r", "dot_c", "finite")
#: the stats of a K-cost step (K >= 2): vectors over the objectives (``weights``, ``alpha``: K + 1, reward first) or
#: the costs (``cos``, ``dot_c``, ``lambda_eff``: K), the rest 0-d
STAT_NAMES_K = ("weights", "alpha", "cos", "rho", "norm_ratio", "dot_r", "dot_c", "lambda_eff", "value", "finite")


# --- the two gradients -------------------------------------------------------------------------------------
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


class ObjectiveGradients:
    """The reward loss's and the cost loss's gradients with respect to ``params``, ``None`` where a loss does
    not reach a parameter; both graphs are freed afterwards.

    ``mode="batched"``: one backward over both losses with ``is_grads_batched`` (vmap); if vmap cannot handle
    the graph on the first call, a warning and two passes from then on (:attr:`batched` records the outcome).
    ``"sequential"``: two passes, the second over both graphs with an undefined seed for the reward loss, which
    frees its saved tensors without differentiating the reward-only part again. ``"auto"`` (default):
    sequential on the CPU, where it measures faster (bench.micro.harmonic), batched on accelerators.

    Keep one instance per training loop: it remembers whether the batched backward works.
    """

    MODES = ("auto", "batched", "sequential")

    def __init__(self, mode: str = "auto") -> None:
        check_choice("backward", mode, self.MODES)
        self.mode = mode
        self.batched: bool | None = None if mode != "sequential" else False  # None: not yet probed

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.mode!r})"

    def __call__(self, loss_r: Tensor, loss_c: Tensor, params: list[Tensor]):
        try:
            return self._gradients(loss_r, loss_c, params)
        except RuntimeError as err:
            if "modified by an inplace operation" in str(err):
                raise RuntimeError(f"cannot differentiate the losses: {_ORDER_HINT}. Autograd said: {err}") from err
            if "backward through the graph a second time" in str(err):
                raise RuntimeError(f"cannot differentiate the losses: {_FREED_HINT}. Autograd said: {err}") from err
            raise

    def _gradients(self, loss_r: Tensor, loss_c: Tensor, params: list[Tensor]):
        if loss_c.dim() == 1:
            return self._gradients_k(loss_r, loss_c, params)
        if self.batched is None and self.mode == "auto" and loss_r.device.type == "cpu":
            self.batched = False  # on the CPU, two passes beat vmap's batched backward (bench.micro.harmonic)
        if self.batched is not False:
            probing = self.batched is None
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
                    stacklevel=5,
                )
                self.batched = False
            else:
                self.batched = True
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

    def _gradients_k(self, loss_r: Tensor, loss_c: Tensor, params: list[Tensor]):
        """A vector ``loss_c`` of K cost losses: ``(grads_r, [grads_1, ..., grads_K])``, ``grads_k[j]`` None where no
        cost loss reaches ``params[j]`` (the cost losses' reach is that of the vector's graph: a parameter one cost
        does not reach gets that cost's zero gradient, as autograd computes it). K + 1 passes (the last one over both
        graphs with the reward's seed undefined, which frees them, as for one cost), or one batched backward over the
        stacked K + 1 losses where the batched mode applies."""
        k = loss_c.shape[0]
        if self.batched is None and self.mode == "auto" and loss_r.device.type == "cpu":
            self.batched = False
        if self.batched is not False:
            probing = self.batched is None
            try:
                stacked = torch.cat((loss_r.reshape(1), loss_c.to(loss_r.dtype)))
                eye = torch.eye(k + 1, dtype=stacked.dtype, device=stacked.device)
                reached_r, reached_c = _reached_leaves(loss_r), _reached_leaves(loss_c)
                rows = torch.autograd.grad(stacked, params, grad_outputs=eye, is_grads_batched=True,
                                           allow_unused=True, retain_graph=probing)
            except RuntimeError as err:
                if not probing:
                    raise
                warnings.warn(f"batched backward failed ({str(err).splitlines()[0]}); using {k + 1} backward passes "
                              "from now on", stacklevel=5)
                self.batched = False
            else:
                self.batched = True
                grads_r = [g[0] if g is not None and id(p) in reached_r else None for p, g in zip(params, rows)]
                grads_c = [[g[1 + i] if g is not None and id(p) in reached_c else None for p, g in zip(params, rows)]
                           for i in range(k)]
                return grads_r, grads_c
        seeds = _seeds(k, loss_c.dtype, loss_c.device)
        grads_r = list(torch.autograd.grad(loss_r, params, retain_graph=True, allow_unused=True))
        passes = [torch.autograd.grad(loss_c, params, grad_outputs=seeds[i], retain_graph=True, allow_unused=True)
                  for i in range(k - 1)]
        # the cost losses' reach: a plain pass over loss_c leaves None exactly where it does not reach (K >= 2);
        # the last pass also reaches the reward's parameters, hence the walk of the graph for K = 1
        if passes:
            reached = [g is not None for g in passes[0]]
        else:
            leaves = _reached_leaves(loss_c)
            reached = [id(p) in leaves for p in params]
        passes.append(torch.autograd.grad((_unseeded(loss_r), loss_c), params, grad_outputs=(None, seeds[k - 1]),
                                          allow_unused=True))
        return grads_r, [[g if hit else None for hit, g in zip(reached, grads)] for grads in passes]


@functools.lru_cache(maxsize=16)
def _seeds(k: int, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, ...]:
    """The K one-hot seeds ``e_i`` of the K cost passes (built once per K, dtype and device; autograd only reads
    them)."""
    return torch.eye(k, dtype=dtype, device=device).unbind(0)


# --- what a non-finite step does ---------------------------------------------------------------------------
class NonFinitePolicy:
    """Decides, before any ``.grad`` is written, what a step with something non-finite does. ``checks``: whether
    finiteness is tested at all (one host read of a flag per step). :meth:`decide` gets a function that names
    what is non-finite (it runs only then) and returns whether to write the step anyway."""

    checks = True

    def decide(self, diagnose: Callable[[], str]) -> bool:
        raise NotImplementedError


class RaiseOnNonFinite(NonFinitePolicy):
    """``FloatingPointError`` naming the non-finite loss, gradient, multiplier or solve; nothing is written."""

    def decide(self, diagnose: Callable[[], str]) -> bool:
        raise FloatingPointError(f"non-finite {diagnose()}; no .grad was written and no step was taken "
                                 "(use nonfinite='skip' to skip such steps)")

    def __repr__(self) -> str:
        return "RaiseOnNonFinite()"


class SkipNonFinite(NonFinitePolicy):
    """Nothing is written and the step is counted in :attr:`skipped`."""

    def __init__(self) -> None:
        self.skipped = 0

    def decide(self, diagnose: Callable[[], str]) -> bool:
        self.skipped += 1
        return False

    def __repr__(self) -> str:
        return f"SkipNonFinite(skipped={self.skipped})"


class DeferToGradScaler(NonFinitePolicy):
    """No check here: with a ``torch.amp.GradScaler`` the scaler's own inf check skips the step (and lowers the
    scale), so an overflow of the scaled losses is not an error; no flag is read."""

    checks = False

    def decide(self, diagnose: Callable[[], str]) -> bool:  # never asked: checks is False
        return True


_POLICIES = {"raise": RaiseOnNonFinite, "skip": SkipNonFinite}


def nonfinite_policy(policy: str | NonFinitePolicy) -> NonFinitePolicy:
    """A policy object from its name (``"raise"``, ``"skip"``) or the object itself."""
    if isinstance(policy, NonFinitePolicy):
        return policy
    check_choice("nonfinite", policy, tuple(_POLICIES))
    return _POLICIES[policy]()


# --- the function ------------------------------------------------------------------------------------------
@dataclass
class HarmonicStep:
    """What :func:`harmonic_backward` did. ``written``: ``h`` was added to ``.grad`` (``False`` when a
    :class:`SkipNonFinite` policy skipped the step). ``stats``: 0-d tensors of the solve, read without a host
    sync: ``alpha`` (a*), ``cos`` (cos(g_r, g_c)), ``rho``, ``norm_ratio`` (||h|| / ||g_hat||), ``dot_r``
    (<g_r, h>), ``dot_c`` (<g_c, h>), ``finite``; empty when no parameter is reached by both losses."""

    written: bool
    stats: dict[str, Tensor] = field(default_factory=dict)


@dataclass(frozen=True)
class Names:
    """How error messages name the three inputs (the wrapper passes its loss keys)."""

    reward: str = "reward loss"
    cost: str = "cost loss"
    multiplier: str = "multiplier"


@torch.compiler.disable
def harmonic_backward(
    reward_loss: Tensor,
    cost_loss: Tensor,
    multiplier,
    params: Sequence[Tensor],
    *,
    rho0: float = 0.9,
    adaptive: bool = True,
    gradients: ObjectiveGradients | str = "auto",
    nonfinite: NonFinitePolicy | str = "raise",
    grad_scaler=None,
    names: Names = Names(),
) -> HarmonicStep:
    """Add HCRL's harmonic gradient (paper Eq. 1, Alg. 1) of a reward loss and one or K cost losses to ``params``'
    ``.grad``.

    Over the parameters both losses reach, ``h = w_r g_r + w_c g_c`` with the weights of the closed-form solve
    of Eq. 1 for ``g_hat = g_r + multiplier g_c`` and radius ``rho0 * sin(phi / 2)`` (``adaptive``, paper App.
    B.4) or ``rho0``; a parameter one loss reaches gets that loss's nominal gradient (``g_r`` or
    ``multiplier g_c``). The result is **added** to ``.grad`` (autograd's accumulate semantics); both graphs
    are freed. Parameters without ``requires_grad`` are left alone.

    ``gradients``: an :class:`ObjectiveGradients` (keep one per loop, it remembers whether vmap works) or its
    mode. ``nonfinite``: a :class:`NonFinitePolicy` or ``"raise"`` / ``"skip"``. ``grad_scaler``: a
    ``torch.amp.GradScaler``; the losses are scaled before the backward and ``scaler.step`` unscales the sum
    (a joint scaling of ``(g_r, g_c)`` leaves the harmonic direction unchanged, so this is exact), and the
    scaler's inf check replaces ``nonfinite``.

    **K cost losses**: ``cost_loss`` a tensor of shape ``(K,)`` (K >= 2; e.g. ``LagrangianPPOLoss``'s
    ``objective_cost`` with K costs) or a sequence of K scalar losses, and ``multiplier`` of shape ``(K,)`` (a
    scalar is used for every cost; any other shape is a ``ValueError`` naming both shapes). One global solve
    (:func:`~hcrl_torchrl.harmonic.harmonic_weights_k` on the Gram summed over the shared parameter tensors, the
    radius ``rho0 * sin(phi_max / 2)`` when ``adaptive``) gives ``h = w_r g_r + sum_k w_k g_k``, written per
    parameter tensor with the same accumulate semantics. Which parameters it covers is the rule above with the
    costs as one block: a parameter the reward loss and at least one cost loss reach is in the solve (a cost that
    does not reach it has a zero gradient there, so it gets the terms of the losses that reach it, with the global
    weights); one only the reward loss reaches gets ``g_r``; one only cost losses reach gets
    ``sum_k multiplier_k g_k``. The K + 1 gradients come from K + 1 backward passes, or one batched backward where
    ``gradients`` batches. ``stats`` then holds vectors (``weights``, ``alpha``: K + 1, ``cos``, ``dot_c``,
    ``lambda_eff``: K) beside ``rho``, ``norm_ratio``, ``dot_r``, ``value`` (min_i <g_i, h>) and ``finite``. A
    scalar cost loss with a scalar multiplier takes the one-cost path above unchanged.

    Never traced: inside a torch.compile'd update, dynamo would trace the walk of the cost loss's graph and
    the two gradient passes into something else than what runs eagerly. Disabled, it runs on the real
    autograd graph of the compiled forward (a graph break in the caller's compiled function).

    Example:
        >>> net = torch.nn.Linear(3, 1)
        >>> x = torch.randn(8, 3)
        >>> step = harmonic_backward(net(x).mean(), (net(x) ** 2).mean(), torch.tensor(0.5), list(net.parameters()))
        >>> step.written and net.weight.grad.shape == (1, 3)
        True
    """
    check_rho(rho0, "rho0")
    check_bool("adaptive", adaptive)
    if _several_costs(cost_loss, multiplier):
        return _harmonic_backward_k(reward_loss, cost_loss, multiplier, params, rho0, adaptive, gradients, nonfinite,
                                    grad_scaler, names)
    if isinstance(cost_loss, (list, tuple)):  # one cost loss in a sequence
        cost_loss = cost_loss[0]
    for name, loss in ((names.reward, reward_loss), (names.cost, cost_loss)):
        if not isinstance(loss, Tensor) or loss.numel() != 1:
            raise ValueError(f"the {name} must be a scalar tensor, got "
                             f"{tuple(loss.shape) if isinstance(loss, Tensor) else type(loss).__name__}")
        if loss.grad_fn is None:
            raise ValueError(f"the {name} does not require grad: compute it with autograd enabled from the "
                             "parameters")
    multiplier = torch.as_tensor(multiplier).reshape(()).detach()
    if _cpu_value_negative(multiplier):
        raise ValueError(f"the {names.multiplier} must be >= 0, got {float(multiplier)!r}")
    return _gradients_then_write(_write_combined, reward_loss, cost_loss.reshape(()), multiplier, params, rho0,
                                 adaptive, gradients, nonfinite, grad_scaler, names)


def _gradients_then_write(write, reward_loss, cost, multiplier, params, rho0, adaptive, gradients, nonfinite,
                          grad_scaler, names: Names) -> HarmonicStep:
    """The objectives' gradients (scaled like the caller's other losses under a GradScaler), then ``write`` (the
    solve and the write into ``.grad``: one cost or K) under ``no_grad``."""
    engine = gradients if isinstance(gradients, ObjectiveGradients) else ObjectiveGradients(gradients)
    policy = DeferToGradScaler() if grad_scaler is not None else nonfinite_policy(nonfinite)
    loss_r = reward_loss.reshape(())
    if grad_scaler is not None:
        loss_r, cost = grad_scaler.scale(loss_r), grad_scaler.scale(cost)
    params = [p for p in params if p.requires_grad]
    grads_r, grads_c = engine(loss_r, cost, params)
    with torch.no_grad():
        return write(params, loss_r, cost, grads_r, grads_c, multiplier, rho0, adaptive, policy, names)


def _write_combined(params, loss_r, loss_c, grads_r, grads_c, multiplier: Tensor, rho0: float, adaptive: bool,
                    policy: NonFinitePolicy, names: Names) -> HarmonicStep:
    """Solve over the shared parameters, check finiteness by ``policy``, then add everything to ``.grad``."""
    shared = [i for i, (a, b) in enumerate(zip(grads_r, grads_c)) if a is not None and b is not None]
    single = [(i, a, b) for i, (a, b) in enumerate(zip(grads_r, grads_c)) if (a is None) != (b is None)]
    new_grads: dict[int, Tensor] = {}
    finite_flags = []
    stats: dict[str, Tensor] = {}
    disjoint = _disjoint(params, (grads_r, grads_c))
    if shared:
        # the Gram over all shared parameter tensors without concatenating them; h never materialised whole
        gram = gram_sum([grads_r[i] for i in shared], [grads_c[i] for i in shared])
        solved = harmonic_weights(gram, multiplier, rho0, adaptive=adaptive)
        stats = {name: getattr(solved, name).detach() for name in STAT_NAMES}
        finite_flags.append(solved.finite)
    for i, g_r, g_c in single:
        grad = g_r if g_r is not None else multiplier.to(g_c.dtype) * g_c
        new_grads[i] = grad.to(params[i].dtype, copy=not disjoint)
    if single:
        finite_flags.append(torch.stack(torch._foreach_norm([new_grads[i] for i, _, _ in single])).isfinite().all())
    if policy.checks and finite_flags and not _all_finite(finite_flags):
        diagnose = lambda: _nonfinite_source(loss_r, loss_c, grads_r, grads_c, multiplier, names)  # noqa: E731
        if not policy.decide(diagnose):
            return HarmonicStep(False, stats)
    if shared:
        _add_combination([params[i] for i in shared], [grads_r[i] for i in shared],
                         [grads_c[i] for i in shared], solved.w_r, solved.w_c, in_place=disjoint)
    for i, grad in new_grads.items():
        _accumulate(params[i], grad)
    return HarmonicStep(True, stats)


def _all_finite(flags: list[Tensor]) -> bool:
    """Whether every 0-d bool flag is True: one host read (the common single flag read directly)."""
    return bool(flags[0] if len(flags) == 1 else torch.stack(flags).all())


def _nonfinite_source(loss_r, loss_c, grads_r, grads_c, multiplier: Tensor, names: Names) -> str:
    """Name what is non-finite, for the error message (runs only once something is)."""
    if not bool(torch.isfinite(multiplier)):
        return f"{names.multiplier} ({float(multiplier)})"
    for name, loss in ((names.reward, loss_r), (names.cost, loss_c)):
        if not bool(torch.isfinite(loss)):
            return f"value of the {name} ({float(loss)})"
    bad = [f"the {name}" for name, grads in ((names.reward, grads_r), (names.cost, grads_c))
           if any(g is not None and not bool(torch.isfinite(g).all()) for g in grads)]
    # a batched backward spreads a NaN of one loss's graph to both rows, so several may be named
    return "gradient of " + " and of ".join(bad) if bad else "harmonic solve"


# --- K cost losses -----------------------------------------------------------------------------------------
def _numel(x) -> int:
    if isinstance(x, Tensor):
        return x.numel()
    if isinstance(x, (list, tuple)):
        return len(x)
    return 1


def _several_costs(cost_loss, multiplier) -> bool:
    """Whether the call is a K-cost step: a cost loss or a multiplier of more than one element."""
    return _numel(cost_loss) != 1 or _numel(multiplier) != 1


def _shape(x):
    return tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__


def _harmonic_backward_k(reward_loss, cost_loss, multiplier, params, rho0, adaptive, gradients, nonfinite,
                         grad_scaler, names: Names) -> HarmonicStep:
    if not isinstance(reward_loss, Tensor) or reward_loss.numel() != 1:
        raise ValueError(f"the {names.reward} must be a scalar tensor, got {_shape(reward_loss)}")
    if reward_loss.grad_fn is None:
        raise ValueError(f"the {names.reward} does not require grad: compute it with autograd enabled from the "
                         "parameters")
    if isinstance(cost_loss, (list, tuple)):
        for i, loss in enumerate(cost_loss):
            if not isinstance(loss, Tensor) or loss.numel() != 1:
                raise ValueError(f"the {names.cost} {i} must be a scalar tensor, got {_shape(loss)}")
        cost_loss = torch.stack([loss.reshape(()).to(reward_loss.dtype) for loss in cost_loss])
    if not isinstance(cost_loss, Tensor) or cost_loss.dim() > 1:
        raise ValueError(f"the {names.cost} must be a scalar tensor or a vector of K cost losses (shape (K,)), got "
                         f"{_shape(cost_loss)}")
    cost = cost_loss.reshape(-1)
    k = cost.shape[0]
    lam = torch.as_tensor(multiplier).detach()
    if lam.numel() == 1:
        lam = lam.reshape(()).expand(k)
    if k < 1 or lam.shape != (k,):
        raise ValueError(f"the {names.cost} has shape {tuple(cost_loss.shape)} (K = {k} cost losses) but the "
                         f"{names.multiplier} has shape {tuple(lam.shape)}: K cost losses need a multiplier of shape "
                         f"({k},), one lambda per cost")
    if cost.grad_fn is None:
        raise ValueError(f"the {names.cost} does not require grad: compute it with autograd enabled from the "
                         "parameters")
    if lam.device.type == "cpu" and not torch.compiler.is_compiling() and any(x < 0 for x in lam.tolist()):
        raise ValueError(f"the {names.multiplier} must be >= 0, got {lam.tolist()}")
    return _gradients_then_write(_write_combined_k, reward_loss, cost, lam, params, rho0, adaptive, gradients,
                                 nonfinite, grad_scaler, names)


def _write_combined_k(params, loss_r, loss_c, grads_r, grads_c, lam: Tensor, rho0: float, adaptive: bool,
                      policy: NonFinitePolicy, names: Names) -> HarmonicStep:
    """:func:`_write_combined` for K cost losses (``grads_c[k][j]``: cost k's gradient of ``params[j]``)."""
    reach_c = [any(grads[j] is not None for grads in grads_c) for j in range(len(params))]
    shared = [j for j, g in enumerate(grads_r) if g is not None and reach_c[j]]
    new_grads: dict[int, Tensor] = {}
    finite_flags = []
    stats: dict[str, Tensor] = {}
    disjoint = _disjoint(params, (grads_r, *grads_c))
    if shared:
        rows = [[grads_r[j] for j in shared]]
        rows += [[grads[j] if grads[j] is not None else torch.zeros_like(grads_r[j]) for j in shared]
                 for grads in grads_c]
        solved = harmonic_weights_k(gram_matrix_lists(rows), lam, rho0, adaptive=adaptive)
        stats = {name: getattr(solved, name) for name in STAT_NAMES_K}
        finite_flags.append(solved.finite)
    for j, g_r in enumerate(grads_r):
        if g_r is not None and not reach_c[j]:
            new_grads[j] = g_r.to(params[j].dtype, copy=not disjoint)
        elif g_r is None and reach_c[j]:
            terms = [(i, grads[j]) for i, grads in enumerate(grads_c) if grads[j] is not None]
            grad = lam[terms[0][0]].to(terms[0][1].dtype) * terms[0][1]
            for i, g in terms[1:]:
                grad = grad + lam[i].to(g.dtype) * g
            new_grads[j] = grad.to(params[j].dtype)
    if new_grads:
        finite_flags.append(torch.stack(torch._foreach_norm(list(new_grads.values()))).isfinite().all())
    if policy.checks and finite_flags and not _all_finite(finite_flags):
        diagnose = lambda: _nonfinite_source_k(loss_r, loss_c, grads_r, grads_c, lam, names)  # noqa: E731
        if not policy.decide(diagnose):
            return HarmonicStep(False, stats)
    if shared:
        _add_combination_k([params[j] for j in shared], rows, solved.weights, in_place=disjoint)
    for j, grad in new_grads.items():
        _accumulate(params[j], grad)
    return HarmonicStep(True, stats)


def _nonfinite_source_k(loss_r, loss_c, grads_r, grads_c, lam: Tensor, names: Names) -> str:
    if not bool(torch.isfinite(lam).all()):
        return f"{names.multiplier} ({lam.tolist()})"
    if not bool(torch.isfinite(loss_r)):
        return f"value of the {names.reward} ({float(loss_r)})"
    bad = [i for i, x in enumerate(loss_c.tolist()) if not math.isfinite(x)]
    if bad:
        return f"value of the {names.cost} {loss_c.tolist()} (entry {bad[0]})"
    groups = [(f"the {names.reward}", grads_r)] + [(f"the {names.cost} [{i}]", g) for i, g in enumerate(grads_c)]
    bad = [name for name, grads in groups if any(g is not None and not bool(torch.isfinite(g).all()) for g in grads)]
    return "gradient of " + " and of ".join(bad) if bad else "harmonic solve"


def _add_combination_k(params: list[Tensor], rows: list[list[Tensor]], weights: Tensor, in_place: bool) -> None:
    """``p.grad += sum_i weights[i] rows[i][p]`` (row 0 the reward), one fused multi-tensor op per term as in
    :func:`_add_combination` (``in_place``: as there); mixed or low-precision dtypes take the per-tensor
    :func:`combine_k`."""
    dtype = rows[0][0].dtype
    if dtype not in (torch.float32, torch.float64) or any(
        t.dtype != dtype for group in (params, *rows) for t in group
    ):
        work = shared_dtype(params)
        for j, p in enumerate(params):
            grad = combine_k(weights.to(work), rows[0][j].to(work), torch.stack([row[j].to(work) for row in rows[1:]]))
            _accumulate(p, grad.to(p.dtype))
        return
    if weights.device.type == "cpu" and not torch.compiler.is_compiling():
        w = weights.tolist()
    else:
        w = list(weights.to(dtype).unbind(0))
    fresh = [j for j, p in enumerate(params) if p.grad is None]
    held = [j for j, p in enumerate(params) if p.grad is not None]
    if fresh:
        h = [rows[0][j] for j in fresh]
        if in_place and all(map(_whole_buffer, h)):
            torch._foreach_mul_(h, w[0])  # g_r is this step's own buffer (from autograd.grad), shared with nothing
        else:
            h = torch._foreach_mul(h, w[0])
        for i in range(1, len(rows)):
            _foreach_add_scaled(h, [rows[i][j] for j in fresh], w[i])
        for j, grad in zip(fresh, h):
            _accumulate(params[j], grad)
    if held:
        into = [params[j].grad for j in held]
        for i in range(len(rows)):
            _foreach_add_scaled(into, [rows[i][j] for j in held], w[i])


# --- the write into .grad ----------------------------------------------------------------------------------
def _add_combination(params: list[Tensor], grads_r: list[Tensor], grads_c: list[Tensor], w_r: Tensor, w_c: Tensor,
                     in_place: bool):
    """``p.grad += w_r g_r + w_c g_c`` for every parameter (``p.grad = ...`` where it is None), with one fused
    multi-tensor op per term; mixed dtypes take the per-tensor path (computed in at least float32). ``in_place``
    (:func:`_disjoint` of the step's gradients): ``h`` may be written into the reward gradients' own (dense)
    buffers instead of fresh ones."""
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
        if in_place and all(map(_whole_buffer, h)):
            # g_r is this step's own buffer (from autograd.grad), shared with nothing: h is written into it
            torch._foreach_mul_(h, w_r)
        else:
            h = torch._foreach_mul(h, w_r)
        _foreach_add_scaled(h, [grads_c[j] for j in fresh], w_c)
        for j, grad in zip(fresh, h):
            _accumulate(params[j], grad)
    if held:
        into = [params[j].grad for j in held]
        _foreach_add_scaled(into, [grads_r[j] for j in held], w_r)
        _foreach_add_scaled(into, [grads_c[j] for j in held], w_c)


def _disjoint(params: list[Tensor], rows) -> bool:
    """Whether no two of this step's gradients (``rows[i][j]``: objective i's gradient of ``params[j]``, None
    skipped) share memory, so that each can be written into or handed to ``.grad`` as it is. Autograd hands one
    tensor to several parameters (both inputs of ``a + b`` get the same gradient object), and a gradient may be a
    view; a batched backward's rows are disjoint views of one buffer and pass. Each tensor's memory is taken as the
    span from its first to its last element. A sparse gradient (``nn.Embedding(sparse=True)``), which neither the
    Gram nor the combination takes, is a ValueError naming its parameter: this runs before anything is written."""
    grads, buffers = [], []
    for row in rows:
        for j, g in enumerate(row):
            if g is None:
                continue
            if g.layout is not torch.strided:
                raise ValueError(f"the harmonic step needs dense gradients, but parameter {j} (shape "
                                 f"{tuple(params[j].shape)}) got a {g.layout} one: make its module produce dense "
                                 "gradients (e.g. nn.Embedding(..., sparse=False))")
            if g.numel():
                grads.append(g)
                buffers.append(g.untyped_storage().data_ptr())
    if len(set(buffers)) == len(buffers):  # no two on one buffer (the common case: a cheap test)
        return True
    spans = []
    for g in grads:
        last = sum((n - 1) * st for n, st in zip(g.shape, g.stride()) if n > 1)
        spans.append((g.data_ptr(), g.data_ptr() + (last + 1) * g.element_size()))
    spans.sort()
    return all(prev[1] <= nxt[0] for prev, nxt in zip(spans, spans[1:]))


def _whole_buffer(g: Tensor) -> bool:
    """Whether ``g`` is dense and all of its buffer (a plain tensor, or a view of one no larger, such as a
    transpose's transpose): ``.grad`` set to it then holds no more memory than the gradient itself (a batched
    backward's row would keep the whole batch of gradients alive)."""
    return g.is_contiguous() and g.untyped_storage().nbytes() == g.numel() * g.element_size()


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
