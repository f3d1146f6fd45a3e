"""Swing-leg joint-space PD (Eq. 15)."""

from __future__ import annotations

import numpy as np


def swing_pd(
    q_d: np.ndarray,
    qd_d: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
) -> np.ndarray:
    """tau_sw = Kp (q_d - q) + Kd (qd_d - qd) for the 5 joints of the swing leg."""  # Eq. 15
    return kp * (q_d - q) + kd * (qd_d - qd)
