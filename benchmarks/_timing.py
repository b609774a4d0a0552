"""Timing helper shared by the benchmarks (run as scripts from benchmarks/)."""

import time

import jax
import numpy as np


def timed(fn, repeats=3):
    """``(result, steady seconds, compile seconds)``: the median of ``repeats`` calls after the
    first, and the first call's excess over it."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        runs.append(time.perf_counter() - t0)
    run = float(np.median(runs))
    return out, run, max(first - run, 0.0)
