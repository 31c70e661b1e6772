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

import math
import threading
import warnings
from typing import Any, NamedTuple

import torch
from torch import Tensor

from .validation import check_bool, check_scalar

__all__ = [
    "DEGENERATE_TOL",
    "HarmonicStats",
    "adaptive_rho",
    "batched_gram",
    "check_rho",
    "combination_weights",
    "combine",
    "gram",
    "gram_sum",
    "harmonic_gradient",
    "harmonic_weights",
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


def _gram_buffer(dtype: torch.dtype) -> Tensor:
    """This thread's cached flat buffer of ``2 * chunk`` entries of ``dtype`` (a fresh buffer per call costs page
    faults)."""
    buffers = getattr(_GRAM_BUFFERS, "by_dtype", None)
    if buffers is None:
        buffers = _GRAM_BUFFERS.by_dtype = {}
    buf = buffers.get(dtype)
    if buf is None:
        buf = buffers[dtype] = torch.empty(2 * _GRAM_CHUNK, dtype=dtype)
    return buf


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
    """The harmonic gradient ``h`` of paper Eq. (1) for two flat gradients of equal shape.

    Args:
        g_r: gradient of the reward loss.
        g_c: gradient of the (unscaled) cost loss, same shape, dtype and device as ``g_r``.
        multiplier: the Lagrange multiplier ``lambda >= 0`` (float or scalar tensor).
        rho: trust-region factor in ``[0, 1)`` (float or scalar tensor, e.g. from :func:`adaptive_rho`).
        adaptive: read ``rho`` as rho0 and use ``rho0 * sin(phi / 2)`` (paper App. B.4), from the same Gram.
        return_stats: also return the :class:`HarmonicStats` diagnostics.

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
    _check_pair(g_r, g_c)
    _check_multiplier(multiplier)
    check_bool("adaptive", adaptive)
    check_rho(rho, "rho0" if adaptive else "rho")
    stats = harmonic_weights(gram(g_r, g_c), multiplier, rho, adaptive=adaptive)
    h = combine(stats.w_r, stats.w_c, g_r, g_c)
    return (h, stats) if return_stats else h
