"""Benchmarks: each ``bench/bench_*.py`` has ``run() -> list[Row]``; ``python -m bench`` runs all.

A benchmark measures and reports; it never asserts a time.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TypedDict

import numpy as np


class Row(TypedDict, total=False):
    name: str
    p50: float
    p99: float
    unit: str
    n: int
    target: str  # the target, for the table (text, never checked here)
    note: str


def row(name: str, samples: Sequence[float], unit: str = "us", **extra: str) -> Row:
    """A row from raw samples (already in ``unit``)."""
    arr = np.asarray(samples, dtype=float)
    out: Row = {
        "name": name,
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "unit": unit,
        "n": int(arr.size),
    }
    out.update(extra)  # type: ignore[typeddict-item]
    return out


def time_us(fn: Callable[[], object], n: int = 2000, warmup: int = 100) -> list[float]:
    """Wall time of each of ``n`` calls of ``fn`` in microseconds."""
    for _ in range(warmup):
        fn()
    out = []
    clock = time.perf_counter_ns
    for _ in range(n):
        t0 = clock()
        fn()
        out.append((clock() - t0) / 1e3)
    return out
