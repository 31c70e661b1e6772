"""How the library's shortcuts (fast paths) decide whether to run, so that none can break a user's model.

A shortcut replaces a public path (TorchRL's distribution objects, EnvBase's step pass, Gymnasium's step,
ClipPPOLoss's second actor forward) with an equal but cheaper computation. Each one:

* decides with :func:`decide`: the inspection of the user's objects runs inside it, and anything it does
  not recognise, *including an exception raised while inspecting*, means "decline"; the decision is a
  :class:`FastPath` (``bool(decision)``, ``decision.reason``) kept on the object that uses it, and logged at
  debug level on the ``hcrl_torchrl.fastpath`` logger;
* checks with an :class:`UpstreamPin` that the upstream code it mirrors is the code it was written against
  (a digest of the functions' source text), and declines when it is not;
* re-checks what it inspected, where a user may change it later, with a cheap :class:`ModuleTreeGuard`
  (a submodule swapped after construction makes the owner decide again).
"""

from __future__ import annotations

import hashlib
import inspect
import logging
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

from torch import nn

__all__ = ["FastPath", "ModuleTreeGuard", "UpstreamPin", "class_functions", "decide", "declining"]

log = logging.getLogger("hcrl_torchrl.fastpath")
_declining: ContextVar[bool] = ContextVar("hcrl_torchrl_fastpath_declining", default=False)


@contextmanager
def declining():
    """Every shortcut decided inside the block declines (objects built here take the public paths): what the
    tests use to compare each shortcut with the path it replaces, and a switch for a user who suspects one."""
    token = _declining.set(True)
    try:
        yield
    finally:
        _declining.reset(token)


@dataclass(frozen=True)
class FastPath:
    """A shortcut's decision: ``active`` (truthy) or declined with the ``reason``."""

    name: str
    active: bool
    reason: str = ""

    def __bool__(self) -> bool:
        return self.active

    def __str__(self) -> str:
        return f"{self.name}: {'fast path' if self.active else 'public path'}" + (f" ({self.reason})" if self.reason else "")


def decide(name: str, check: Callable[[], str | None]) -> FastPath:
    """Run ``check`` (None: the shortcut applies; a string: why not) and return the decision. An exception
    raised by ``check`` declines with its text: an inspection must never break the caller."""
    if _declining.get():
        return FastPath(name, False, "declined by hcrl_torchrl.fastpath.declining()")
    try:
        reason = check()
    except Exception as err:  # noqa: BLE001 - any failure to recognise the input means "decline"
        reason = f"inspection raised {type(err).__name__}: {err}"
    decision = FastPath(name, reason is None, reason or "")
    log.debug("%s", decision)
    return decision


def class_functions(cls: type) -> list:
    """The functions (and property getters) ``cls`` defines now, by name: what to pin of a class, so that a
    method patched onto it is seen (the class's own source text would not change)."""
    members = []
    for name in sorted(vars(cls)):
        value = vars(cls)[name]
        inherited = next((vars(base)[name] for base in cls.__mro__[1:] if name in vars(base)), None)
        if value is inherited:  # the base class's own function set on the class again: nothing changed
            continue
        value = value.fget if isinstance(value, property) else getattr(value, "__func__", value)
        if inspect.isfunction(value):
            members.append(value)
    return members


def _source_digest(objects: Iterable) -> str:
    texts = [inspect.getsource(obj) for obj in objects]
    return hashlib.sha256("\n".join(texts).encode()).hexdigest()[:16]


class UpstreamPin:
    """The upstream code a shortcut re-implements, pinned by a digest of its source text.

    ``objects()`` returns the functions or classes (their source is what the shortcut mirrors); ``digests``
    the digests of the versions the shortcut was written and tested against. :meth:`mismatch` is None when
    the installed code is one of them, else the reason to decline (computed once; :meth:`reset` forgets it,
    for tests that patch upstream).
    """

    def __init__(self, what: str, objects: Callable[[], list], digests: Iterable[str], tested_on: str) -> None:
        self.what, self._objects, self.digests, self.tested_on = what, objects, frozenset(digests), tested_on
        self._mismatch: str | None | bool = False  # False: not computed yet

    def digest(self) -> str:
        return _source_digest(self._objects())

    def mismatch(self) -> str | None:
        if self._mismatch is False:
            try:
                digest = self.digest()
            except Exception as err:  # noqa: BLE001 - no source to read: cannot verify, so decline
                self._mismatch = f"cannot read the source of {self.what} ({type(err).__name__}: {err})"
            else:
                self._mismatch = None if digest in self.digests else (
                    f"{self.what} is not the code this shortcut mirrors (source digest {digest}; written against "
                    f"{self.tested_on})")
        return self._mismatch

    def reset(self) -> None:
        self._mismatch = False


class ModuleTreeGuard:
    """A snapshot of a module tree's structure (every container's child modules, and chosen attributes of
    chosen objects and the entries of chosen dicts, compared by identity), checked in a few microseconds per
    call: ``guard.changed()`` is True once a submodule was replaced, added or removed, one of the attributes
    rebound or one of the dicts' entries set."""

    def __init__(self, root: nn.Module, attributes: Iterable[tuple[object, str]] = (),
                 mappings: Iterable[dict] = ()) -> None:
        self._dicts = [(m._modules, tuple(m._modules.items())) for m in root.modules() if m._modules]
        self._dicts += [(d, tuple(d.items())) for d in mappings]
        self._attributes = [(obj, name, getattr(obj, name)) for obj, name in attributes]

    def changed(self) -> bool:
        for mapping, items in self._dicts:
            if len(mapping) != len(items) or any(mapping.get(k, _MISSING) is not v for k, v in items):
                return True
        return any(getattr(obj, name, _MISSING) is not value for obj, name, value in self._attributes)


_MISSING = object()
