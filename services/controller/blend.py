"""Sigmoid blend of stance and swing torques at contact changes (Section III-B)."""

from __future__ import annotations

import math


def sigmoid_blend(t: float, duration: float, width: float) -> float:
    """0 -> 1 over a window of ``duration`` seconds starting at t = 0.

    A logistic centred in the window with time constant ``width``, renormalised so that it
    is exactly 0 at t <= 0 and exactly 1 at t >= duration (no torque step at either end).
    """
    if t <= 0.0:
        return 0.0
    if t >= duration:
        return 1.0
    half = 0.5 * duration
    lo = 1.0 / (1.0 + math.exp(half / width))
    hi = 1.0 / (1.0 + math.exp(-half / width))
    raw = 1.0 / (1.0 + math.exp(-(t - half) / width))
    return (raw - lo) / (hi - lo)
