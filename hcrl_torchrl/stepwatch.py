"""Which parameters an optimizer step has moved: the evidence behind the library's "no silent no-op" warnings.

A parameter's version counter does not tell (the fused Adam/AdamW kernels update parameters without bumping
it), so a global optimizer step post-hook (``torch.optim.optimizer.register_optimizer_step_post_hook``,
installed once, on the first :func:`watch`) counts, for each watched parameter, the steps of any optimizer
that held it *while it had a gradient*: a step taken after the gradient was zeroed moves nothing and is not
counted. Unwatched parameters cost the hook one dict lookup each.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable

import torch
from torch.optim.optimizer import register_optimizer_step_post_hook

__all__ = ["steps_of", "watch"]

_watched: dict[int, weakref.ref] = {}
_steps: dict[int, int] = {}
_hook = None


def _count(optimizer, args, kwargs) -> None:
    for group in optimizer.param_groups:
        for p in group["params"]:
            ref = _watched.get(id(p))
            if ref is not None and ref() is p and p.grad is not None:
                _steps[id(p)] += 1


def _forget(key: int) -> None:
    _watched.pop(key, None)
    _steps.pop(key, None)


def watch(params: Iterable[torch.Tensor]) -> None:
    """Count the optimizer steps that move these parameters from now on (idempotent)."""
    global _hook
    if _hook is None:
        _hook = register_optimizer_step_post_hook(_count)
    for p in params:
        key = id(p)
        ref = _watched.get(key)
        if ref is None or ref() is not p:
            _watched[key] = weakref.ref(p, lambda _, key=key: _forget(key))
            _steps[key] = 0


def steps_of(p: torch.Tensor) -> int:
    """The optimizer steps counted for ``p`` so far (watch it first)."""
    return _steps.get(id(p), 0)
