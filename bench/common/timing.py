"""Timing helpers of the bench suite, and its one interleaved-timing loop, :func:`interleave`.

On a shared machine timings drift by tens of percent within minutes, so variants are only compared when they
were measured in the same rounds: :func:`interleave` runs every variant once per round, in an order that
changes from round to round (shuffled, or reversed every other round), so that drift, caches and "who runs
first" hit all of them alike. Every A/B or side-by-side timing of the suite goes through it; a sample is
whatever the variant's callable returns (seconds from :func:`per_call`, a rate, a dict of figures).

:class:`Clock` times named pieces of code where the code under test calls them (profiles).
"""

from __future__ import annotations

import itertools
import random
import statistics
import time
from contextlib import contextmanager
from typing import Any, Callable, Hashable, Iterable, Mapping

ORDERS = ("shuffle", "alternate")


class Samples(dict):
    """``{variant: [sample of round 0, sample of round 1, ...]}`` from :func:`interleave`; ``orders`` holds the
    order the variants ran in, one tuple per timed round."""

    def __init__(self, samples: Mapping[Hashable, list], orders: list[tuple]) -> None:
        super().__init__(samples)
        self.orders = orders

    def medians(self, key: Callable[[Any], float] | None = None) -> dict:
        """``{variant: median of its samples}``; ``key`` picks the number out of each sample (e.g.
        ``lambda r: r["updates_per_s"]``)."""
        return {name: statistics.median(values if key is None else [key(v) for v in values])
                for name, values in self.items()}


def interleave(variants: Mapping[Hashable, Callable[[], Any]], rounds: int, *, order: str = "shuffle",
               seed: int = 0, warmup: int = 0,
               on_sample: Callable[[Hashable, int, Any], None] | None = None) -> Samples:
    """Call every variant once per round for ``rounds`` rounds and collect what each call returns.

    ``order``: ``"shuffle"`` (the variants in an order drawn by ``random.Random(seed)`` each round, the list
    shuffled in place from round to round) or ``"alternate"`` (the given order in even rounds, reversed in odd
    ones: for two variants, or when each call is long and the rounds are few). ``warmup`` untimed rounds
    come first, in the given order, their results dropped. ``on_sample(variant, round, sample)`` is called
    after each timed call (progress lines). Every variant ends with exactly ``rounds`` samples.
    """
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    if not isinstance(rounds, int) or rounds < 1 or not isinstance(warmup, int) or warmup < 0:
        raise ValueError(f"rounds must be an integer >= 1 and warmup >= 0, got {rounds!r} and {warmup!r}")
    if not variants:
        raise ValueError("no variants to time")
    names = list(variants)
    for _ in range(warmup):
        for name in names:
            variants[name]()
    shuffle = random.Random(seed).shuffle
    samples: dict[Hashable, list] = {name: [] for name in names}
    orders = []
    for r in range(rounds):
        if order == "shuffle":
            shuffle(names)  # no variant always runs first or last in a round
            current = tuple(names)
        else:
            current = tuple(names if r % 2 == 0 else reversed(names))
        for name in current:
            value = variants[name]()
            samples[name].append(value)
            if on_sample is not None:
                on_sample(name, r, value)
        orders.append(current)
    return Samples(samples, orders)


def per_call(fn: Callable[[], Any], inner: int = 1, *, warmup: bool = True) -> Callable[[], float]:
    """A sampler for :func:`interleave`: each call returns the seconds per call of ``fn`` over ``inner`` calls,
    after ``inner`` untimed calls when ``warmup`` (one sample is then ``median_time(fn, 1, inner)``)."""

    def sample() -> float:
        if warmup:
            for _ in range(inner):
                fn()
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        return (time.perf_counter() - start) / inner

    return sample


def median_time(fn: Callable[[], Any], repeats: int, inner: int) -> float:
    """Median seconds per call over ``repeats`` batches of ``inner`` calls (after one warm-up batch) of one
    function alone; to compare functions, :func:`interleave` them."""
    for _ in range(inner):
        fn()
    batch = per_call(fn, inner, warmup=False)
    return statistics.median(batch() for _ in range(repeats))


def _label(owner) -> str:
    return getattr(owner, "__name__", None) or f"{type(owner).__name__} object"


def require_attributes(owner, attributes: Iterable[str], why: str) -> None:
    """Raise AttributeError naming every one of ``attributes`` that ``owner`` (a module, a class, an object)
    lacks, so that a profile refuses to run instead of timing nothing."""
    missing = [a for a in attributes if not hasattr(owner, a)]
    if missing:
        raise AttributeError(f"{_label(owner)} has no {', '.join(missing)}: {why}")


class Clock:
    """Cumulative seconds per named piece. ``piece(name)`` times a block; ``wrap(owner, attribute, names)`` times
    every call of ``owner.attribute`` (a function of a module, a method of an object) where it is looked up, under
    ``names`` in turn (one name, or e.g. ``("first_pass", "second_pass")`` for a function called twice per step),
    and returns a function that puts the original back. ``sampler(fn)`` makes ``fn`` a sampler for
    :func:`interleave` whose sample is ``{piece: seconds}`` of that call; :meth:`require_called` refuses a wrapped
    function that the code under test never called (it would time nothing)."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    @contextmanager
    def piece(self, name: str):
        start = time.perf_counter()
        yield
        self.totals[name] = self.totals.get(name, 0.0) + time.perf_counter() - start

    def wrap(self, owner, attribute: str, names):
        label = f"{_label(owner)}.{attribute}"
        if not hasattr(owner, attribute):
            raise AttributeError(f"{label} does not exist: the piece {names!r} cannot be timed (the code this "
                                 "profile measures has moved or been renamed)")
        inner = getattr(owner, attribute)
        cycle = itertools.cycle((names,) if isinstance(names, str) else tuple(names))
        self.calls[label] = 0

        def timed(*args, **kwargs):
            self.calls[label] += 1
            with self.piece(next(cycle)):
                return inner(*args, **kwargs)

        setattr(owner, attribute, timed)
        return lambda: setattr(owner, attribute, inner)

    def require_called(self) -> None:
        """RuntimeError naming the wrapped functions that were never called through the wrapped name."""
        idle = [label for label, n in self.calls.items() if n == 0]
        if idle:
            raise RuntimeError(f"never called where they were wrapped: {', '.join(idle)}; the code under test "
                               "no longer looks them up there, so their pieces would read as zero")

    def sampler(self, fn: Callable[[], Any]) -> Callable[[], dict[str, float]]:
        def sample() -> dict[str, float]:
            before = dict(self.totals)
            fn()
            return {k: v - before.get(k, 0.0) for k, v in self.totals.items() if v != before.get(k)}

        return sample

    def per_call_ms(self, calls: int) -> dict[str, float]:
        return {name: round(total / calls * 1e3, 3) for name, total in self.totals.items()}


def mean_ms(samples: Iterable[Mapping[str, float]], calls: int) -> dict[str, float]:
    """Milliseconds per call of each piece, summed over ``samples`` (``{piece: seconds}``, e.g. from
    :meth:`Clock.sampler`) and divided by ``calls``; pieces in the order they first appear."""
    totals: dict[str, float] = {}
    for sample in samples:
        for name, seconds in sample.items():
            totals[name] = totals.get(name, 0.0) + seconds
    return {name: round(total / calls * 1e3, 3) for name, total in totals.items()}
