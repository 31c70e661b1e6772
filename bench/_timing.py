"""Timing helpers shared by the bench scripts."""

import itertools
import statistics
import time
from contextlib import contextmanager


def median_time(fn, repeats: int, inner: int) -> float:
    """Median seconds per call over ``repeats`` batches of ``inner`` calls (after one warm-up batch)."""
    for _ in range(inner):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        samples.append((time.perf_counter() - start) / inner)
    return statistics.median(samples)


class Clock:
    """Cumulative seconds per named piece. ``piece(name)`` times a block; ``wrap(owner, attribute, names)`` times
    every call of ``owner.attribute`` (a function of a module, a method of an object) where it is looked up, under
    ``names`` in turn (one name, or e.g. ``("first_pass", "second_pass")`` for a function called twice per step),
    and returns a function that puts the original back."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}

    @contextmanager
    def piece(self, name: str):
        start = time.perf_counter()
        yield
        self.totals[name] = self.totals.get(name, 0.0) + time.perf_counter() - start

    def wrap(self, owner, attribute: str, names):
        inner = getattr(owner, attribute)
        cycle = itertools.cycle((names,) if isinstance(names, str) else tuple(names))

        def timed(*args, **kwargs):
            with self.piece(next(cycle)):
                return inner(*args, **kwargs)

        setattr(owner, attribute, timed)
        return lambda: setattr(owner, attribute, inner)

    def per_call_ms(self, calls: int) -> dict[str, float]:
        return {name: round(total / calls * 1e3, 3) for name, total in self.totals.items()}
