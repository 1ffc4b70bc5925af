"""Timing helpers shared by the benchmark scripts."""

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


def side_by_side(funs, n, warmup=20):
    """Median wall times of ``n`` calls of each of ``funs``, interleaved call by call (f0, f1, ..., f0,
    f1, ...) after ``warmup`` calls of each, so a ratio of two of them is not skewed by the machine's
    load or clock drifting between two separate timing loops."""
    for f in funs:
        for _ in range(warmup):
            f()
    ts = [[] for _ in funs]
    for _ in range(n):
        for f, t_f in zip(funs, ts):
            t = time.perf_counter()
            f()
            t_f.append(time.perf_counter() - t)
    return [float(np.median(t)) for t in ts]
