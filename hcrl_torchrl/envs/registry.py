"""``make_env``: every constrained task of the library by its Safety-Gymnasium id."""

from __future__ import annotations

import functools
from typing import Callable

import torch
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv

from ..validation import check_choice, check_number
from .navigation import NAVIGATION_TASKS, make_navigation_env
from .safety_gymnasium import safety_gymnasium_available, wrap_safety_gymnasium
from .velocity import VELOCITY_TASKS, make_velocity_env

__all__ = ["available_envs", "make_env", "register_env", "resolve_device"]

_BACKENDS = ("auto", "native", "safety-gymnasium")
_VECTORIZE = ("vector", "serial", "parallel")
_NATIVE: dict[str, Callable[..., EnvBase]] = {}


def register_env(env_id: str, builder: Callable[..., EnvBase]) -> None:
    """Register a native builder ``builder(device=..., seed=..., **kwargs) -> EnvBase`` under ``env_id``."""
    if env_id in _NATIVE:
        raise ValueError(f"{env_id!r} is already registered")
    _NATIVE[env_id] = builder


for _task in VELOCITY_TASKS.values():
    register_env(_task.env_id, functools.partial(make_velocity_env, _task))
for _nav in NAVIGATION_TASKS.values():
    register_env(_nav.env_id, functools.partial(make_navigation_env, _nav))


def available_envs() -> list[str]:
    """The ids ``make_env`` accepts."""
    return sorted(_NATIVE)


def resolve_device(device) -> torch.device:
    """``"auto"`` is CUDA when available, else CPU; anything else is passed to ``torch.device``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        return torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"device must be 'auto' or a torch device string, got {device!r}") from err


def _single(name: str, backend: str, device, seed, kwargs) -> EnvBase:
    if backend == "safety-gymnasium":
        if kwargs:
            raise ValueError(f"backend='safety-gymnasium' takes no extra keyword arguments, got {sorted(kwargs)}")
        return wrap_safety_gymnasium(name, device=device, seed=seed)
    return _NATIVE[name](device=device, seed=seed, **kwargs)


def make_env(name: str, *, seed: int | None = None, num_envs: int = 1, device="cpu", backend: str = "auto",
             vectorize: str = "vector", **kwargs) -> EnvBase:
    """A TorchRL env for the constrained task ``name`` with ``("next", "cost")`` in its reward spec.

    Args:
        name: a Safety-Gymnasium id, see :func:`available_envs`.
        seed: seeds the first reset (``make_env(id, seed=s).reset()`` starts where
            ``safety_gymnasium.make(id).reset(seed=s)`` does). In a batched env sub-env i gets ``seed + i``
            (``"vector"``) or the first gets ``seed`` and the others seeds derived from it (TorchRL's seed
            chain, ``"serial"``/``"parallel"``).
        num_envs: > 1 gives a batched env with batch size ``[num_envs]``. ``vectorize="vector"`` (default,
            native backend): one TorchRL env stepping that many Gymnasium envs itself (``BatchedGymnasiumEnv``), the
            fastest on few cores;
            ``"serial"``: TorchRL's SerialEnv; ``"parallel"``: TorchRL's ParallelEnv, one process per env
            (needs an ``if __name__ == "__main__"`` guard in scripts).
        device: ``"cpu"``, ``"cuda"``, ... or ``"auto"``.
        backend: ``"native"`` (this library's tasks on current Gymnasium / MuJoCo), ``"safety-gymnasium"``
            (the original package through TorchRL's SafetyGymnasiumEnv) or ``"auto"`` (the original when it
            imports, else native).
        **kwargs: passed to the native builder (e.g. Gymnasium env kwargs).
    """
    if not isinstance(name, str) or name not in _NATIVE:
        raise ValueError(f"unknown env id {name!r}; available: {', '.join(available_envs())}")
    check_choice("backend", backend, _BACKENDS)
    check_choice("vectorize", vectorize, _VECTORIZE)
    check_number("num_envs", num_envs, low=1, integer=True, type_error=ValueError)
    if seed is not None:
        check_number("seed", seed, integer=True, type_error=ValueError)
    device = resolve_device(device)
    if backend == "auto":
        backend = "safety-gymnasium" if safety_gymnasium_available() else "native"
    if num_envs == 1:
        return _single(name, backend, device, seed, kwargs)
    if vectorize == "vector":
        if backend != "native":
            raise ValueError("vectorize='vector' needs backend='native'; use 'serial' or 'parallel' for the original")
        return _NATIVE[name](device=device, seed=seed, num_envs=num_envs, **kwargs)
    create = functools.partial(_single, name, backend, device, None, kwargs)
    batched = (SerialEnv if vectorize == "serial" else ParallelEnv)(num_envs, create, device=device)
    if seed is not None:
        batched.set_seed(seed)
    return batched
