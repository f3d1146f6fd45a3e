"""Swing-foot task-space trajectories (Eq. 13 and Eq. 14), with derivatives in s."""

from __future__ import annotations

import math

import numpy as np


def swing_xy(s: float, p_i: np.ndarray, p_f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cosine blend from p_i to p_f; returns (p(s), dp/ds). Arrays or plain floats."""  # Eq. 13
    s = min(max(s, 0.0), 1.0)
    c = math.cos(math.pi * s)
    p = 0.5 * ((1.0 + c) * p_i + (1.0 - c) * p_f)
    dp = 0.5 * math.pi * math.sin(math.pi * s) * (p_f - p_i)
    return p, dp


def swing_z(s: float, z_i: float, z_cl: float) -> tuple[float, float]:
    """Foot height: clearance z_cl at mid-step, z_i again at s = 1; (z, dz/ds)."""  # Eq. 14
    s = min(max(s, 0.0), 1.0)
    z = z_i + 0.5 * z_cl * (1.0 - math.cos(2.0 * math.pi * s))
    dz = math.pi * z_cl * math.sin(2.0 * math.pi * s)
    return z, dz


def swing_target(
    s: float,
    p_i: np.ndarray,
    p_f: np.ndarray,
    z_cl: float,
    s_rate: float,
    descent: float = 0.0,
    td_speed: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """World position and velocity of the swing foot at progress s (s_rate = ds/dt).

    x-y follow Eq. 13 from p_i[:2] to p_f[:2]; z follows Eq. 14 from p_i[2] plus a cosine
    descent of ``descent`` metres toward s = 1, so the foot reaches the ground slightly
    pressed in (a touchdown that does not happen exactly at s = 1 is then measured, not
    missed). ``td_speed`` > 0 adds v T s^2 (1 - s) (T = 1 / s_rate): zero at both ends and
    flat at liftoff, it makes the foot arrive at s = 1 moving down at td_speed [m/s], so the
    touchdown happens at s = 1, the pilot's predicted touchdown, rather than when a foot
    target at rest meets the ground. Returns (pos (3,), vel (3,)).
    """
    (xi, yi, zi), (xf, yf) = p_i.tolist(), p_f[:2].tolist()
    x, dx = swing_xy(s, xi, xf)  # per coordinate in floats (cheaper than 2-vectors)
    y, dy = swing_xy(s, yi, yf)
    z, dz = swing_z(s, zi, z_cl)
    if descent:
        sc = min(max(s, 0.0), 1.0)
        c = math.cos(math.pi * sc)
        z -= 0.5 * (1.0 - c) * descent  # same blend as Eq. 13, from 0 to -descent
        dz -= 0.5 * math.pi * math.sin(math.pi * sc) * descent
    if td_speed:
        sc = min(max(s, 0.0), 1.0)
        a = td_speed / s_rate
        z += a * sc * sc * (1.0 - sc)
        dz += a * (2.0 * sc - 3.0 * sc * sc)
    pos = np.array([x, y, z])
    vel = np.array([dx * s_rate, dy * s_rate, dz * s_rate])
    return pos, vel
