"""Timing shared by the benchmarks (run as scripts: ``python benchmarks/bench_x.py``)."""

from __future__ import annotations

import time


def best_of(fn, repeat: int = 3):
    """``(best wall time [s], last result)`` of ``repeat`` calls of ``fn()``.

    The previous result is released before each call, so the peak memory of one call is
    what is measured, not two."""
    best, result = float("inf"), None
    for _ in range(repeat):
        result = None
        t = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t)
    return best, result
