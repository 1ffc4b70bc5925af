"""Timing helper shared by the benchmark scripts."""

import time

import numpy as np


def median_time(fun, n):
    """Median wall time of ``n`` calls of ``fun()`` after one warm-up call (which compiles)."""
    fun()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fun()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))
