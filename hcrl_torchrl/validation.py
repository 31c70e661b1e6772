"""Argument checks shared by the whole library: every bad value is refused early, by name, with the value.

Messages read ``<name> must be <what is accepted>, got <value>``. A value of the wrong type raises
``TypeError`` (``ValueError`` where the caller asks for it: config keys, whose type is part of their value),
a value out of range ``ValueError``.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import torch
from torch import Tensor

__all__ = ["check_bool", "check_choice", "check_number", "check_scalar", "describe_range"]


def _fmt(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def describe_range(low=None, high=None, *, low_open: bool = False, high_open: bool = False) -> str:
    """``">= 0"``, ``"> 0"``, ``"<= 1"``, ``"in [0, 1)"`` ... (empty for no bounds)."""
    if low is not None and high is not None:
        return f"in {'(' if low_open else '['}{_fmt(low)}, {_fmt(high)}{')' if high_open else ']'}"
    if low is not None:
        return f"{'>' if low_open else '>='} {_fmt(low)}"
    if high is not None:
        return f"{'<' if high_open else '<='} {_fmt(high)}"
    return ""


def _within(value: float, low, high, low_open: bool, high_open: bool) -> bool:
    if low is not None and (value <= low if low_open else value < low):
        return False
    return high is None or (value < high if high_open else value <= high)


def check_number(name: str, value, *, low=None, high=None, low_open: bool = False, high_open: bool = False,
                 integer: bool = False, allow_inf: bool = False, type_error: type[Exception] = TypeError):
    """``value`` as an ``int`` (``integer=True``) or a finite ``float`` within the bounds (``+inf`` too when
    ``allow_inf``); bools are not numbers here."""
    bounds = describe_range(low, high, low_open=low_open, high_open=high_open)
    kind = "an integer" if integer else ("a number" if allow_inf else "a finite number")
    message = f"{name} must be {kind}{' ' + bounds if bounds else ''}, got {value!r}"
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        raise type_error(message)
    finite = math.isfinite(value) or (allow_inf and value == math.inf)
    if not finite or not _within(value, low, high, low_open, high_open):
        raise ValueError(message)
    return int(value) if integer else float(value)


def check_scalar(name: str, value, *, low=None, high=None, high_open: bool = False, allow_nonfinite: bool = False,
                 meaning: str = "") -> None:
    """A number or a one-element tensor within the bounds. Tensors on an accelerator (or inside a compiled
    graph) are only checked for their size: reading them would synchronise with the host. ``allow_nonfinite``
    lets NaN and inf through (for callers with a policy of their own for them)."""
    bounds = describe_range(low, high, high_open=high_open)
    if isinstance(value, bool) or not isinstance(value, (int, float, Tensor)):
        raise TypeError(f"{name} must be a number {bounds} or a scalar tensor, got {type(value).__name__} {value!r}")
    if isinstance(value, Tensor):
        if value.numel() != 1:
            raise ValueError(f"{name} must be a scalar {bounds}, got a tensor of shape {tuple(value.shape)}")
        if value.device.type != "cpu" or torch.compiler.is_compiling():
            return
        value = float(value)
    value = float(value)
    if allow_nonfinite and (math.isnan(value) or value == math.inf):
        return
    if not math.isfinite(value) or not _within(value, low, high, False, high_open):
        raise ValueError(f"{name} must be {bounds}{meaning}, got {value!r}")


def check_choice(name: str, value, choices: Iterable[Any]):
    choices = tuple(choices)
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")
    return value


def check_bool(name: str, value, *, type_error: type[Exception] = TypeError) -> bool:
    if not isinstance(value, bool):
        raise type_error(f"{name} must be true or false, got {value!r}")
    return value
