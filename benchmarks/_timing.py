"""Shared timing helper for the benchmark scripts (these machines are shared: take the best)."""

from __future__ import annotations

import time

import numpy as np


def best(fn, repeat: int = 5, number: int = 1):
    """(best, median) seconds per call of ``fn`` over ``repeat`` rounds of ``number`` calls, after a warm-up."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times), float(np.median(times))
