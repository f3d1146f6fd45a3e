"""common/lip.py against analytic facts and a numerical integration of Eq. 1."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from common import lip

G = 9.81
OMEGA_H = lip.lip_omega(G, 1.05)
OMEGA_R = lip.lip_omega(G, 0.58)
T_SSP, T_DSP = 0.25, 0.075

finite = st.floats(-0.5, 0.5, allow_nan=False)
gaits = st.tuples(
    st.floats(2.0, 5.0),  # omega
    st.floats(0.15, 0.6),  # t_ssp
    st.floats(0.0, 0.2),  # t_dsp
)


def integrate_eq1(x0, xd0, omega, t, ssp=True):
    """Eq. 1 integrated numerically (RK45/DOP853, tight tolerances)."""
    k = omega**2 if ssp else 0.0
    sol = solve_ivp(
        lambda _t, s: [s[1], k * s[0]],
        (0.0, t),
        [x0, xd0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-13,
    )
    return sol.y[0, -1], sol.y[1, -1]


def test_omega_matches_design_constants():
    assert abs(OMEGA_R - 4.11) < 0.01
    assert abs(OMEGA_H - 3.06) < 0.01
    with pytest.raises(ValueError):
        lip.lip_omega(G, 0.0)


@pytest.mark.parametrize("x0, xd0, t", [(0.05, -0.3, 0.25), (-0.04, 0.4, 0.4), (0.0, 0.2, 0.6)])
def test_closed_forms_match_numerical_integration(x0, xd0, t):
    for omega in (OMEGA_H, OMEGA_R):
        x, xd = lip.ssp_flow(x0, xd0, omega, t)
        xn, xdn = integrate_eq1(x0, xd0, omega, t, ssp=True)
        assert abs(x - xn) < 1e-6 and abs(xd - xdn) < 1e-6
    x, xd = lip.dsp_flow(x0, xd0, t)
    xn, xdn = integrate_eq1(x0, xd0, OMEGA_H, t, ssp=False)
    assert abs(x - xn) < 1e-6 and abs(xd - xdn) < 1e-6


def test_ssp_flow_is_the_c1_c2_form_of_eq3():
    x_plus, xd_plus, omega, t = 0.03, 0.25, OMEGA_H, 0.17
    c1 = 0.5 * (x_plus + xd_plus / omega)
    c2 = 0.5 * (x_plus - xd_plus / omega)
    x, xd = lip.ssp_flow(x_plus, xd_plus, omega, t)
    assert x == pytest.approx(c1 * math.exp(omega * t) + c2 * math.exp(-omega * t), abs=1e-14)
    assert xd == pytest.approx(omega * (c1 * math.exp(omega * t) - c2 * math.exp(-omega * t)))


def test_reset_maps():
    assert lip.reset_s2d(0.1, 0.2) == (0.1, 0.2)
    assert lip.reset_d2s(0.1, 0.2, 0.3) == pytest.approx((-0.2, 0.2))


@given(gaits, finite, finite, finite)
@settings(max_examples=60, deadline=None)
def test_s2s_matrices_equal_the_hybrid_flow(gait, x, xd, u):
    omega, t_ssp, t_dsp = gait
    A, B = lip.s2s_matrices(omega, t_ssp, t_dsp)
    predicted = A @ np.array([x, xd]) + B * u
    flowed = lip.hlip_step(x, xd, u, omega, t_ssp, t_dsp)
    np.testing.assert_allclose(predicted, flowed, atol=1e-12)


@given(gaits, st.floats(-0.3, 0.3))
@settings(max_examples=60, deadline=None)
def test_p1_orbit_is_a_fixed_point_of_the_s2s_map(gait, x_h):
    omega, t_ssp, t_dsp = gait
    x_star, xd_star = lip.p1_target_hlip(x_h, omega, t_ssp, t_dsp)
    u_star = lip.p1_step_length(x_star, xd_star, t_dsp)
    A, B = lip.s2s_matrices(omega, t_ssp, t_dsp)
    np.testing.assert_allclose(A @ [x_star, xd_star] + B * u_star, [x_star, xd_star], atol=1e-12)
    # and on the orbit, the post-reset SSP start is the mirror image (x+, xd+) = (-x-, xd-)
    x_dsp_end, _ = lip.dsp_flow(x_star, xd_star, t_dsp)
    x_plus, xd_plus = lip.reset_d2s(x_dsp_end, xd_star, u_star)
    assert x_plus == pytest.approx(-x_star, abs=1e-12) and xd_plus == pytest.approx(xd_star)


@given(gaits, st.floats(-0.3, 0.3))
@settings(max_examples=60, deadline=None)
def test_eq4_puts_the_preimpact_dcm_at_x_h_on_the_orbital_line(gait, x_h):
    omega, t_ssp, t_dsp = gait
    for x_m, xd_m in (
        lip.p1_target(x_h, omega, t_ssp),
        lip.p1_target_hlip(x_h, omega, t_ssp, t_dsp),
    ):
        assert lip.dcm(x_m, xd_m, omega) == pytest.approx(x_h, abs=1e-12)
        assert xd_m == pytest.approx(lip.orbital_slope(omega, t_ssp) * x_m, abs=1e-12)


@given(gaits, st.floats(-0.3, 0.3), finite, st.floats(-2.0, 2.0))
@settings(max_examples=100, deadline=None)
def test_deadbeat_reaches_the_p1_orbit_in_exactly_two_steps(gait, x_h, x0, xd0):
    omega, t_ssp, t_dsp = gait
    x_star, xd_star = lip.p1_target_hlip(x_h, omega, t_ssp, t_dsp)
    state = (x0, xd0)
    errors = []
    for _ in range(3):
        u = lip.deadbeat_step(*state, x_star, xd_star, omega, t_ssp, t_dsp)
        state = lip.hlip_step(*state, u, omega, t_ssp, t_dsp)
        errors.append(math.hypot(state[0] - x_star, (state[1] - xd_star) / omega))
    assert errors[1] < 1e-9 and errors[2] < 1e-9


def test_deadbeat_one_step_is_not_enough_in_general():
    # the error after one step is (-(e_v)/(w sinh(w T)), 0): nonzero when e_v != 0
    x_star, xd_star = lip.p1_target_hlip(0.1, OMEGA_H, T_SSP, T_DSP)
    u = lip.deadbeat_step(0.0, 0.0, x_star, xd_star, OMEGA_H, T_SSP, T_DSP)
    x1, _ = lip.hlip_step(0.0, 0.0, u, OMEGA_H, T_SSP, T_DSP)
    expected = xd_star / (OMEGA_H * math.sinh(OMEGA_H * T_SSP))
    assert x1 - x_star == pytest.approx(expected, rel=1e-9)
    assert abs(x1 - x_star) > 1e-3


@given(gaits)
@settings(max_examples=60, deadline=None)
def test_deadbeat_gain_makes_a_plus_bk_nilpotent(gait):
    omega, t_ssp, t_dsp = gait
    A, B = lip.s2s_matrices(omega, t_ssp, t_dsp)
    K = np.array(lip.deadbeat_gain(omega, t_ssp, t_dsp))
    closed = A + np.outer(B, K)  # u = u* + K e  ->  e+ = (A + B K) e
    assert np.abs(closed @ closed).max() < 1e-9 * max(1.0, np.abs(closed).max())
    # Eq. 6 is u* + K e
    x_star, xd_star, x, xd = 0.03, 0.25, 0.01, -0.1
    u = lip.deadbeat_step(x, xd, x_star, xd_star, omega, t_ssp, t_dsp)
    u_ref = lip.p1_step_length(x_star, xd_star, t_dsp) + K @ [x - x_star, xd - xd_star]
    assert u == pytest.approx(u_ref, abs=1e-12)


@pytest.mark.parametrize("v", [-0.2, 0.0, 0.1, 0.2, 0.3])
def test_p1_speed_and_its_inverse(v):
    x_h = lip.p1_xh_for_speed(v, OMEGA_H, T_SSP, T_DSP)
    x_star, xd_star = lip.p1_target_hlip(x_h, OMEGA_H, T_SSP, T_DSP)
    assert lip.p1_speed(x_star, xd_star, OMEGA_H, T_SSP, T_DSP) == pytest.approx(v, abs=1e-12)
    # the mean speed is also the world distance the CoM covers in one step period
    x_dsp_end, xd = lip.dsp_flow(x_star, xd_star, T_DSP)  # relative to the old foot
    u = lip.p1_step_length(x_star, xd_star, T_DSP)
    x_plus, xd = lip.reset_d2s(x_dsp_end, xd, u)  # relative to the new foot, u ahead
    x_end, _ = lip.ssp_flow(x_plus, xd, OMEGA_H, T_SSP)
    distance = (x_dsp_end - x_star) + (x_end - x_plus)
    assert distance / (T_SSP + T_DSP) == pytest.approx(v, abs=1e-9)


@pytest.mark.parametrize("v", [-0.2, 0.0, 0.2, 0.4])
def test_p1_start_dcm_is_the_orbits_dcm_at_lift_off(v):
    """The P1 orbit of speed v, walked one step: the DCM over the new foot at its SSP
    start is p1_start_dcm; the robot's orbit (omega_R) needs less than the pilot's
    (omega_H) at the same speed and timing."""
    x_h = lip.p1_xh_for_speed(v, OMEGA_R, T_SSP, T_DSP)
    x_star, xd_star = lip.p1_target_hlip(x_h, OMEGA_R, T_SSP, T_DSP)
    x, xd = lip.dsp_flow(x_star, xd_star, T_DSP)
    x, xd = lip.reset_d2s(x, xd, lip.p1_step_length(x_star, xd_star, T_DSP))
    d = lip.p1_start_dcm(v, OMEGA_R, T_SSP, T_DSP)
    assert d == pytest.approx(lip.dcm(x, xd, OMEGA_R), abs=1e-12)
    assert d == pytest.approx(lip.dcm(-x_star, xd_star, OMEGA_R), abs=1e-12)
    if v > 0:
        assert 0.0 < d < lip.p1_start_dcm(v, OMEGA_H, T_SSP, T_DSP)


def test_p1_speed_grows_with_x_h_and_is_sane_for_the_pilot():
    x_h = lip.p1_xh_for_speed(0.3, OMEGA_H, T_SSP, T_DSP)
    assert 0.05 < x_h < 0.3  # a lean of about 14 cm for 0.3 m/s: plausible on the HMI
    assert lip.p1_xh_for_speed(0.1, OMEGA_H, T_SSP, T_DSP) < x_h


@pytest.mark.parametrize("side", [lip.LEFT, lip.RIGHT])
def test_p2_orbit_is_a_period_two_orbit_of_the_hybrid_flow(side):
    width = 0.175
    y, yd = lip.p2_orbit(OMEGA_H, T_SSP, T_DSP, width, side)
    assert yd == pytest.approx(lip.orbital_slope_p2(OMEGA_H, T_SSP) * y)
    assert (y < 0) == (side == lip.LEFT)  # CoM inside the stance foot
    u1 = lip.p2_step(y, yd, side, OMEGA_H, T_SSP, T_DSP, width, gain=1.0)
    assert abs(u1) == pytest.approx(width)
    y1, yd1 = lip.hlip_step(y, yd, u1, OMEGA_H, T_SSP, T_DSP)
    assert (y1, yd1) == pytest.approx((-y, -yd), abs=1e-12)
    other = lip.RIGHT if side == lip.LEFT else lip.LEFT
    assert lip.p2_orbit(OMEGA_H, T_SSP, T_DSP, width, other) == pytest.approx((y1, yd1))
    u2 = lip.p2_step(y1, yd1, other, OMEGA_H, T_SSP, T_DSP, width, gain=1.0)
    assert lip.hlip_step(y1, yd1, u2, OMEGA_H, T_SSP, T_DSP) == pytest.approx((y, yd), abs=1e-12)


@given(st.floats(-0.1, 0.1), st.floats(-0.5, 0.5))
@settings(max_examples=60, deadline=None)
def test_p2_step_with_deadbeat_gain_recovers_in_two_steps(dy, dyd):
    width, side = 0.1, lip.LEFT
    y, yd = lip.p2_orbit(OMEGA_R, T_SSP, T_DSP, width, side)
    state = (y + dy, yd + dyd)
    for k in range(3):
        s = side if k % 2 == 0 else 1 - side
        u = lip.p2_step(*state, s, OMEGA_R, T_SSP, T_DSP, width, gain=1.0)
        state = lip.hlip_step(*state, u, OMEGA_R, T_SSP, T_DSP)
        if k >= 1:
            target = lip.p2_orbit(OMEGA_R, T_SSP, T_DSP, width, 1 - s)
            assert state == pytest.approx(target, abs=1e-9)


def _braking_step(y, yd, u, ratio):
    """One step on a plant whose DSP brakes (velocity linear to ratio x its start)."""
    y, yd = y + 0.5 * (1.0 + ratio) * T_DSP * yd - u, ratio * yd
    return lip.ssp_flow(y, yd, OMEGA_R, T_SSP)


def test_braking_dsp_matrix_is_eq_3b_at_ratio_one_and_a_linear_speed_ramp_below():
    assert lip.dsp_matrix(T_DSP) @ [0.02, 0.3] == pytest.approx(lip.dsp_flow(0.02, 0.3, T_DSP))
    y, yd = lip.dsp_matrix(0.1, 0.6) @ [0.0, 0.5]  # 0.5 -> 0.3 m/s over 0.1 s: mean 0.4
    assert (y, yd) == pytest.approx((0.04, 0.3))


@pytest.mark.parametrize("ratio", [0.6, 0.8, 1.0, 1.1])
def test_p2_orbit_and_deadbeat_with_a_braking_dsp(ratio):
    width = 0.1
    y, yd = lip.p2_orbit(OMEGA_R, T_SSP, T_DSP, width, lip.LEFT, ratio)
    # the mirrored fixed point of the braking plant, stepping the width
    assert _braking_step(y, yd, -width, ratio) == pytest.approx((-y, -yd), abs=1e-12)
    A, B = lip.s2s_matrices(OMEGA_R, T_SSP, T_DSP, ratio)
    M = A + np.outer(B, lip.deadbeat_gain(OMEGA_R, T_SSP, T_DSP, ratio))
    assert np.abs(M @ M).max() < 1e-12  # deadbeat: two steps
    # from off the orbit the matched model is on it after two steps, at the width
    state, side = (y + 0.03, yd - 0.2), lip.LEFT
    for _ in range(2):
        u = lip.p2_step(*state, side, OMEGA_R, T_SSP, T_DSP, width, 1.0, ratio)
        state, side = _braking_step(*state, u, ratio), 1 - side
    assert state == pytest.approx(lip.p2_orbit(OMEGA_R, T_SSP, T_DSP, width, side, ratio))
    u = lip.p2_step(*state, side, OMEGA_R, T_SSP, T_DSP, width, 1.0, ratio)
    assert abs(u) == pytest.approx(width)


def test_a_constant_velocity_model_on_a_braking_plant_settles_wider():
    """What the robot did (docs/reference.md, "Why the robot steps wider"): the H-LIP's
    P2 step on a plant that brakes in DSP settles on a wider orbit."""
    state, side, ratio = lip.p2_orbit(OMEGA_R, T_SSP, T_DSP, 0.1, lip.LEFT), lip.LEFT, 0.73
    for _ in range(40):
        u = lip.p2_step(*state, side, OMEGA_R, T_SSP, T_DSP, 0.1, 1.0)
        state, side = _braking_step(*state, u, ratio), 1 - side
    assert abs(u) > 0.13


def test_p2_step_gain_zero_is_the_foot_width_rule():
    for side, sign in ((lip.LEFT, -1.0), (lip.RIGHT, 1.0)):
        assert lip.p2_step(0.3, 1.0, side, OMEGA_R, T_SSP, T_DSP, 0.1, gain=0.0) == sign * 0.1


@pytest.mark.parametrize("ratio", [1.0, 0.74])
def test_p2_orbit_dcm_swings_as_far_as_the_orbit_says(ratio):
    w, t_s, t_d, width, h = OMEGA_R, 0.205, 0.176, 0.144, 0.58
    xi = lip.p2_orbit_dcm(w, t_s, t_d, width, h, ratio)
    n = len(xi) // 2
    assert len(xi) == 2 * (round(t_s * 1000) + round(t_d * 1000))
    np.testing.assert_allclose(xi[n:], -xi[:n])  # the other foot's step is the mirror image
    # periodic: the last sample leads into the first by one sample's change at most
    assert abs(xi[-1] - xi[0]) <= 1.5 * np.max(np.abs(np.diff(xi)))
    if ratio == 1.0:
        # by hand: a = w / (2 + T_D sigma2) inside the stance foot, speed sigma2 a at the SSP
        # start, so the DCM lies a (1 - tanh(omega T_S / 2)) inside it, at its farthest out
        th = math.tanh(w * t_s / 2.0)
        a = width / (2.0 + t_d * w * th)
        assert np.max(np.abs(xi)) == pytest.approx((width / 2.0 - a * (1.0 - th)) / h, rel=1e-9)
    # a narrower orbit swings less, in proportion (the orbit is linear in the width)
    np.testing.assert_allclose(lip.p2_orbit_dcm(w, t_s, t_d, 0.12, h, ratio), xi * 0.12 / width)


def test_scaling_helpers_preserve_normalised_dcm():
    x_h, xd_h, h_h, h_r = 0.12, 0.4, 1.05, 0.58
    x_r = lip.scale_length(x_h, h_h, h_r)
    xd_r = lip.scale_velocity(xd_h, h_h, OMEGA_H, h_r, OMEGA_R)
    assert x_r == pytest.approx(0.12 * 0.58 / 1.05)
    assert lip.normalised_dcm(x_r, xd_r, OMEGA_R, h_r) == pytest.approx(
        lip.normalised_dcm(x_h, xd_h, OMEGA_H, h_h)
    )


def test_orbital_slopes():
    w, t = OMEGA_H, T_SSP
    assert lip.orbital_slope(w, t) == pytest.approx(w * math.cosh(w * t / 2) / math.sinh(w * t / 2))
    assert lip.orbital_slope(w, t) * lip.orbital_slope_p2(w, t) == pytest.approx(w * w)


@given(gaits, finite, finite, finite, finite)
@settings(max_examples=60, deadline=None)
def test_two_step_to_reaches_any_target(gait, x0, xd0, xt, xdt):
    omega, t_ssp, t_dsp = gait
    u0, u1 = lip.two_step_to(x0, xd0, xt, xdt, omega, t_ssp, t_dsp)
    state = lip.hlip_step(x0, xd0, u0, omega, t_ssp, t_dsp)
    state = lip.hlip_step(*state, u1, omega, t_ssp, t_dsp)
    assert state == pytest.approx((xt, xdt), abs=1e-8)


def test_eq14_swing_and_its_threshold_crossings():
    t_ssp, z_cl = 0.25, 0.06
    assert lip.swing_z(0.0, t_ssp, z_cl) == 0.0
    assert lip.swing_z(t_ssp / 2, t_ssp, z_cl) == pytest.approx(z_cl)
    assert lip.swing_z(t_ssp, t_ssp, z_cl) == pytest.approx(0.0, abs=1e-15)
    t_up, t_down = lip.swing_crossing_times(t_ssp, z_cl, 0.007, 0.004)
    assert lip.swing_z(t_up, t_ssp, z_cl) == pytest.approx(0.007)
    assert lip.swing_z(t_down, t_ssp, z_cl) == pytest.approx(0.004)
    assert 0 < t_up < t_ssp / 2 < t_down < t_ssp
    ssp, dsp = lip.detected_gait(t_ssp, 0.075, z_cl, 0.007, 0.004)
    assert ssp == pytest.approx(t_down - t_up) and ssp + dsp == pytest.approx(0.325)


def _hold(x, xd, x_rest, cop, omega, seconds, dt=1e-3):
    cops = []
    for _ in range(round(seconds / dt)):
        xi = x + xd / omega
        x, xd, xdd = lip.dsp_hold_flow(x, xd, x_rest, cop, omega, dt)
        cops.append(x - xdd / omega**2)  # the CoP of the tick (Eq. 1: xdd = w^2 (x - p))
        assert min(min(cop), xi) - 1e-9 <= cops[-1] <= max(max(cop), xi) + 1e-9
    return x, xd


def test_dsp_hold_brings_a_moving_com_to_rest_on_the_feet():
    omega = lip.lip_omega(9.81, 0.58)
    # the robot's lateral CoM crossing its support at 0.3 m/s, feet at -0.1 and +0.15
    x, xd = _hold(-0.05, 0.3, 0.1, (-0.1, 0.15), omega, 3.0)
    assert x == pytest.approx(0.1, abs=1e-4) and abs(xd) < 1e-3


def test_dsp_hold_never_diverges_with_the_dcm_beyond_the_feet():
    omega = lip.lip_omega(9.81, 1.05)
    # DCM 0.05 + 0.6 / 3.06 = 0.25, beyond a CoP range that ends at 0.15: held there
    x, xd = _hold(0.05, 0.6, 0.0, (-0.05, 0.15), omega, 4.0)
    assert x == pytest.approx(0.05 + 0.6 / omega, abs=1e-3) and abs(xd) < 1e-3


def test_two_step_to_is_nan_not_an_error_without_an_ssp():
    u0, u1 = lip.two_step_to(0.01, 0.1, 0.0, 0.0, 4.11, 0.0, 0.08)
    assert math.isnan(u0) and math.isnan(u1)


def test_frontal_plan_never_gives_a_nan_step():
    from services.reference.frontal_model import FrontalModel

    fm = FrontalModel()
    fm.start(4.11, True, 0.0, 0.0, 0.126, -0.126, 1, 0.2, (0.06, 0.4))
    fm.plan(0, 0.0, 0.0, 0.08)  # a zero SSP estimate
    assert math.isfinite(fm.step) and 0.06 <= abs(fm.step) <= 0.4
