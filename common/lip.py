"""LIP / H-LIP math of the paper's Section II (Eq. 1-6), in closed form.

Conventions (the paper's and Xiong & Ames' H-LIP):
- ``x`` is the CoM position relative to the stance foot, ``xd`` its velocity.
- A step is SSP (duration ``t_ssp``, xdd = omega^2 x) then DSP (``t_dsp``, xdd = 0).
  The swing foot lands at the end of SSP at ``step_length`` ahead of the stance foot;
  the stance foot changes at the end of DSP (Eq. 2b), so the S2S state is the
  pre-impact state (end of SSP) relative to the stance foot of that SSP.
- Everything is scalar floats or 2-vectors; nothing allocates more than a tuple, so
  the 1 kHz loop can call these freely.

Frontal plane: the same equations apply with y; see ``p2_orbit`` and ``p2_step``.
"""

from __future__ import annotations

import math

import numpy as np

LEFT = 0  # same values as common.messages.LEFT / RIGHT (kept local: no import cycle)
RIGHT = 1


def lip_omega(g: float, h: float) -> float:
    """Natural frequency omega = sqrt(g / h) of the LIP (Eq. 1)."""  # Eq. 1
    if not (h > 0.0 and g > 0.0):
        raise ValueError(f"lip_omega: g and h must be positive, got g={g}, h={h}")
    return math.sqrt(g / h)


# -- continuous domains -------------------------------------------------------------------
def ssp_flow(x0: float, xd0: float, omega: float, t: float) -> tuple[float, float]:
    """SSP closed form x = c1 e^{wt} + c2 e^{-wt} from (x0, xd0) after time t."""  # Eq. 3a
    # cosh/sinh form of c1 e^{wt} + c2 e^{-wt} with c1,2 = (x0 +- xd0/w)/2: same function,
    # no cancellation between two large exponentials.
    ch = math.cosh(omega * t)
    sh = math.sinh(omega * t)
    return x0 * ch + xd0 * sh / omega, x0 * omega * sh + xd0 * ch


def dsp_flow(x0: float, xd0: float, t: float) -> tuple[float, float]:
    """DSP closed form: constant velocity."""  # Eq. 3b
    return x0 + xd0 * t, xd0


def dsp_hold_flow(
    x0: float,
    xd0: float,
    x_rest: float,
    cop_range: tuple[float, float],
    omega: float,
    dt: float,
) -> tuple[float, float, float]:
    """One tick of a DSP that outlasts its T_DSP: the LIP of Eq. 1 with the CoP as input.

    The H-LIP's DSP (Eq. 3b, constant velocity) assumes the double support ends after
    T_DSP; a pilot who lingers would coast the CoM out of its support. With both feet
    down the CoP may sit anywhere between them, so it is chosen to bring the DCM
    xi = x + xd/omega to ``x_rest`` (p = xi + (xi - x_rest): xi converges at rate omega)
    and kept inside ``cop_range``; the CoM follows its DCM and comes to rest at x_rest
    (which the caller keeps inside cop_range). A DCM already beyond the range (more speed
    than the feet can stop) is held where it is (p = xi) rather than left to diverge: the
    state comes to rest there. Returns (x, xd, xdd) after ``dt``, the CoP held over the
    tick (Eq. 3a about p).
    """
    xi = x0 + xd0 / omega
    lo, hi = min(min(cop_range), xi), max(max(cop_range), xi)
    p = min(max(2.0 * xi - x_rest, lo), hi)
    x, xd = ssp_flow(x0 - p, xd0, omega, dt)  # Eq. 1 about the CoP p
    return p + x, xd, omega * omega * x


def ssp_matrix(omega: float, t: float) -> np.ndarray:
    """e^{A_S t} with A_S = [[0, 1], [omega^2, 0]] (the SSP flow as a matrix)."""  # Eq. 3a
    ch = math.cosh(omega * t)
    sh = math.sinh(omega * t)
    return np.array([[ch, sh / omega], [omega * sh, ch]])


# -- reset maps ---------------------------------------------------------------------------
def reset_s2d(x: float, xd: float) -> tuple[float, float]:
    """SSP -> DSP reset: identity (the stance foot does not change at touchdown)."""  # Eq. 2a
    return x, xd


def reset_d2s(x: float, xd: float, step_length: float) -> tuple[float, float]:
    """DSP -> SSP reset: the new stance foot is ``step_length`` ahead."""  # Eq. 2b
    return x - step_length, xd


# -- step-to-step dynamics ----------------------------------------------------------------
def dsp_matrix(t_dsp: float, speed_ratio: float = 1.0) -> np.ndarray:
    """The DSP flow as a matrix. Eq. 3b's constant velocity at ``speed_ratio`` 1; below 1,
    a DSP whose velocity falls linearly to speed_ratio times its start (a robot that brakes
    in double support, docs/reference.md "Why the robot steps wider")."""  # Eq. 3b
    return np.array([[1.0, 0.5 * (1.0 + speed_ratio) * t_dsp], [0.0, speed_ratio]])


def s2s_matrices(
    omega: float, t_ssp: float, t_dsp: float, speed_ratio: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """A, B of x_{k+1} = A x_k + B u_k on the pre-impact state."""  # Eq. 5
    phi = ssp_matrix(omega, t_ssp)
    A = phi @ dsp_matrix(t_dsp, speed_ratio)
    B = -phi[:, 0].copy()
    return A, B


def orbital_slope(omega: float, t_ssp: float) -> float:
    """sigma1 = omega coth(omega T_SSP / 2): P1 orbits have xd^- = sigma1 x^-."""  # Eq. 4
    return omega / math.tanh(omega * t_ssp / 2.0)


def orbital_slope_p2(omega: float, t_ssp: float) -> float:
    """sigma2 = omega tanh(omega T_SSP / 2): symmetric P2 orbits have xd^- = sigma2 x^-."""
    return omega * math.tanh(omega * t_ssp / 2.0)


def dcm(x: float, xd: float, omega: float) -> float:
    """Divergent component of motion xi = x + xd / omega (Section II-B)."""  # Eq. 4
    return x + xd / omega


# -- the stepping mapping (pilot CoM on the HMI -> desired P1 orbit) ----------------------
def p1_target(x_h: float, omega: float, t_ssp: float) -> tuple[float, float]:
    """Pre-impact state of the LIP P1 orbit whose pre-impact DCM is x_h (T_s = step period)."""
    sigma1 = orbital_slope(omega, t_ssp)
    x_minus = x_h / (1.0 + sigma1 / omega)  # Eq. 4
    xd_minus = omega * (x_h - x_minus)  # Eq. 4
    return x_minus, xd_minus


def p1_target_hlip(x_h: float, omega: float, t_ssp: float, t_dsp: float) -> tuple[float, float]:
    """H-LIP extension of Eq. 4: the H-LIP P1 orbit whose pre-impact DCM is x_h.

    An H-LIP P1 orbit starts its SSP at (-x*, xd*) and ends it at (x*, xd*) (energy
    conservation in SSP with equal velocities), so xd* = sigma1(T_SSP) x* whatever T_DSP
    is; the DSP only sets the orbit's step length 2 x* + T_DSP xd*. Hence the mapping is
    Eq. 4 with sigma1 evaluated at T_SSP (not at the step period); ``t_dsp`` is accepted
    so callers state the gait they mean (and is checked), but it does not move the state.
    """  # Eq. 4 (H-LIP)
    if t_dsp < 0.0:
        raise ValueError(f"p1_target_hlip: t_dsp must be >= 0, got {t_dsp}")
    return p1_target(x_h, omega, t_ssp)


def p1_step_length(x_star: float, xd_star: float, t_dsp: float) -> float:
    """Nominal step length of the P1 orbit through (x*, xd*): u* = 2 x* + T_DSP xd*."""  # Eq. 5
    return 2.0 * x_star + t_dsp * xd_star


def p1_speed(x_star: float, xd_star: float, omega: float, t_ssp: float, t_dsp: float) -> float:
    """Mean walking speed of the P1 orbit: step length / (T_SSP + T_DSP)."""
    del omega  # the orbit is given by its state; omega is in the signature for symmetry
    return p1_step_length(x_star, xd_star, t_dsp) / (t_ssp + t_dsp)


def p1_xh_for_speed(v: float, omega: float, t_ssp: float, t_dsp: float) -> float:
    """The pilot CoM x_H that the H-LIP Eq. 4 mapping turns into a P1 orbit of mean speed v."""
    sigma1 = orbital_slope(omega, t_ssp)
    # v (T_S + T_D) = (2 + T_D sigma1) x*  and  x_H = (1 + sigma1 / omega) x*
    x_star = v * (t_ssp + t_dsp) / (2.0 + t_dsp * sigma1)
    return x_star * (1.0 + sigma1 / omega)


def p1_start_dcm(v: float, omega: float, t_ssp: float, t_dsp: float) -> float:
    """DCM relative to the stance foot at the start of an SSP of the P1 orbit of mean speed v.

    The orbit starts its SSP at (-x*, sigma1 x*) with x* = v (T_S + T_D) / (2 + T_D sigma1)
    (``p1_xh_for_speed``), so its DCM there is x* (sigma1 / omega - 1): the next-step DCM
    a walker on that orbit lands with, ahead of its new foot when v > 0."""
    sigma1 = orbital_slope(omega, t_ssp)
    x_star = v * (t_ssp + t_dsp) / (2.0 + t_dsp * sigma1)
    return dcm(-x_star, sigma1 * x_star, omega)


# -- deadbeat step controller -------------------------------------------------------------
def deadbeat_gain(
    omega: float, t_ssp: float, t_dsp: float, speed_ratio: float = 1.0
) -> tuple[float, float]:
    """K = [1, T_DSP + coth(omega T_SSP) / omega]: A + B K is nilpotent (A+BK)^2 = 0."""  # Eq. 6
    # with a braking DSP (dsp_matrix, ratio b): det = 0 needs k1 = 1, trace = 0 gives
    # k2 = (1 + b) T_DSP / 2 + b coth(omega T_SSP) / omega (b = 1: Eq. 6)
    b = speed_ratio
    return 1.0, 0.5 * (1.0 + b) * t_dsp + b / (omega * math.tanh(omega * t_ssp))


def deadbeat_step(
    x_minus: float,
    xd_minus: float,
    x_star: float,
    xd_star: float,
    omega: float,
    t_ssp: float,
    t_dsp: float,
) -> float:
    """Step length u = x^- + x^-* + T_DSP xd^- + coth(T_SSP w)/w (xd^- - xd^-*)."""  # Eq. 6
    # Equal to u* + K (x - x*) with u* = 2 x* + T_DSP xd* (p1_step_length) and K above.
    coth = 1.0 / math.tanh(omega * t_ssp)
    return x_minus + x_star + t_dsp * xd_minus + coth / omega * (xd_minus - xd_star)


def hlip_step(
    x_minus: float,
    xd_minus: float,
    step_length: float,
    omega: float,
    t_ssp: float,
    t_dsp: float,
) -> tuple[float, float]:
    """One S2S step through the hybrid flow: DSP, reset Eq. 2b, SSP -> next pre-impact."""
    x, xd = dsp_flow(*reset_s2d(x_minus, xd_minus), t_dsp)  # Eq. 3b, Eq. 2a
    x, xd = reset_d2s(x, xd, step_length)  # Eq. 2b
    return ssp_flow(x, xd, omega, t_ssp)  # Eq. 3a


# -- frontal plane: P2 orbit of stepping in place -----------------------------------------
def p2_orbit(
    omega: float,
    t_ssp: float,
    t_dsp: float,
    step_width: float,
    stance_side: int = LEFT,
    speed_ratio: float = 1.0,
) -> tuple[float, float]:
    """Pre-impact lateral state (y*, yd*) of the symmetric P2 orbit of stepping in place.

    Feet ``step_width`` apart, left foot at +y. On the orbit the SSP is symmetric in time
    (y = a cosh(w (t - T/2))) so yd* = sigma2 y*, and stepping from (y*, yd*) by the width
    to the other side lands on the mirrored state: -y* = y* + T_DSP yd* + step_width
    (left stance, next foot at -width). Returned for ``stance_side`` (left: y* < 0, the
    CoM is inside, to the right of the left foot; right: the mirror image).

    With a braking DSP (``speed_ratio`` b < 1, ``dsp_matrix``) the SSP is no longer
    symmetric in time: the orbit is the fixed point z = Phi (-D z - w e1), mirrored, i.e.
    (I + Phi D) z = -w Phi e1, solved in closed form (2 x 2).
    """
    sign = 1.0 if stance_side == LEFT else -1.0
    if speed_ratio == 1.0:
        sigma2 = orbital_slope_p2(omega, t_ssp)
        y_left = -step_width / (2.0 + t_dsp * sigma2)
        return sign * y_left, sign * sigma2 * y_left
    b = speed_ratio
    ch, sh = math.cosh(omega * t_ssp), math.sinh(omega * t_ssp)
    t_d = 0.5 * (1.0 + b) * t_dsp
    m11, m12 = 1.0 + ch, ch * t_d + b * sh / omega
    m21, m22 = omega * sh, 1.0 + omega * sh * t_d + b * ch
    r1, r2 = -step_width * ch, -step_width * omega * sh
    det = m11 * m22 - m12 * m21
    y_left = (r1 * m22 - m12 * r2) / det
    yd_left = (m11 * r2 - m21 * r1) / det
    return sign * y_left, sign * yd_left


def p2_step(
    y_minus: float,
    yd_minus: float,
    stance_side: int,
    omega: float,
    t_ssp: float,
    t_dsp: float,
    step_width: float,
    gain: float = 1.0,
    speed_ratio: float = 1.0,
) -> float:
    """Lateral step (next foot y relative to the stance foot) for the P2 in-place orbit.

    Nominal: the foot-width rule, -width from a left stance foot, +width from a right one
    (the paper's rule; ``gain`` = 0). Plus ``gain`` times the deadbeat correction K e on
    the pre-impact error to the P2 orbit: with gain 1 the error is gone in two steps,
    because the error dynamics e_{k+1} = (A + B K) e_k are the same as in Eq. 6.
    ``speed_ratio``: the DSP's model (``dsp_matrix``), for the orbit and the gain.
    """  # Eq. 6 (frontal)
    y_star, yd_star = p2_orbit(omega, t_ssp, t_dsp, step_width, stance_side, speed_ratio)
    u_nominal = -step_width if stance_side == LEFT else step_width
    k1, k2 = deadbeat_gain(omega, t_ssp, t_dsp, speed_ratio)
    return u_nominal + gain * (k1 * (y_minus - y_star) + k2 * (yd_minus - yd_star))


def p2_orbit_dcm(
    omega: float,
    t_ssp: float,
    t_dsp: float,
    step_width: float,
    h: float,
    speed_ratio: float = 1.0,
    dt: float = 0.001,
) -> np.ndarray:
    """The normalised lateral DCM (y + yd / omega) / h of the P2 orbit over one period (two
    steps, world y, feet at +-width / 2), sampled every dt from a touchdown that ends a
    left-stance SSP: the orbit a walker at this timing and width swings on, for comparing
    the robot's with the scaled pilot's (docs/reference.md, "The frontal error")."""
    y, yd = p2_orbit(omega, t_ssp, t_dsp, step_width, LEFT, speed_ratio)
    y += 0.5 * step_width  # world y; the next SSP is on the right foot at -width / 2
    b, n_d, n_s = speed_ratio, round(t_dsp / dt), round(t_ssp / dt)
    half = np.empty(n_d + n_s)
    for i in range(n_d):  # the DSP's velocity falls linearly to b times its start
        t = i * dt
        half[i] = (
            y
            + yd * t * (1.0 + 0.5 * (b - 1.0) * t / t_dsp)
            + yd * (1.0 + (b - 1.0) * t / t_dsp) / omega
        )
    y, yd = y + 0.5 * (1.0 + b) * yd * t_dsp, b * yd
    x0 = y + 0.5 * step_width  # relative to the right foot
    for i in range(n_s):
        x, xd = ssp_flow(x0, yd, omega, i * dt)
        half[n_d + i] = x - 0.5 * step_width + xd / omega
    half /= h
    return np.concatenate([half, -half])  # the left-stance half is the mirror image


# -- human -> robot scaling ---------------------------------------------------------------
def scale_length(x_h: float, h_h: float, h_r: float) -> float:
    """A pilot length scaled to the robot: x_R = x_H h_R / h_H."""
    return x_h * (h_r / h_h)


def normalised_dcm(x: float, xd: float, omega: float, h: float) -> float:
    """xi / h: the quantity robot and pilot share (dimensionless)."""
    return (x + xd / omega) / h


def scale_velocity(xd_h: float, h_h: float, omega_h: float, h_r: float, omega_r: float) -> float:
    """A pilot velocity scaled so the normalised velocity xd/(h omega) is equal on both sides."""
    return xd_h * (h_r * omega_r) / (h_h * omega_h)


# -- general two-step reachability (used to come to rest, where no P1/P2 orbit applies) ---
def two_step_to(
    x_minus: float,
    xd_minus: float,
    x_target: float,
    xd_target: float,
    omega: float,
    t_ssp: float,
    t_dsp: float,
) -> tuple[float, float]:
    """Step lengths (u0, u1) that take the pre-impact state to any target in two steps.

    Solves x_2 = A^2 x_0 + A B u_0 + B u_1 = x_target (Eq. 5); the S2S pair is
    controllable, so the 2x2 system is regular for T_SSP > 0 (NaNs where it is not: the
    caller falls back). Apply u0 now, re-solve next step (receding horizon): then u1 is
    recomputed from the measured state.
    """  # Eq. 5
    A, B = s2s_matrices(omega, t_ssp, t_dsp)
    x0 = np.array([x_minus, xd_minus])
    rhs = np.array([x_target, xd_target]) - A @ (A @ x0)
    M = np.column_stack((A @ B, B))
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    if not (math.isfinite(det) and abs(det) > 1e-12):  # T_SSP -> 0: no two-step solution
        return math.nan, math.nan
    u0 = (rhs[0] * M[1, 1] - M[0, 1] * rhs[1]) / det  # Cramer's rule: no LinAlgError
    u1 = (M[0, 0] * rhs[1] - rhs[0] * M[1, 0]) / det
    return float(u0), float(u1)


# -- Eq. 14: the swing-foot height the pilot is assumed to follow ---------------------------
def swing_z(t: float, t_ssp: float, z_cl: float, z0: float = 0.0) -> float:
    """p_z(s) = z0 + z_cl/2 (1 - cos(2 pi s)), s = t / T_SSP (clipped to one swing)."""  # Eq. 14
    s = min(max(t / t_ssp, 0.0), 1.0)
    return z0 + 0.5 * z_cl * (1.0 - math.cos(2.0 * math.pi * s))


def swing_crossing_times(
    t_ssp: float, z_cl: float, swing_on_z: float, contact_z: float, z0: float = 0.0
) -> tuple[float, float]:
    """When an Eq. 14 swing rises through ``swing_on_z`` and falls through ``contact_z``.

    The reference detects SSP with these thresholds, so the SSP it sees (and the HWR's
    T_SSP) is t_down - t_up, shorter than the Eq. 14 period by the time spent below the
    thresholds; the DSP it sees is longer by the same amount.
    """  # Eq. 14

    def s_at(height: float) -> float:
        c = 1.0 - 2.0 * (height - z0) / z_cl
        return math.acos(min(max(c, -1.0), 1.0)) / (2.0 * math.pi)

    return s_at(swing_on_z) * t_ssp, (1.0 - s_at(contact_z)) * t_ssp


def detected_gait(
    t_ssp: float, t_dsp: float, z_cl: float, swing_on_z: float, contact_z: float
) -> tuple[float, float]:
    """(SSP, DSP) durations as the thresholded phase detector sees an Eq. 14 gait."""
    t_up, t_down = swing_crossing_times(t_ssp, z_cl, swing_on_z, contact_z)
    ssp = t_down - t_up
    return ssp, t_dsp + (t_ssp - ssp)
