"""Timing helper shared by the bench scripts."""

import statistics
import time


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
