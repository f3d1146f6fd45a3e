"""Pacing and statistics: wall-clock pacing, tick compute times, Health counters."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


class Pacer:
    """Wall-clock pacing for realtime mode; counts overruns instead of drifting."""

    def __init__(self, dt: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.dt = dt
        self._clock = clock
        self._next = clock() + dt
        self.overruns = 0

    def wait(self) -> int:
        """Sleep to the next period; returns the periods missed since the last call."""
        now = self._clock()
        missed = 0
        if now > self._next + self.dt:
            missed = int((now - self._next) / self.dt)
            self.overruns += missed
            self._next += missed * self.dt
        remaining = self._next - now
        if remaining > 0:
            time.sleep(remaining)
        self._next += self.dt
        return missed


class TickStats:
    """Tick compute times in a preallocated ring; percentiles computed off the loop."""

    def __init__(self, size: int = 2000) -> None:
        self._buf = np.zeros(size)
        self._i = 0
        self.count = 0

    def add(self, seconds: float) -> None:
        self._buf[self._i] = seconds
        self._i = (self._i + 1) % self._buf.size
        self.count += 1

    def percentiles_us(self) -> tuple[float, float]:
        n = min(self.count, self._buf.size)
        if n == 0:
            return 0.0, 0.0
        p50, p99 = np.percentile(self._buf[:n], [50, 99])
        return float(p50 * 1e6), float(p99 * 1e6)


class Counters(dict):
    """Health counters (name -> int)."""

    def add(self, name: str, n: int = 1) -> None:
        self[name] = self.get(name, 0) + n
