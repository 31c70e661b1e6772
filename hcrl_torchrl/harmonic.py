"""The harmonic gradient of HCRL (paper Sec. 4, Eq. 1), solved exactly in closed form.

Losses are minimised and the step is ``theta <- theta - beta * h``. With the reward-loss gradient ``g_r``,
the cost-loss gradient ``g_c``, a multiplier ``lambda >= 0`` and the nominal (Lagrangian) direction
``g_hat = g_r + lambda * g_c``, the harmonic gradient solves

    max_h  min(<g_r, h>, <g_c, h>)   s.t.   ||h - g_hat|| <= rho * ||g_hat||,   rho in [0, 1).

Its dual is one-dimensional: with ``d(a) = a g_r + (1 - a) g_c`` and ``R = rho ||g_hat||``,

    a* = argmin_{a in [0, 1]}  <d(a), g_hat> + R ||d(a)||,        h = g_hat + R d(a*) / ||d(a*)||.

(The paper's Eq. 3/13 writes argmax, a sign slip; docs/harmonic_gradient.md has the derivation.) The
minimiser has a closed form in the three Gram scalars ``<g_r, g_r>``, ``<g_r, g_c>``, ``<g_c, g_c>``, so
the whole solve is three dot products (accumulated in float64) and scalar tensor arithmetic on the
gradients' device: no iterations and no host synchronisation, so it runs on CUDA and under torch.compile.

Degenerate cases (all documented in docs/harmonic_gradient.md and tested):

* ``rho = 0``, ``g_hat = 0``: ``h = g_hat``.
* ``||d(a*)|| <= DEGENERATE_TOL * (||g_r|| + ||g_c||)``: no first-order direction improves both
  objectives beyond what ``g_hat`` already does (``g_r = 0``, ``g_c = 0``, or anti-parallel gradients
  that cancel); then ``h = g_hat``, the Lagrangian step.
* ``g_r = g_c`` (``A = 0``): every ``a`` gives the same ``d``; ``a* = 1/2``.
* Non-finite input (any NaN/inf in the gradients, the multiplier or rho): ``h`` is NaN everywhere and
  ``stats.finite`` is False, never a partially wrong step. The optimizer wrapper turns this into an error
  or a skipped step (its ``nonfinite`` option).
"""

from __future__ import annotations

import functools
import math
import threading
import warnings
from typing import Any, NamedTuple

import torch
from torch import Tensor

from .validation import check_bool, check_scalar

__all__ = [
    "DEGENERATE_TOL",
    "PIVOT_TOL",
    "HarmonicStats",
    "HarmonicStatsK",
    "adaptive_rho",
    "adaptive_rho_k",
    "batched_gram",
    "batched_gram_matrix",
    "check_rho",
    "combination_weights",
    "combine",
    "combine_k",
    "gram",
    "gram_matrix",
    "gram_matrix_lists",
    "gram_matrix_sum",
    "gram_sum",
    "harmonic_gradient",
    "harmonic_weights",
    "harmonic_weights_k",
]

#: Relative size of ``||d(a*)||`` (against ``||g_r|| + ||g_c||``) below which the harmonic correction has no
#: direction and ``h = g_hat`` is returned. Gram scalars in float64 resolve ``||d||`` to about 1e-8 relative.
DEGENERATE_TOL = 1e-6

# Relative threshold on A = ||g_r - g_c||^2 against ||g_r||^2 + ||g_c||^2 below which g_r = g_c.
_EQUAL_TOL = 1e-12


class HarmonicStats(NamedTuple):
    """Diagnostics of one harmonic solve, all 0-d float64 tensors on the gradients' device.

    ``w_r``, ``w_c`` are the weights with ``h = w_r g_r + w_c g_c``; ``alpha`` is a*; ``cos`` is cos(g_r, g_c)
    (0 when either gradient is zero); ``rho`` the trust-region radius factor used; ``norm_ratio`` is
    ``||h|| / ||g_hat||`` (1 when ``g_hat = 0``); ``dot_r``, ``dot_c`` are ``<g_r, h>``, ``<g_c, h>``, the
    first-order decreases of the two losses; ``finite`` is False when any input was non-finite.
    """

    w_r: Tensor
    w_c: Tensor
    alpha: Tensor
    cos: Tensor
    rho: Tensor
    norm_ratio: Tensor
    dot_r: Tensor
    dot_c: Tensor
    finite: Tensor


def _is_concrete_cpu(x) -> bool:
    """Whether a tensor can be checked without a device sync (and outside a compiled graph)."""
    return isinstance(x, Tensor) and x.device.type == "cpu" and not torch.compiler.is_compiling()


def check_rho(rho, name: str = "rho") -> None:
    """A trust-region radius: a number or scalar tensor in [0, 1) (accelerator tensors unchecked: no sync)."""
    check_scalar(name, rho, low=0.0, high=1.0, high_open=True)


def _check_multiplier(multiplier) -> None:
    # NaN/inf multipliers are a non-finite input, handled by the NaN policy rather than rejected here
    check_scalar("multiplier", multiplier, low=0.0, allow_nonfinite=True, meaning=" (the Lagrange multiplier lambda)")


def _check_pair(g_r: Tensor, g_c: Tensor) -> None:
    if not isinstance(g_r, Tensor) or not isinstance(g_c, Tensor):
        raise TypeError(
            f"g_r and g_c must be tensors, got {type(g_r).__name__} and {type(g_c).__name__}"
        )
    if g_r.shape != g_c.shape:
        raise ValueError(
            f"g_r and g_c must have the same shape, got g_r {tuple(g_r.shape)} and g_c {tuple(g_c.shape)}"
        )
    if g_r.dtype != g_c.dtype or g_r.device != g_c.device:
        raise ValueError(
            f"g_r and g_c must share dtype and device, got {g_r.dtype}/{g_r.device} and {g_c.dtype}/{g_c.device}"
        )
    if not g_r.is_floating_point():
        raise ValueError(f"g_r and g_c must be floating point, got {g_r.dtype}")


_GRAM_CHUNK = 1 << 18  # CPU: per chunk a [2, chunk] buffer of the gradients' dtype and a float64 one (4 MiB)


def gram(g_r: Tensor, g_c: Tensor) -> Tensor:
    """The Gram scalars ``(<g_r, g_r>, <g_r, g_c>, <g_c, g_c>)`` as a float64 tensor of shape ``[3]``.

    Inputs of any shape are flattened. Products of float32 (or lower) values are exact in float64, so
    the only rounding is the float64 accumulation. See :func:`gram_sum` for how it is computed.
    """
    return gram_sum((g_r,), (g_c,))


def gram_sum(grads_r, grads_c) -> Tensor:
    """The Gram scalars of the concatenations of two paired lists of tensors, without concatenating them.

    ``grads_r[i]`` and ``grads_c[i]`` have equal shapes (e.g. one parameter tensor's two gradients); the
    result, float64 of shape ``[3]``, is ``gram(cat(grads_r), cat(grads_c))``. On the CPU the pairs are packed
    chunk by chunk into cached buffers (one concatenation and one cast to float64 per chunk, then three dot
    products), whatever the number and sizes of the tensors, and no float64 copy of a whole gradient. On
    accelerators (and under torch.compile) every pair is cast in one pass and reduced by three dot products
    (no per-chunk launches).
    """
    pairs = [(a.reshape(-1), b.reshape(-1)) for a, b in zip(grads_r, grads_c) if a.numel()]
    if not pairs:
        return torch.zeros(3, dtype=torch.float64, device=grads_r[0].device if len(grads_r) else None)
    if pairs[0][0].device.type == "cpu" and not torch.compiler.is_compiling():
        return _packed_gram(pairs)
    parts = []
    for a, b in pairs:
        a, b = a.to(torch.float64), b.to(torch.float64)
        parts.append(torch.stack((a @ a, a @ b, b @ b)))
    return parts[0] if len(parts) == 1 else torch.stack(parts).sum(0)


def _packed_gram(pairs: list[tuple[Tensor, Tensor]]) -> Tensor:
    """:func:`gram_sum` of flat CPU pairs, chunk by chunk: each chunk's pieces of ``g_r`` then of ``g_c`` are
    concatenated into a cached buffer of their dtype (one copy call), cast into the cached float64 ``[2, chunk]``
    buffer (one vectorised cast) and reduced by three float64 dot products."""
    dtype = pairs[0][0].dtype
    if any(a.dtype != dtype or b.dtype != dtype for a, b in pairs):
        pairs = [(a.to(torch.float64), b.to(torch.float64)) for a, b in pairs]  # mixed dtypes: exact in float64
    parts, fill, pieces_r, pieces_c = [], 0, [], []
    for a, b in pairs:
        n, start = a.numel(), 0
        while start < n:
            width = min(_GRAM_CHUNK - fill, n - start)
            pieces_r.append(a if width == n else a.narrow(0, start, width))
            pieces_c.append(b if width == n else b.narrow(0, start, width))
            fill, start = fill + width, start + width
            if fill == _GRAM_CHUNK:
                parts.append(_chunk_gram(pieces_r, pieces_c, fill))
                fill, pieces_r, pieces_c = 0, [], []
    if fill:
        parts.append(_chunk_gram(pieces_r, pieces_c, fill))
    return parts[0] if len(parts) == 1 else torch.stack(parts).sum(0)


def _chunk_gram(pieces_r: list[Tensor], pieces_c: list[Tensor], width: int) -> Tensor:
    packed = _gram_buffer(pieces_r[0].dtype).narrow(0, 0, 2 * width)
    torch.cat(pieces_r + pieces_c, out=packed)
    if packed.dtype != torch.float64:  # float64 gradients are packed straight into the float64 buffer
        packed = _gram_buffer(torch.float64).narrow(0, 0, 2 * width).copy_(packed)
    a, b = packed.view(2, width).unbind(0)
    return torch.stack((a.dot(a), a.dot(b), b.dot(b)))


_GRAM_BUFFERS = threading.local()


def _thread_cache(name: str) -> dict:
    """This thread's cache dict ``name`` of the Gram's buffers and block plans (created on first use)."""
    cache = getattr(_GRAM_BUFFERS, name, None)
    if cache is None:
        cache = {}
        setattr(_GRAM_BUFFERS, name, cache)
    return cache


def _cached_buffer(shape: tuple[int, ...], dtype: torch.dtype) -> Tensor:
    """This thread's cached buffer of ``shape`` and ``dtype`` (a fresh buffer per call costs page faults)."""
    buffers = _thread_cache("buffers")
    buf = buffers.get((shape, dtype))
    if buf is None:
        buf = buffers[(shape, dtype)] = torch.empty(shape, dtype=dtype)
    return buf


def _gram_buffer(dtype: torch.dtype) -> Tensor:
    """The cached flat buffer of ``2 * chunk`` entries of ``dtype`` that :func:`gram_sum` packs into."""
    return _cached_buffer((2 * _GRAM_CHUNK,), dtype)


def batched_gram(g_r: Tensor, g_c: Tensor) -> Tensor:
    """Gram scalars over the last dimension, shape ``[..., 3]`` (float64): many independent solves at once."""
    a, b = g_r.to(torch.float64), g_c.to(torch.float64)
    return torch.stack(((a * a).sum(-1), (a * b).sum(-1), (b * b).sum(-1)), dim=-1)


class _TensorOps:
    """Scalar arithmetic on 0-d device tensors: no host synchronisation, traceable by torch.compile."""

    where = staticmethod(torch.where)
    sqrt = staticmethod(torch.sqrt)

    @staticmethod
    def clamp(x, lo=None, hi=None):
        return torch.clamp(x, min=lo, max=hi)

    @staticmethod
    def all_finite(*xs):
        flag = torch.isfinite(xs[0])
        for x in xs[1:]:
            flag = flag & torch.isfinite(x)
        return flag


class _FloatOps:
    """The same arithmetic on Python floats: for CPU tensors, where reading them costs nothing and a
    few dozen 0-d tensor ops would cost more than the solve."""

    sqrt = staticmethod(math.sqrt)

    @staticmethod
    def where(cond, a, b):
        return a if cond else b

    @staticmethod
    def clamp(x, lo=None, hi=None):
        if lo is not None and not x >= lo:  # NaN stays NaN
            x = lo if x < lo else x
        if hi is not None and x > hi:
            x = hi
        return x

    @staticmethod
    def all_finite(*xs):
        return all(math.isfinite(x) for x in xs)


class _Solution(NamedTuple):
    """What :func:`_solve` returns: the weights of h = w_r g_r + w_c g_c and the diagnostics."""

    w_r: Any
    w_c: Any
    alpha: Any
    cos: Any
    norm_ratio: Any
    rho: Any
    dot_r: Any
    dot_c: Any
    h_norm: Any
    finite: Any


def _solve(g_rr, g_rc, g_cc, lam, rho, rho0, ops):
    """Closed-form minimiser of the dual F(a) = <d(a), g_hat> + R ||d(a)|| and the diagnostics.

    Written once for both op sets (0-d float64 tensors or Python floats). ``rho0`` not None means the
    adaptive radius rho0 * sin(phi / 2) replaces ``rho``. Every division has a guarded denominator, as
    ``where`` evaluates both branches.
    """
    finite = ops.all_finite(g_rr, g_rc, g_cc, lam, rho if rho0 is None else rho0)
    if ops is _FloatOps and not finite:
        nan = math.nan
        return _Solution(nan, nan, nan, nan, nan, rho if rho0 is None else nan, nan, nan, nan, False)

    norm_prod = ops.sqrt(ops.clamp(g_rr * g_cc, 0.0))
    cos = ops.where(norm_prod > 0, ops.clamp(g_rc / ops.where(norm_prod > 0, norm_prod, 1.0), -1.0, 1.0), 0.0 * g_rc)
    if rho0 is not None:
        rho = rho0 * ops.sqrt(ops.clamp((1.0 - cos) * 0.5, 0.0))

    a = g_rr - 2.0 * g_rc + g_cc  # ||g_r - g_c||^2
    b = g_rc - g_cc  # <g_r - g_c, g_c>
    p1 = g_rr + (lam - 1.0) * g_rc - lam * g_cc  # <g_r - g_c, g_hat>
    delta = ops.clamp(g_rr * g_cc - g_rc * g_rc, 0.0)
    ghat_sq = ops.clamp(g_rr + 2.0 * lam * g_rc + lam * lam * g_cc, 0.0)
    radius = rho * ops.sqrt(ghat_sq)

    # Stationary point of F; F' keeps the sign of p1 everywhere when R^2 A <= p1^2 (F monotone).
    equal = a <= _EQUAL_TOL * (g_rr + g_cc)
    denom = radius * radius * a - p1 * p1
    monotone = denom <= 0
    # p1 sqrt(delta / denom) as p1 sqrt(delta) / sqrt(denom): with a tiny radius denom can be subnormal, and
    # delta / denom then overflows to inf, which times p1 = 0 is NaN
    interior = ops.clamp(
        (-b - p1 * ops.sqrt(delta) / ops.sqrt(ops.where(monotone, 1.0, denom))) / ops.where(equal, 1.0, a), 0.0, 1.0
    )
    alpha = ops.where(equal, 0.5 + 0.0 * a, ops.where(monotone, ops.where(p1 > 0, 0.0 * a, 1.0 + 0.0 * a), interior))

    # ||d(a*)|| from the convex-combination form: exact when d(a*) is g_r or g_c.
    beta = 1.0 - alpha
    d_norm = ops.sqrt(ops.clamp(alpha * alpha * g_rr + 2.0 * alpha * beta * g_rc + beta * beta * g_cc, 0.0))
    degenerate = d_norm <= DEGENERATE_TOL * (ops.sqrt(g_rr) + ops.sqrt(g_cc))
    step = ops.where(degenerate, 0.0 * d_norm, radius / ops.where(degenerate, 1.0, d_norm))

    w_r = 1.0 + step * alpha
    w_c = lam + step * beta
    dot_r = w_r * g_rr + w_c * g_rc
    dot_c = w_r * g_rc + w_c * g_cc
    h_norm = ops.sqrt(ops.clamp(w_r * w_r * g_rr + 2.0 * w_r * w_c * g_rc + w_c * w_c * g_cc, 0.0))
    ghat_pos = ghat_sq > 0
    norm_ratio = ops.where(ghat_pos, h_norm / ops.sqrt(ops.where(ghat_pos, ghat_sq, 1.0)), 1.0 + 0.0 * h_norm)
    # finite inputs must give finite weights; should the arithmetic ever not, the flag says so (no silent NaN)
    finite = (finite and ops.all_finite(w_r, w_c)) if ops is _FloatOps else finite & ops.all_finite(w_r, w_c)
    return _Solution(w_r, w_c, alpha, cos, norm_ratio, rho, dot_r, dot_c, h_norm, finite)


def _host_scalars(g: Tensor, multiplier, rho) -> tuple[list[float], float, float] | None:
    """The solve's inputs as Python floats when reading them costs no device sync, else None."""
    if not _is_concrete_cpu(g) or g.shape != (3,):
        return None
    scalars = []
    for x in (multiplier, rho):
        if isinstance(x, (int, float)):
            scalars.append(float(x))
        elif _is_concrete_cpu(x):
            scalars.append(float(x))
        else:
            return None
    return g.tolist(), scalars[0], scalars[1]


def harmonic_weights(g: Tensor, multiplier, rho0=None, *, adaptive: bool = False, rho=None) -> HarmonicStats:
    """Solve the dual of Eq. (1) in closed form from the Gram scalars ``g = (g_rr, g_rc, g_cc)``.

    Returns the weights ``(w_r, w_c)`` with ``h = w_r g_r + w_c g_c`` and the diagnostics as float64
    tensors on ``g``'s device. ``g`` may carry batch dimensions (shape ``[..., 3]``, e.g. from
    :func:`batched_gram`), with ``multiplier`` and ``rho0`` broadcastable to ``g.shape[:-1]``: each batch
    entry is an independent solve. The trust region's radius factor is ``rho0 * sin(phi / 2)`` with
    ``adaptive=True`` (paper App. B.4), else ``rho0`` itself. On an accelerator (or under torch.compile) all
    arithmetic is device tensor arithmetic and nothing is read back to the host; for a single solve on the CPU
    the same formulas run on Python floats. Arguments are not validated here (see :func:`harmonic_gradient`).
    ``rho=`` is the deprecated (0.1) keyword of ``rho0``.
    """
    if rho is not None:
        if rho0 is not None:
            raise TypeError("harmonic_weights takes rho0, or its deprecated name rho, not both")
        warnings.warn("harmonic_weights(rho=...) is deprecated: the argument is rho0 (the radius factor, made "
                      "adaptive by adaptive=True)", DeprecationWarning, stacklevel=2)
        rho0 = rho
    if rho0 is None:
        raise TypeError("harmonic_weights() missing the argument rho0")
    host = _host_scalars(g, multiplier, rho0)
    if host is not None:
        (g_rr, g_rc, g_cc), lam, rho_f = host
        out = _solve(g_rr, g_rc, g_cc, lam, rho_f, rho_f if adaptive else None, _FloatOps)
        solution = _Solution(*torch.tensor(out[:-1], dtype=torch.float64).unbind(), finite=torch.tensor(out.finite))
    else:
        g = g.to(torch.float64)
        g_rr, g_rc, g_cc = g.unbind(-1)
        lam = torch.as_tensor(multiplier, dtype=torch.float64, device=g.device).expand_as(g_rr)
        rho_t = torch.as_tensor(rho0, dtype=torch.float64, device=g.device).expand_as(g_rr)
        solution = _solve(g_rr, g_rc, g_cc, lam, rho_t, rho_t if adaptive else None, _TensorOps)
        nan = torch.full_like(g_rr, math.nan)
        solution = solution._replace(**{name: torch.where(solution.finite, getattr(solution, name), nan)
                                        for name in solution._fields if name not in ("rho", "finite")})
    return HarmonicStats(w_r=solution.w_r, w_c=solution.w_c, alpha=solution.alpha, cos=solution.cos,
                         rho=solution.rho, norm_ratio=solution.norm_ratio, dot_r=solution.dot_r,
                         dot_c=solution.dot_c, finite=solution.finite)


def combine(w_r: Tensor, w_c: Tensor, g_r: Tensor, g_c: Tensor) -> Tensor:
    """``w_r g_r + w_c g_c`` computed in at least float32 and returned in the gradients' dtype."""
    work = torch.promote_types(g_r.dtype, torch.float32)
    w_r, w_c = combination_weights(w_r, w_c, work)
    h = g_r.to(work) * w_r
    if isinstance(w_c, float):
        h.add_(g_c.to(work), alpha=w_c)  # in place: one n-vector written, not three
    else:
        h.addcmul_(g_c.to(work), w_c)
    return h.to(g_r.dtype)


def combination_weights(w_r: Tensor, w_c: Tensor, dtype: torch.dtype):
    """The weights of ``h = w_r g_r + w_c g_c`` as the combination should take them: Python floats on the CPU
    (reading them costs no sync, and a scalar multiplies without a 0-d tensor broadcast), else 0-d tensors of
    ``dtype`` on their device (no host read; also under torch.compile)."""
    if w_r.device.type == "cpu" and not torch.compiler.is_compiling():
        return float(w_r), float(w_c)
    return w_r.to(dtype), w_c.to(dtype)


def adaptive_rho(g_r: Tensor, g_c: Tensor, rho0) -> Tensor:
    """``rho0 * sin(phi / 2)``, phi the angle between ``g_r`` and ``g_c`` (paper App. B.4), a float64 0-d tensor.

    Aligned gradients get ``rho = 0`` (the Lagrangian step), opposed ones ``rho -> rho0``. When either
    gradient is zero the angle is undefined and cos is taken as 0.
    """
    _check_pair(g_r, g_c)
    check_rho(rho0, "rho0")
    return harmonic_weights(gram(g_r, g_c), 0.0, rho0, adaptive=True).rho


def harmonic_gradient(
    g_r: Tensor,
    g_c: Tensor,
    multiplier,
    rho,
    *,
    adaptive: bool = False,
    return_stats: bool = False,
) -> Tensor | tuple[Tensor, HarmonicStats]:
    """The harmonic gradient ``h`` of paper Eq. (1) for two gradients of equal shape, or for K cost gradients.

    Args:
        g_r: gradient of the reward loss.
        g_c: gradient of the (unscaled) cost loss, same shape, dtype and device as ``g_r``; or K cost gradients
            stacked, shape ``(K, *g_r.shape)``, for the K-constraint step max_h min_i <g_i, h> over the same trust
            region around ``g_hat = g_r + sum_k lambda_k g_k`` (:func:`harmonic_weights_k`, exact face enumeration).
        multiplier: the Lagrange multiplier ``lambda >= 0`` (float or scalar tensor); with stacked ``g_c``, a
            tensor or sequence of shape ``(K,)`` (a number is used for every cost).
        rho: trust-region factor in ``[0, 1)`` (float or scalar tensor, e.g. from :func:`adaptive_rho`).
        adaptive: read ``rho`` as rho0 and use ``rho0 * sin(phi / 2)`` (paper App. B.4), from the same Gram.
        return_stats: also return the :class:`HarmonicStats` diagnostics (:class:`HarmonicStatsK` with stacked
            ``g_c``).

    Returns:
        ``h`` with the dtype of the inputs (and the stats when asked). ``rho = 0`` gives ``g_r + lambda g_c``.

    Raises:
        ValueError: mismatched shapes, ``rho`` outside ``[0, 1)`` or a negative multiplier (scalar tensors on
            an accelerator are not checked, to avoid a host synchronisation).

    Example:
        >>> g_r, g_c = torch.tensor([1.0, 0.0]), torch.tensor([-0.5, 1.0])
        >>> h = harmonic_gradient(g_r, g_c, multiplier=1.0, rho=0.5)
        >>> bool((g_r @ h > 0) and (g_c @ h > 0))
        True
    """
    if isinstance(g_r, Tensor) and isinstance(g_c, Tensor) and g_c.dim() == g_r.dim() + 1:
        k = _check_stack(g_r, g_c)
        lam = _multipliers(multiplier, k, g_r.device)
        check_bool("adaptive", adaptive)
        check_rho(rho, "rho0" if adaptive else "rho")
        stats_k = harmonic_weights_k(gram_matrix(g_r, g_c), lam, rho, adaptive=adaptive)
        h = combine_k(stats_k.weights, g_r, g_c)
        return (h, stats_k) if return_stats else h
    _check_pair(g_r, g_c)
    _check_multiplier(multiplier)
    check_bool("adaptive", adaptive)
    check_rho(rho, "rho0" if adaptive else "rho")
    stats = harmonic_weights(gram(g_r, g_c), multiplier, rho, adaptive=adaptive)
    h = combine(stats.w_r, stats.w_c, g_r, g_c)
    return (h, stats) if return_stats else h


# --- K cost objectives ---------------------------------------------------------------------------------------
#
# The step for a reward gradient g_r and K cost gradients g_1..g_K (docs/harmonic_gradient.md, "K cost
# objectives"): alpha* = argmin over the (K+1)-simplex of F(a) = <d(a), g_hat> + R ||d(a)||, d(a) = sum_i a_i g_i,
# found by enumerating the 2^(K+1) - 1 faces of the simplex, each with a closed-form minimiser on its affine hull,
# and keeping the candidate with the lowest F. Everything is batched 0-d/small-matrix float64 tensor arithmetic
# on the Gram's device: no host read, no Python branch on a tensor value (torch.compile(fullgraph=True) traces
# it, tests/test_harmonic_k.py checks).

#: Pivot threshold of the per-face solves, relative to the largest squared gradient norm: a face whose gradients
#: are affinely dependent to this precision is solved on the subspace its independent gradients span (its
#: subfaces hold an optimum then; docs/harmonic_gradient.md section 7).
PIVOT_TOL = 1e-13


class HarmonicStatsK(NamedTuple):
    """Diagnostics of a K-cost harmonic solve: float64 tensors on the Gram's device (bool for the flags), with the
    batch shape ``...`` of the Gram ``[..., K+1, K+1]``; index 0 of an objective axis is the reward, 1..K the costs.

    ``weights`` ``[..., K+1]``: ``h = w_r g_r + sum_k w_k g_k``; ``alpha`` ``[..., K+1]``: the dual weights a* on
    the simplex (its support is the active face); ``dots`` ``[..., K+1]``: ``<g_i, h>``, the first-order decrease
    of each loss along ``-h``; ``value``: their minimum, the worst-case decrease; ``lambda_eff`` ``[..., K]``:
    ``w_k / w_r``, the multipliers of a Lagrangian step with the direction of ``h`` (``w_r >= 1`` always);
    ``cos`` ``[..., K]``: cos(g_r, g_k) (0 when either is zero); ``rho``: the radius factor used; ``norm_ratio``:
    ``||h|| / ||g_hat||`` (1 when ``g_hat = 0``); ``degenerate``: ``||d(a*)||`` below ``DEGENERATE_TOL`` (no
    direction improves every objective, section 7 of the doc); ``finite``: False when any input was non-finite
    (every float field is then NaN, ``rho`` too unless it was given rather than adaptive).

    ``w_r``, ``w_c``, ``dot_r``, ``dot_c`` name the reward's entry and the costs' entries ``[..., K]`` (for K = 1,
    ``w_c[..., 0]`` is :class:`HarmonicStats`'s ``w_c``).
    """

    weights: Tensor
    alpha: Tensor
    dots: Tensor
    value: Tensor
    lambda_eff: Tensor
    cos: Tensor
    rho: Tensor
    norm_ratio: Tensor
    degenerate: Tensor
    finite: Tensor

    @property
    def w_r(self) -> Tensor:
        return self.weights[..., 0]

    @property
    def w_c(self) -> Tensor:
        return self.weights[..., 1:]

    @property
    def dot_r(self) -> Tensor:
        return self.dots[..., 0]

    @property
    def dot_c(self) -> Tensor:
        return self.dots[..., 1:]


def _check_stack(g_r: Tensor, g_c: Tensor) -> int:
    """``g_c`` stacks K cost gradients of ``g_r``'s shape along a new leading dimension; returns K."""
    if not isinstance(g_r, Tensor) or not isinstance(g_c, Tensor):
        raise TypeError(f"g_r and g_c must be tensors, got {type(g_r).__name__} and {type(g_c).__name__}")
    if g_c.dim() != g_r.dim() + 1 or g_c.shape[1:] != g_r.shape or g_c.shape[0] < 1:
        raise ValueError(f"g_c must have g_r's shape or be K >= 1 of them stacked (K, *g_r.shape), got g_r "
                         f"{tuple(g_r.shape)} and g_c {tuple(g_c.shape)}")
    if g_r.dtype != g_c.dtype or g_r.device != g_c.device:
        raise ValueError(f"g_r and g_c must share dtype and device, got {g_r.dtype}/{g_r.device} and "
                         f"{g_c.dtype}/{g_c.device}")
    if not g_r.is_floating_point():
        raise ValueError(f"g_r and g_c must be floating point, got {g_r.dtype}")
    return g_c.shape[0]


def _multipliers(multiplier, k: int, device) -> Tensor:
    """The K multipliers as a float64 tensor ``[K]`` (a number or a one-element tensor is used for every cost).
    Negative values are refused where they can be read without a sync; NaN and +inf go to the NaN policy."""
    if isinstance(multiplier, (list, tuple)):
        multiplier = torch.tensor([float(x) for x in multiplier], dtype=torch.float64)
    if isinstance(multiplier, bool) or not isinstance(multiplier, (int, float, Tensor)):
        raise TypeError(f"multiplier must be a number >= 0, a sequence of K of them or a tensor of shape (K,), got "
                        f"{type(multiplier).__name__} {multiplier!r}")
    lam = torch.as_tensor(multiplier, dtype=torch.float64, device=device)
    if lam.numel() == 1:
        lam = lam.reshape(()).expand(k)
    elif lam.shape != (k,):
        raise ValueError(f"multiplier must be a scalar or have shape ({k},) (one lambda per cost), got a tensor of "
                         f"shape {tuple(lam.shape)}")
    if _is_concrete_cpu(lam):
        bad = [float(x) for x in lam.tolist() if x < 0]  # NaN compares False: left to the NaN policy
        if bad:
            raise ValueError(f"multiplier must be >= 0 (the Lagrange multipliers lambda_k), got {bad[0]!r}")
    return lam


def gram_matrix(g_r: Tensor, g_c: Tensor) -> Tensor:
    """The float64 Gram matrix ``[K+1, K+1]`` of ``(g_r, g_c[0], ..., g_c[K-1])`` for ``g_c`` of shape
    ``(K, *g_r.shape)``; inputs are flattened, products accumulated in float64 (see :func:`gram`)."""
    _check_stack(g_r, g_c)
    return gram_matrix_sum([torch.cat((g_r.unsqueeze(0), g_c))])


def gram_matrix_sum(stacks) -> Tensor:
    """``sum_p G_p G_p^T`` in float64 for a sequence of stacked gradients ``G_p`` of shape ``(K+1, *shape_p)``
    (one parameter tensor's reward and cost gradients, row 0 the reward): the Gram of the concatenated
    gradients without concatenating them, shape ``[K+1, K+1]``. Each stack is cast to float64 once."""
    parts = [s.reshape(s.shape[0], -1).to(torch.float64) for s in stacks]
    parts = [p for p in parts if p.shape[1]] or parts[:1]
    total = parts[0] @ parts[0].mT
    for p in parts[1:]:
        total = total + p @ p.mT
    return total


def gram_matrix_lists(grads) -> Tensor:
    """The float64 Gram matrix ``[K+1, K+1]`` of K+1 objectives' gradients given as paired lists, ``grads[i][p]``
    objective i's gradient of parameter tensor p (equal shapes across i; row 0 the reward): the Gram of the
    concatenated gradients without concatenating or stacking them, as :func:`gram_sum` is for two. On the CPU the
    pieces are cast straight from the gradients into a cached float64 block of ``_GRAM_BLOCK`` columns (one
    multi-tensor copy per block, from a layout planned once per set of shapes: :func:`_gram_plan`), and each
    full block is added by one float64 matrix product (the float32 products exact, accumulated in float64; no
    packed copy of the gradients, whose round trip through memory is most of the cost right after a backward);
    elsewhere each parameter's gradients are stacked, cast and multiplied (:func:`gram_matrix_sum`)."""
    m = len(grads)
    n_params = len(grads[0])
    if any(len(row) != n_params for row in grads):
        raise ValueError(f"every objective needs one gradient per parameter tensor, got {[len(r) for r in grads]}")
    cols = [[row[j] for row in grads] for j in range(n_params) if grads[0][j].numel()]
    if not cols:
        return torch.zeros(m, m, dtype=torch.float64, device=grads[0][0].device if n_params else None)
    if cols[0][0].device.type != "cpu" or torch.compiler.is_compiling():
        return gram_matrix_sum([torch.stack([g.reshape(-1) for g in col]) for col in cols])
    total = torch.zeros(m, m, dtype=torch.float64)
    for dsts, pieces, block in _gram_plan(m, tuple(g.shape for col in cols for g in col)):
        # one multi-tensor cast-copy per block, then one float64 product
        torch._foreach_copy_(dsts, [cols[j][i] if start is None else cols[j][i].reshape(-1).narrow(0, start, width)
                                    for j, i, start, width in pieces])
        total.addmm_(block, block.mT)
    return (total + total.mT) * 0.5  # exactly symmetric (the product's two triangles may round apart)


#: CPU: width of the float64 blocks of :func:`gram_matrix_lists` (K + 1 rows of it stay in cache)
_GRAM_BLOCK = 1 << 15


def _gram_plan(m: int, shapes: tuple) -> list:
    """How :func:`gram_matrix_lists` casts gradients of ``shapes`` (``m`` per parameter tensor, in column order)
    into this thread's cached float64 ``[m, _GRAM_BLOCK]`` block, built once per layout: per filled block, the
    block's destination views, the sources that fill them (``(column, row, None, n)`` a whole gradient, copied
    as it is; ``(column, row, start, width)`` a flat slice of one split across blocks) and the filled part of
    the block."""
    key = (m, _GRAM_BLOCK, shapes)
    plans = _thread_cache("plans")
    plan = plans.get(key)
    if plan is not None:
        return plan
    block = _cached_buffer((m, _GRAM_BLOCK), torch.float64)
    plan, dsts, pieces, fill = [], [], [], 0
    for j in range(len(shapes) // m):
        col_shapes = shapes[j * m:(j + 1) * m]
        n, start = math.prod(col_shapes[0]), 0
        while start < n:
            width = min(_GRAM_BLOCK - fill, n - start)
            whole = width == n
            pieces += [(j, i, None if whole else start, width) for i in range(m)]
            dsts += [block[i].narrow(0, fill, width).view(col_shapes[i] if whole else (width,)) for i in range(m)]
            fill, start = fill + width, start + width
            if fill == _GRAM_BLOCK:
                plan.append((dsts, pieces, block))
                dsts, pieces, fill = [], [], 0
    if fill:
        plan.append((dsts, pieces, block.narrow(1, 0, fill)))
    if len(plans) >= 16:  # layouts come and go (tests, several models): keep the cache bounded
        plans.clear()
    plans[key] = plan
    return plan


def batched_gram_matrix(grads: Tensor) -> Tensor:
    """Gram matrices over the last dimension of ``grads`` ``[..., K+1, n]`` (row 0 the reward), shape
    ``[..., K+1, K+1]`` in float64: many independent K-cost solves at once."""
    g = grads.to(torch.float64)
    return g @ g.mT


def _faces(m: int, device) -> tuple[Tensor, Tensor, Tensor]:
    """The ``2^m - 1`` nonempty faces of the m-simplex as a membership mask ``[F, m]``, the one-hot of each face's
    first member ``[F, m]`` and the basis ``N [F, m, m]`` of its directions: column j is ``e_j - e_first`` for the
    other members j, zero otherwise. Built on ``device`` by arithmetic (no host-to-device copy)."""
    codes = torch.arange(1, 2 ** m, device=device)
    bits = torch.arange(m, device=device)
    mask = ((codes[:, None] >> bits) & 1).bool()
    first = mask & (mask.cumsum(-1) == 1)
    others = (mask & ~first).to(torch.float64)
    basis = torch.diag_embed(others) - first.to(torch.float64)[:, :, None] * others[:, None, :]
    return mask, first.to(torch.float64), basis


def _guarded_solve(a: Tensor, y: Tensor, tol: Tensor) -> Tensor:
    """A solution of ``a x = y`` for batched symmetric positive semidefinite ``a [..., n, n]`` and ``y [..., n, r]``
    by Gaussian elimination without pivoting (a PSD matrix's pivots are its Schur complements, >= 0). A pivot at
    or below ``tol`` (broadcast against ``a[..., 0, 0]``) marks a dependent column: its unknown is set to 0 and
    its row is not used, so a consistent singular system (``y`` in the range of ``a``) gets a basic solution and
    nothing divides by a vanishing number. The loop runs over the (Python int) size only."""
    a, y = a.clone(), y.clone()
    n = a.shape[-1]
    inverses = []
    for j in range(n):
        pivot = a[..., j, j]
        ok = pivot > tol
        inv = torch.where(ok, 1.0 / torch.where(ok, pivot, 1.0), 0.0)
        inverses.append(inv)
        if j + 1 < n:
            factor = (a[..., j + 1:, j] * inv[..., None])[..., None]
            a[..., j + 1:, :] -= factor * a[..., j:j + 1, :]
            y[..., j + 1:, :] -= factor * y[..., j:j + 1, :]
    x = torch.zeros_like(y)
    for j in reversed(range(n)):
        rest = y[..., j, :] - (a[..., j, j + 1:, None] * x[..., j + 1:, :]).sum(-2)
        x[..., j, :] = rest * inverses[j][..., None]
    return x


def _quad(x: Tensor, m: Tensor) -> Tensor:
    """``x^T M x`` over the last dimension for candidates ``x [..., F, m]`` and ``M [..., m, m]``, clamped at 0."""
    return ((x @ m) * x).sum(-1).clamp(min=0.0)


def _quad1(x: Tensor, m: Tensor) -> Tensor:
    """``x^T M x`` for one vector ``x [..., m]`` per Gram ``M [..., m, m]``."""
    return _quad(x[..., None, :], m)[..., 0]


def harmonic_weights_k(gram: Tensor, multiplier, rho0, *, adaptive: bool = False) -> HarmonicStatsK:
    """Solve the K-cost harmonic step exactly from the Gram matrix ``gram [..., K+1, K+1]`` (row/column 0 the
    reward gradient, 1..K the cost gradients, e.g. from :func:`gram_matrix`, :func:`gram_matrix_sum` or
    :func:`batched_gram_matrix`).

    ``multiplier`` broadcasts to ``[..., K]`` (a number, ``[K]``, or per batch entry), ``rho0`` to ``[...]``.
    With ``adaptive=True`` the radius factor is ``rho0 * sin(phi_max / 2)``, phi_max the largest angle between
    ``g_r`` and any ``g_k`` (the paper's App. B.4 rule for K = 1). Returns :class:`HarmonicStatsK`; the step is
    ``h = weights[..., 0] g_r + sum_k weights[..., k] g_k`` (:func:`combine_k`, per parameter tensor). On an
    accelerator, for a batch of Grams and under torch.compile all arithmetic is float64 tensor arithmetic on
    ``gram``'s device, with no host synchronisation; each batch entry is an independent solve. A single solve on
    the CPU (a ``[K+1, K+1]`` Gram, the multipliers and ``rho0`` readable without a sync) runs the same face
    enumeration in Python float64 scalars (a few hundred float operations instead of a hundred 0-d tensor ops, several
    times faster; the same result to rounding, tests/test_backward_k.py) and returns CPU tensors. The solve is not
    differentiated: the Gram is detached, so an ``h`` assembled from the weights carries gradients to the ``g_i``
    with the weights held constant. Arguments are not validated here
    (see :func:`harmonic_gradient`).

    Example:
        >>> g_r = torch.tensor([1.0, 0.0]); g_c = torch.tensor([[-0.2, 1.0], [-0.2, -1.0]])
        >>> stats = harmonic_weights_k(gram_matrix(g_r, g_c), [0.5, 0.2], 0.5)
        >>> lagrangian = g_c @ (g_r + 0.5 * g_c[0] + 0.2 * g_c[1])  # <g_k, g_hat>: the second cost gets worse
        >>> bool(stats.value > lagrangian.min()), stats.weights.shape  # the worst case is lifted
        (True, torch.Size([3]))
    """
    host = _host_inputs_k(gram, multiplier, rho0)
    if host is not None:
        return _weights_k_host(*host, adaptive)
    return _weights_k_tensor(gram, multiplier, rho0, adaptive)


def _weights_k_tensor(gram: Tensor, multiplier, rho0, adaptive: bool) -> HarmonicStatsK:
    """:func:`harmonic_weights_k` as float64 tensor arithmetic on the Gram's device (batched, sync-free, traceable)."""
    m_full = gram.detach().to(torch.float64)  # the weights are constants of autograd (as on today's host path)
    m = m_full.shape[-1]
    batch = m_full.shape[:-2]
    dev = m_full.device
    lam = torch.as_tensor(multiplier, dtype=torch.float64, device=dev).expand(*batch, m - 1)
    rho0 = torch.as_tensor(rho0, dtype=torch.float64, device=dev).expand(batch)
    finite = torch.isfinite(m_full).all(-1).all(-1) & torch.isfinite(lam).all(-1) & torch.isfinite(rho0)
    # non-finite entries are zeroed so that the arithmetic below stays finite; their outputs become NaN at the end
    mat = torch.where(finite[..., None, None], m_full, 0.0)
    lam = torch.where(finite[..., None], lam, 0.0)
    rho_in = torch.where(finite, rho0, 0.0)

    coef = torch.cat((torch.ones_like(lam[..., :1]), lam), -1)  # g_hat = sum_i coef_i g_i
    b = (mat @ coef[..., None])[..., 0]  # <g_i, g_hat>
    sq = torch.diagonal(mat, dim1=-2, dim2=-1).clamp(min=0.0)
    norms = sq.sqrt()
    ghat_sq = (coef * b).sum(-1).clamp(min=0.0)
    norm_prod = (sq[..., :1] * sq[..., 1:]).sqrt()
    cos = torch.where(norm_prod > 0, (mat[..., 0, 1:] / torch.where(norm_prod > 0, norm_prod, 1.0)).clamp(-1.0, 1.0),
                      0.0)
    rho = rho_in * ((1.0 - cos.amin(-1)) * 0.5).clamp(min=0.0).sqrt() if adaptive else rho_in
    radius = rho * ghat_sq.sqrt()

    # every face S at once: alpha = e_first + N z on its affine hull, min_z q^T z + R ||A z + a|| (section 7)
    mask, first, basis = _faces(m, dev)
    n_faces = mask.shape[0]
    mat_f = mat[..., None, :, :]
    hull = basis.mT @ mat_f @ basis  # N^T M N = A^T A
    q = (basis.mT @ b[..., None, :, None])[..., 0]  # N^T b = A^T g_hat
    m_first = (mat_f @ first[..., None])[..., 0]  # M e_first
    v = (basis.mT @ m_first[..., None])[..., 0]  # N^T M e_first = A^T a
    a_sq = (first * m_first).sum(-1)  # ||a||^2 = ||g_first||^2
    # the projection of g_hat on the cone {h: <g_i, h> >= 0}, for the degenerate case: min_{mu >= 0} mu^T M mu / 2
    # + b^T mu, face by face: M_SS mu_S = -b_S
    pair = (mask[:, :, None] & mask[:, None, :]).to(torch.float64)
    proj = mat_f * pair
    systems = torch.cat((hull, proj.expand_as(hull)), -3)
    rhs_face = torch.stack((q, v), -1)
    rhs_proj = torch.stack((-(mask * b[..., None, :]), torch.zeros_like(q)), -1)
    rhs = torch.cat((rhs_face, rhs_proj.expand_as(rhs_face)), -3)
    tol = (PIVOT_TOL * sq.amax(-1))[..., None]
    sol = _guarded_solve(systems, rhs, tol)
    x_q, x_v, mu = sol[..., :n_faces, :, 0], sol[..., :n_faces, :, 1], sol[..., n_faces:, :, 0]

    kappa = (q * x_q).sum(-1).clamp(min=0.0)  # q^T (A^T A)^+ q
    e = (a_sq - (v * x_v).sum(-1)).clamp(min=0.0).sqrt()  # distance from 0 to the affine hull of the face's g_i
    disc = radius[..., None] ** 2 - kappa  # > 0: the minimum on the hull is attained
    pos = disc > 0
    scale = torch.where(pos, e / torch.where(pos, disc, 1.0).sqrt(), 0.0)
    z = -scale[..., None] * x_q - x_v
    cand = first + (basis @ z[..., None])[..., 0]
    # candidates outside the simplex are pulled into it: any simplex point with its exact F is a valid upper
    # bound, and the optimum's own face gives it exactly, so the lowest evaluated F is the minimum
    cand = cand.clamp(min=0.0) * mask
    total = cand.sum(-1, keepdim=True)
    good = torch.isfinite(total) & (total > 0)
    cand = torch.where(good, cand / torch.where(good, total, 1.0), first)
    f_val = (cand * b[..., None, :]).sum(-1) + radius[..., None] * _quad(cand, mat).sqrt()
    best = f_val.argmin(-1, keepdim=True)
    alpha = torch.take_along_dim(cand, best[..., None], -2)[..., 0, :]

    d_norm = _quad1(alpha, mat).sqrt()
    total_norm = norms.sum(-1)
    degenerate = d_norm <= DEGENERATE_TOL * total_norm
    step = torch.where(degenerate, 0.0, radius / torch.where(degenerate, 1.0, d_norm))
    # degenerate: 0 is (nearly) a convex combination of the gradients, the best worst-case decrease is 0, and h
    # is g_hat if it already improves every objective (to DEGENERATE_TOL), else g_hat + G mu*, the point of the
    # cone {<g_i, h> >= 0} closest to g_hat, kept inside the trust region
    mu = torch.cat((mu.clamp(min=0.0) * mask, torch.zeros_like(mu[..., :1, :])), -2)
    obj = 0.5 * _quad(mu, mat) + (mu * b[..., None, :]).sum(-1)
    mu = torch.take_along_dim(mu, obj.argmin(-1, keepdim=True)[..., None], -2)[..., 0, :]
    mu_norm = _quad1(mu, mat).sqrt()
    shrink = torch.where(mu_norm > radius, radius / torch.where(mu_norm > 0, mu_norm, 1.0), 1.0)
    spread = DEGENERATE_TOL * total_norm * (total_norm + (coef * norms).sum(-1))
    project = degenerate & (b.amin(-1) < -spread)
    weights = coef + torch.where(project[..., None], shrink[..., None] * mu, step[..., None] * alpha)

    dots = (mat @ weights[..., None])[..., 0]
    h_norm = _quad1(weights, mat).sqrt()
    ghat_pos = ghat_sq > 0
    norm_ratio = torch.where(ghat_pos, h_norm / torch.where(ghat_pos, ghat_sq, 1.0).sqrt(), 1.0)
    lambda_eff = weights[..., 1:] / weights[..., :1]
    finite = finite & torch.isfinite(weights).all(-1)
    nan = math.nan

    def nan_out(x: Tensor) -> Tensor:
        return torch.where(finite.reshape(finite.shape + (1,) * (x.dim() - finite.dim())), x, nan)

    return HarmonicStatsK(weights=nan_out(weights), alpha=nan_out(alpha), dots=nan_out(dots),
                          value=nan_out(dots.amin(-1)), lambda_eff=nan_out(lambda_eff), cos=nan_out(cos),
                          rho=nan_out(rho) if adaptive else rho0.clone(), norm_ratio=nan_out(norm_ratio),
                          degenerate=degenerate & finite, finite=finite)


# --- the same solve on the host, for a single CPU solve -------------------------------------------------------
def _host_inputs_k(gram, multiplier, rho0):
    """``(mat, lam, rho0)`` as Python floats (``mat`` a list of rows, ``lam`` a list of K) when the solve is one CPU
    solve whose inputs read without a sync (and outside a compiled graph), else None (the tensor path)."""
    if not _is_concrete_cpu(gram) or gram.dim() != 2 or gram.shape[0] != gram.shape[1] or gram.shape[0] < 2:
        return None
    k = gram.shape[0] - 1
    if isinstance(rho0, Tensor):
        if not _is_concrete_cpu(rho0) or rho0.dim() != 0:
            return None
        rho0 = float(rho0)
    elif isinstance(rho0, (int, float)) and not isinstance(rho0, bool):
        rho0 = float(rho0)
    else:
        return None
    if isinstance(multiplier, Tensor):
        if not _is_concrete_cpu(multiplier) or multiplier.shape not in ((), (1,), (k,)):
            return None
        lam = multiplier.detach().reshape(-1).tolist()  # Python floats: float64 (exact for float32 too)
    elif isinstance(multiplier, (int, float)) and not isinstance(multiplier, bool):
        lam = [float(multiplier)]
    elif isinstance(multiplier, (list, tuple)) and len(multiplier) in (1, k) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in multiplier):
        lam = [float(x) for x in multiplier]
    else:
        return None
    mat = gram if gram.dtype == torch.float64 and not gram.requires_grad else gram.detach().to(torch.float64)
    return mat.tolist(), lam * k if len(lam) == 1 else lam, rho0


@functools.lru_cache(maxsize=8)
def _faces_host(m: int) -> tuple[tuple[tuple[int, ...], int, tuple[int, ...]], ...]:
    """:func:`_faces`' faces, in its order, as ``(members, first, others)`` index tuples (cached per m)."""
    mask = _faces(m, torch.device("cpu"))[0].tolist()
    faces = [tuple(i for i, inside in enumerate(row) if inside) for row in mask]
    return tuple((members, members[0], members[1:]) for members in faces)


def _pos(x: float) -> float:
    """``max(x, 0)`` with NaN kept (as ``clamp(min=0)``)."""
    return 0.0 if x < 0.0 else x


def _div(a: float, b: float) -> float:
    """``a / b``, NaN for ``b == 0`` (only reached on overflowed input, whose step is then reported non-finite)."""
    return a / b if b != 0.0 else math.nan


def _argmin(values: list[float]) -> int:
    """The first index of the minimum, or of the first NaN (``argmin``'s rule)."""
    best = 0
    for i in range(1, len(values)):
        v, w = values[i], values[best]
        if w != w:
            break
        if v < w or v != v:
            best = i
    return best


def _dot(x: list[float], y: list[float]) -> float:
    total = 0.0
    for a, b in zip(x, y):
        total += a * b
    return total


def _quad_host(x: list[float], mat: list[list[float]]) -> float:
    """``max(x^T M x, 0)``."""
    return _pos(_dot([_dot(row, x) for row in mat], x))


def _guarded_solve_host(a: list[list[float]], ys: tuple[list[float], ...], tol: float) -> list[list[float]]:
    """:func:`_guarded_solve` for one system ``a`` (a list of rows, overwritten) and right-hand sides ``ys``
    (overwritten): the same elimination without pivoting, a pivot at or below ``tol`` marking a dependent column."""
    n = len(a)
    inverses = []
    for j in range(n):
        pivot = a[j][j]
        inv = 1.0 / pivot if pivot > tol else 0.0
        inverses.append(inv)
        row_j = a[j]
        for i in range(j + 1, n):
            factor = a[i][j] * inv
            row_i = a[i]
            for c in range(j, n):
                row_i[c] -= factor * row_j[c]
            for y in ys:
                y[i] -= factor * y[j]
    solutions = []
    for y in ys:
        x = [0.0] * n
        for j in reversed(range(n)):
            x[j] = (y[j] - _dot(a[j][j + 1:], x[j + 1:])) * inverses[j]
        solutions.append(x)
    return solutions


def _weights_k_host(mat: list[list[float]], lam: list[float], rho0: float, adaptive: bool) -> HarmonicStatsK:
    """:func:`_weights_k_tensor` for one Gram in Python floats, step for step (the same faces in the same order,
    eliminations and choices), returning CPU tensors. Scalar arithmetic, because a few hundred float operations
    run faster than a hundred tiny-array calls, the more so right after a backward pass has evicted the caches
    (bench.micro.harmonic_k). Non-finite input gives the all-NaN result of the tensor path."""
    m = len(mat)
    if not (all(math.isfinite(x) for row in mat for x in row) and all(math.isfinite(x) for x in lam)
            and math.isfinite(rho0)):
        return _nan_stats_k(m, rho0, adaptive)
    coef = [1.0, *lam]
    b = [_dot(row, coef) for row in mat]  # <g_i, g_hat>
    sq = [_pos(mat[i][i]) for i in range(m)]
    norms = [math.sqrt(s) for s in sq]
    ghat_sq = _pos(_dot(coef, b))
    cos = []
    for k in range(1, m):
        norm_prod = math.sqrt(sq[0] * sq[k])
        cos.append(min(max(mat[0][k] / norm_prod, -1.0), 1.0) if norm_prod > 0 else 0.0)
    rho = rho0 * math.sqrt(_pos((1.0 - min(cos)) * 0.5)) if adaptive else rho0
    radius = rho * math.sqrt(ghat_sq)
    tol = PIVOT_TOL * max(sq)

    # every face S: alpha = e_first + N z on its affine hull, min_z q^T z + R ||A z + a|| (section 7)
    cands, values = [], []
    for members, f, others in _faces_host(m):
        row_f = mat[f]
        if not others:  # a vertex: alpha = e_f (what the general step below gives it, exactly)
            cand = [0.0] * m
            cand[f] = 1.0
            cands.append(cand)
            values.append(b[f] + radius * math.sqrt(_pos(row_f[f])))
            continue
        hull = [[mat[j][c] - mat[j][f] - row_f[c] + row_f[f] for c in others] for j in others]  # N^T M N
        q = [b[j] - b[f] for j in others]  # N^T b
        v = [mat[j][f] - row_f[f] for j in others]  # N^T M e_first
        x_q, x_v = _guarded_solve_host(hull, (q[:], v[:]), tol)
        kappa = _pos(_dot(q, x_q))
        e = math.sqrt(_pos(row_f[f] - _dot(v, x_v)))
        disc = radius * radius - kappa
        scale = e / math.sqrt(disc) if disc > 0 else 0.0
        cand = [0.0] * m
        rest = 1.0
        for j, a_q, a_v in zip(others, x_q, x_v):
            z = -scale * a_q - a_v
            cand[j] = z
            rest -= z
        cand[f] = rest
        cand = [_pos(cand[i]) if i in members else 0.0 for i in range(m)]
        total = sum(cand)
        if math.isfinite(total) and total > 0:
            cand = [c / total for c in cand]
        else:
            cand = [0.0] * m
            cand[f] = 1.0
        cands.append(cand)
        values.append(_dot(cand, b) + radius * math.sqrt(_quad_host(cand, mat)))
    alpha = cands[_argmin(values)]

    d_norm = math.sqrt(_quad_host(alpha, mat))
    total_norm = sum(norms)
    degenerate = d_norm <= DEGENERATE_TOL * total_norm
    if degenerate:  # the projection of g_hat on the cone {h: <g_i, h> >= 0}: M_SS mu_S = -b_S face by face
        mus = []
        for members, _, _ in _faces_host(m):
            (sol,) = _guarded_solve_host([[mat[i][j] for j in members] for i in members], ([-b[i] for i in members],),
                                         tol)
            mu = [0.0] * m
            for i, x in zip(members, sol):
                mu[i] = _pos(x)
            mus.append(mu)
        mus.append([0.0] * m)
        mu = mus[_argmin([0.5 * _quad_host(mu, mat) + _dot(mu, b) for mu in mus])]
        mu_norm = math.sqrt(_quad_host(mu, mat))
        shrink = radius / (mu_norm if mu_norm > 0 else 1.0) if mu_norm > radius else 1.0
        spread = DEGENERATE_TOL * total_norm * (total_norm + _dot(coef, norms))
        if min(b) < -spread:
            weights = [c + shrink * u for c, u in zip(coef, mu)]
        else:
            weights = [c + 0.0 * a for c, a in zip(coef, alpha)]
    else:
        step = _div(radius, d_norm)
        weights = [c + step * a for c, a in zip(coef, alpha)]

    if not all(math.isfinite(w) for w in weights):  # (finite input always gives finite weights; the flag would say)
        return _nan_stats_k(m, rho0, adaptive)
    dots = [_dot(row, weights) for row in mat]
    h_norm = math.sqrt(_quad_host(weights, mat))
    norm_ratio = h_norm / math.sqrt(ghat_sq) if ghat_sq > 0 else 1.0
    # one float64 tensor, split into the fields (one construction instead of eight)
    flat = torch.tensor([*weights, *alpha, *dots, min(dots), *(_div(w, weights[0]) for w in weights[1:]), *cos, rho,
                         norm_ratio], dtype=torch.float64)
    w_t, a_t, d_t, value, lam_eff, cos_t, rho_t, ratio = flat.split([m, m, m, 1, m - 1, m - 1, 1, 1])
    return HarmonicStatsK(weights=w_t, alpha=a_t, dots=d_t, value=value.reshape(()), lambda_eff=lam_eff, cos=cos_t,
                          rho=rho_t.reshape(()), norm_ratio=ratio.reshape(()), degenerate=torch.tensor(degenerate),
                          finite=torch.tensor(True))


def _nan_stats_k(m: int, rho0: float, adaptive: bool) -> HarmonicStatsK:
    def full(*shape):
        return torch.full(shape, math.nan, dtype=torch.float64)
    return HarmonicStatsK(weights=full(m), alpha=full(m), dots=full(m), value=full(), lambda_eff=full(m - 1),
                          cos=full(m - 1), rho=full() if adaptive else torch.tensor(rho0, dtype=torch.float64),
                          norm_ratio=full(), degenerate=torch.tensor(False), finite=torch.tensor(False))


def combine_k(weights: Tensor, g_r: Tensor, g_c: Tensor) -> Tensor:
    """``weights[0] g_r + sum_k weights[1 + k] g_c[k]`` for ``g_c`` of shape ``(K, *g_r.shape)`` (one parameter
    tensor's gradients, any shape), computed in at least float32 and returned in ``g_r``'s dtype; the weights stay
    on their device (no host read)."""
    work = torch.promote_types(g_r.dtype, torch.float32)
    w = weights.to(device=g_r.device, dtype=work)
    h = g_r.to(work) * w[0]
    h += torch.tensordot(w[1:], g_c.to(work), dims=1)
    return h.to(g_r.dtype)


def adaptive_rho_k(g_r: Tensor, g_c: Tensor, rho0) -> Tensor:
    """``rho0 * sin(phi_max / 2)``, phi_max the largest angle between ``g_r`` and any row of ``g_c``
    ``(K, *g_r.shape)``, a float64 0-d tensor; :func:`adaptive_rho` for K = 1."""
    k = _check_stack(g_r, g_c)
    check_rho(rho0, "rho0")
    return harmonic_weights_k(gram_matrix(g_r, g_c), torch.zeros(k, dtype=torch.float64), rho0, adaptive=True).rho
