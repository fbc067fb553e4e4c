"""Timing helper shared by the benchmarks."""
from __future__ import annotations

import time


def best_time(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls of ``fn`` (s)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def best_cpu(fn, repeats: int) -> float:
    """Best CPU time of this process over ``repeats`` calls of ``fn`` (s): on a
    machine shared with other jobs wall time measures the others as well."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best
