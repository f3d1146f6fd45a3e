"""The paper's control laws checked against numbers derived by hand (no simulation).

Eq. 10 torso PD (services/controller/torso_pd.py), Eq. 12 stance torques
(services/controller/stance.py), Eq. 15 swing PD (services/controller/swing_pd.py) and the
reference's foothold limits (services/reference/foothold.py). Every expected value is
worked out in the comment beside it, never by calling the code under test, so these tests
catch a law that changes shape, not just one that stops being self-consistent.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.messages import LEFT, RIGHT
from services.controller.stance import stance_torque
from services.controller.swing_pd import swing_pd
from services.controller.torso_pd import TorsoPD
from services.reference.foothold import lateral_step, sagittal_step

# -- Eq. 10: torso task-space PD ------------------------------------------------------------
# Different gains on every axis, so a value landing on the wrong axis cannot pass by chance.
KP = (100.0, 200.0, 1000.0, 50.0, 60.0, 20.0)  # [x, y, z, roll, pitch, yaw]
KD = (10.0, 20.0, 80.0, 5.0, 6.0, 2.0)
MASS, G = 10.0, 9.81
WEIGHT = 98.1  # m g = 10 * 9.81


def _torso_pd(ff_gain: float = 1.0) -> TorsoPD:
    return TorsoPD(
        kp=np.array(KP),
        kd=np.array(KD),
        mass=MASS,
        g=G,
        ff_gain=ff_gain,
        max_pos_error=0.15,
        max_rot_error=0.5,
    )


def _wrench(
    pd: TorsoPD,
    *,
    p: tuple[float, float, float] = (0.1, -0.2, 0.6),
    v: tuple[float, float, float] = (0.0, 0.0, 0.0),
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
    w: tuple[float, float, float] = (0.0, 0.0, 0.0),
    p_d: tuple[float, float, float] | None = None,
    v_d: tuple[float, float, float] | None = None,
    rpy_d: tuple[float, float, float] | None = None,
    ff: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """F_d for a state; each desired value defaults to the actual one (no error there)."""
    return pd.wrench(
        np.array(p),
        np.array(v),
        np.array(rpy),
        np.array(w),
        np.array(p if p_d is None else p_d),
        np.array(v if v_d is None else v_d),
        np.array(rpy if rpy_d is None else rpy_d),
        np.array(ff),
    )


def test_torso_pd_zero_error_gives_only_the_feedforward_and_the_weight():
    out = _wrench(_torso_pd(ff_gain=0.5), v=(0.3, -0.1, 0.0), ff=(3.0, -2.0))
    # x: 0.5 * 3 = 1.5; y: 0.5 * -2 = -1.0; z: m g = 98.1 (ff_gain scales only the
    # Reference's horizontal force, never the weight); no rotation error, no moment
    np.testing.assert_allclose(out, [1.5, -1.0, WEIGHT, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)


def test_torso_pd_x_position_and_velocity_error_give_kp_e_plus_kd_edot():
    out = _wrench(_torso_pd(), p=(0.1, -0.2, 0.6), p_d=(0.15, -0.2, 0.6), v_d=(0.2, 0.0, 0.0))
    # x: e = 0.15 - 0.1 = 0.05, ed = 0.2 - 0 = 0.2 -> 100 * 0.05 + 10 * 0.2 = 5 + 2 = 7;
    # z holds just the weight, and nothing leaks onto y or the moments
    np.testing.assert_allclose(out, [7.0, 0.0, WEIGHT, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)


def test_torso_pd_y_error_uses_the_y_gains_and_the_feedforward_adds_on_top():
    out = _wrench(
        _torso_pd(),
        p=(0.0, 0.0, 0.6),
        p_d=(0.0, -0.02, 0.6),
        v=(0.0, 0.1, 0.0),
        v_d=(0.0, 0.0, 0.0),
        ff=(0.0, 4.0),
    )
    # y: e = -0.02, ed = 0 - 0.1 = -0.1 -> 200 * -0.02 + 20 * -0.1 = -4 - 2 = -6; + ff 4 = -2
    np.testing.assert_allclose(out, [0.0, -2.0, WEIGHT, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)


def test_torso_pd_z_error_adds_to_the_weight():
    out = _wrench(
        _torso_pd(),
        p=(0.0, 0.0, 0.6),
        p_d=(0.0, 0.0, 0.61),
        v=(0.0, 0.0, 0.1),
        v_d=(0.0, 0.0, 0.0),
    )
    # z: e = 0.01, ed = -0.1 -> 1000 * 0.01 + 80 * -0.1 = 10 - 8 = 2; + m g 98.1 = 100.1
    np.testing.assert_allclose(out, [0.0, 0.0, 100.1, 0.0, 0.0, 0.0], rtol=0, atol=1e-12)


def test_torso_pd_pitch_error_gives_a_restoring_moment_about_y():
    out = _wrench(_torso_pd(), rpy=(0.0, 0.0, 0.0), rpy_d=(0.0, 0.1, 0.0), w=(0.0, 0.5, 0.0))
    # pitch: e = 0.1 - 0 = 0.1 rad; the desired rate is 0 (level torso), the actual rate is
    # the world angular velocity 0.5 rad/s -> 60 * 0.1 - 6 * 0.5 = 6 - 3 = 3 N m about +y
    # (positive: it turns the torso towards the larger desired pitch)
    np.testing.assert_allclose(out, [0.0, 0.0, WEIGHT, 0.0, 3.0, 0.0], rtol=0, atol=1e-12)


def test_torso_pd_roll_error_gives_a_moment_about_x_only():
    out = _wrench(_torso_pd(), rpy=(0.2, 0.0, 0.0), rpy_d=(0.0, 0.0, 0.0))
    # roll: e = 0 - 0.2 = -0.2 rad -> 50 * -0.2 = -10 N m about x (rolls back to level)
    np.testing.assert_allclose(out, [0.0, 0.0, WEIGHT, -10.0, 0.0, 0.0], rtol=0, atol=1e-12)


def test_torso_pd_yaw_error_is_wrapped_across_pi():
    out = _wrench(_torso_pd(), rpy=(0.0, 0.0, math.pi - 0.05), rpy_d=(0.0, 0.0, -math.pi + 0.05))
    # yaw: raw e = (-pi + 0.05) - (pi - 0.05) = -2 pi + 0.1, the short way round is +0.1 rad
    # -> 20 * 0.1 = 2 N m about z (not 20 * (-6.18), a turn the long way round)
    np.testing.assert_allclose(out, [0.0, 0.0, WEIGHT, 0.0, 0.0, 2.0], rtol=0, atol=1e-9)


def test_torso_pd_saturates_the_proportional_errors_but_not_the_damping():
    # not in Eq. 10: the code clips the P errors (0.15 m, 0.5 rad) so a large reference jump
    # cannot ask for a huge wrench; the damping term stays linear
    out = _wrench(
        _torso_pd(),
        p=(0.0, 0.0, 0.6),
        p_d=(0.5, 0.0, 0.6),
        v_d=(1.0, 0.0, 0.0),
        rpy_d=(-1.0, 0.0, 0.0),
    )
    # x: e = 0.5 clipped to 0.15 -> 100 * 0.15 + 10 * 1.0 = 15 + 10 = 25
    # roll: e = -1.0 clipped to -0.5 -> 50 * -0.5 = -25
    np.testing.assert_allclose(out, [25.0, 0.0, WEIGHT, -25.0, 0.0, 0.0], rtol=0, atol=1e-12)


# -- Eq. 12: stance torques -------------------------------------------------------------------
# A hand-made leg: joint 1 of each leg (hip pitch, axis +y) sits H above the toe and heel,
# the toe D ahead of it and the heel D behind. The velocity of a point at r from the joint
# for a unit rate about +y is e_y x r:
#   toe  r = ( D, 0, -H): e_y x r = (1*(-H) - 0*0, 0*D - 0*(-H), 0*0 - 1*D) = (-H, 0, -D)
#   heel r = (-D, 0, -H): e_y x r = (-H, 0, +D)
# Joint 3 (knee, treated as a pure vertical actuator) moves both points by (0, 0, -1) per
# unit rate. The other joints do not move the points in this toy.
H, D = 0.5, 0.1


def _leg_jacobian() -> np.ndarray:
    """(6, 5) world-frame Jacobian of [toe; heel] w.r.t. one leg's 5 joints."""
    J = np.zeros((6, 5))
    J[0:3, 1] = (-H, 0.0, -D)  # toe, hip pitch
    J[3:6, 1] = (-H, 0.0, D)  # heel, hip pitch
    J[0:3, 3] = (0.0, 0.0, -1.0)  # toe, knee
    J[3:6, 3] = (0.0, 0.0, -1.0)  # heel, knee
    return J


def _both_legs_JT() -> np.ndarray:
    """(10, 12) J^T block diagonal per leg, the layout of MotorMap.JT."""
    JT = np.zeros((10, 12))
    JT[0:5, 0:6] = _leg_jacobian().T
    JT[5:10, 6:12] = _leg_jacobian().T
    return JT


def _no_posture(f: np.ndarray) -> np.ndarray:
    """Eq. 12 with the posture PD switched off: the force term alone."""
    z = np.zeros(10)
    return stance_torque(_both_legs_JT(), f, z, z, z, z, z)


def test_stance_torque_forward_ground_force_on_the_toe_needs_positive_hip_pitch():
    f = np.zeros(12)
    f[0] = 10.0  # left toe: the ground pushes the ROBOT forward with 10 N
    tau = _no_posture(f)
    # Joint rows of Eq. 8 at rest: 0 = tau + J^T f  ->  tau = -J^T f (f on the robot).
    # hip pitch: -(-H * 10) = 0.5 * 10 = 5 N m. Check by statics: to be pushed forward the
    # foot must push the ground backward, i.e. move the toe towards -x, which is +q
    # (toe vx = -H qd); the knee column has no x part: 0.
    expected = np.zeros(10)
    expected[1] = 5.0
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12)


def test_stance_torque_weight_on_the_toe_and_heel_of_the_right_leg():
    f = np.zeros(12)
    f[8] = 30.0  # right toe fz (point 2, z)
    f[11] = 50.0  # right heel fz (point 3, z)
    tau = _no_posture(f)
    # right leg = joints 5..9; tau = -J^T f:
    # hip pitch (5+1): -(-D * 30 + D * 50) = -(0.1 * 20) = -2 N m (the heel carries more)
    # knee (5+3): -(-1 * 30 + -1 * 50) = 80 N (the knee holds the 80 N up)
    # the left leg carries nothing: its joints get 0
    expected = np.zeros(10)
    expected[6] = -2.0
    expected[8] = 80.0
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12)


def test_stance_torque_sign_is_jt_times_the_force_the_foot_puts_on_the_ground():
    # the two conventions side by side: f on the robot in, tau = J^T (-f), where -f is the
    # force on the ground (Newton's third law), not J^T f
    f = np.array([2.0, -1.0, 40.0, 0.5, 0.0, 35.0, -3.0, 1.0, 20.0, 0.0, 0.0, 25.0])
    tau = _no_posture(f)
    JT = _both_legs_JT()
    # left hip pitch: -(-H*2 - D*40 + -H*0.5 + D*35) = -(-1 - 4 - 0.25 + 3.5) = 1.75
    # left knee:      -(-40 - 35) = 75
    # right hip pitch: -(-H*-3 - D*20 + 0 + D*25) = -(1.5 - 2 + 2.5) = -2
    # right knee:     -(-20 - 25) = 45
    expected = np.zeros(10)
    expected[[1, 3, 6, 8]] = (1.75, 75.0, -2.0, 45.0)
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tau, JT @ (-f), rtol=0, atol=1e-12)


def test_stance_torque_adds_the_posture_pd():
    q_post = np.array([0.0, 0.1, 0.0, -0.4, 0.2, 0.0, 0.1, 0.0, -0.4, 0.2])
    q = q_post.copy()
    q[0] = 0.05  # left hip yaw off its heading target
    q[8] = -0.5  # right knee
    qd = np.zeros(10)
    qd[0] = 0.2
    qd[4] = -1.0  # a joint at its target but moving: damping only
    kp = np.full(10, 40.0)
    kd = np.full(10, 2.0)
    f = np.zeros(12)
    f[2] = 10.0  # left toe fz
    tau = stance_torque(_both_legs_JT(), f, q, qd, q_post, kp, kd)
    # tau_po = kp (q_post - q) - kd qd (the posture target's rate is 0):
    # j0: 40 * (0 - 0.05) - 2 * 0.2 = -2 - 0.4 = -2.4
    # j4: 40 * 0 - 2 * -1 = 2
    # j8: 40 * (-0.4 - -0.5) = 40 * 0.1 = 4
    # plus -J^T f of the left toe fz 10: hip pitch -(-D * 10) = 1, knee -(-1 * 10) = 10
    expected = np.zeros(10)
    expected[[0, 1, 3, 4, 8]] = (-2.4, 1.0, 10.0, 2.0, 4.0)
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-12)


# -- Eq. 15: swing-leg joint PD ---------------------------------------------------------------
def test_swing_pd_is_kp_position_error_plus_kd_velocity_error_per_joint():
    q_d = np.array([0.0, 0.3, 0.1, -0.8, 0.5])
    qd_d = np.array([0.0, 1.0, 0.0, -2.0, 0.0])
    q = np.array([0.0, 0.2, 0.1, -0.6, 0.5])
    qd = np.array([0.0, 0.5, 0.4, -2.0, 0.0])
    kp = np.array([30.0, 60.0, 50.0, 80.0, 20.0])
    kd = np.array([1.0, 2.0, 3.0, 4.0, 0.5])
    tau = swing_pd(q_d, qd_d, q, qd, kp, kd)
    # j0: no error at all                       -> 0
    # j1: 60 * (0.3 - 0.2) + 2 * (1.0 - 0.5)    = 6 + 1 = 7
    # j2: 50 * 0 + 3 * (0 - 0.4)                = -1.2 (damping only)
    # j3: 80 * (-0.8 - -0.6) + 4 * (-2 - -2)    = -16 (stiffness only)
    # j4: no error                              -> 0
    np.testing.assert_allclose(tau, [0.0, 7.0, -1.2, -16.0, 0.0], rtol=0, atol=1e-12)


def test_swing_pd_with_no_error_gives_zero_torque_whatever_the_gains():
    q = np.array([0.1, -0.2, 0.3, -0.9, 0.4])
    qd = np.array([0.5, -0.5, 1.0, 0.0, -2.0])
    tau = swing_pd(q, qd, q, qd, np.full(5, 1e4), np.full(5, 1e3))
    # q_d = q and qd_d = qd: both brackets of Eq. 15 are 0 on every joint
    np.testing.assert_array_equal(tau, np.zeros(5))


# -- reference footholds ------------------------------------------------------------------------
OMEGA = 2.0
# with omega t = ln 2 the SSP flow has cosh = (2 + 1/2)/2 = 1.25, sinh = (2 - 1/2)/2 = 0.75,
# and the DCM x + xd/omega grows by e^{omega t} = 2 exactly
T_DOUBLE = math.log(2.0) / OMEGA


def test_sagittal_step_at_the_end_of_ssp_is_dcm_minus_the_scaled_hwr_dcm():
    step = sagittal_step(0.02, 0.3, 0.0, 4.0, 0.0, 0.03, max_step=0.5)
    # remaining = 0, t_dsp = 0: l = x + xd/omega - s xi_HWR = 0.02 + 0.3/4 - 0.03
    #                              = 0.02 + 0.075 - 0.03 = 0.065
    assert step == pytest.approx(0.065, abs=1e-12)


def test_sagittal_step_negative_remaining_time_is_treated_as_zero():
    # a late SSP (remaining < 0) must not run the LIP backwards in time: same as remaining 0
    step = sagittal_step(0.02, 0.3, -0.05, 4.0, 0.0, 0.03, max_step=0.5)
    assert step == pytest.approx(0.065, abs=1e-12)  # as above


def test_sagittal_step_predicts_the_ssp_and_the_dsp_drift():
    step = sagittal_step(0.01, 0.1, T_DOUBLE, OMEGA, 0.1, 0.05, max_step=0.5)
    # DCM now 0.01 + 0.1/2 = 0.06, at the end of SSP 2 * 0.06 = 0.12;
    # xd^- = x w sinh + xd cosh = 0.01 * 2 * 0.75 + 0.1 * 1.25 = 0.015 + 0.125 = 0.14;
    # l = xi^- + xd^- T_DSP - s xi_HWR = 0.12 + 0.14 * 0.1 - 0.05 = 0.12 + 0.014 - 0.05 = 0.084
    assert step == pytest.approx(0.084, abs=1e-12)


def test_sagittal_step_saturates_at_plus_and_minus_max_step():
    # unsaturated it would be 0.02 + 3/4 - 0 = 0.77 > 0.4, and -0.02 - 0.75 = -0.77 < -0.4
    assert sagittal_step(0.02, 3.0, 0.0, 4.0, 0.0, 0.0, max_step=0.4) == 0.4
    assert sagittal_step(-0.02, -3.0, 0.0, 4.0, 0.0, 0.0, max_step=0.4) == -0.4
    # just inside the limit it is untouched: 0.1 + 0.8/4 - 0 = 0.3
    assert sagittal_step(0.1, 0.8, 0.0, 4.0, 0.0, 0.0, max_step=0.4) == pytest.approx(0.3)


MIN_W, MAX_W = 0.06, 0.4
# P2 orbit with T_SSP = ln 2 / omega * 2 (omega T/2 = ln 2) and T_DSP = 0, by hand:
#   sigma2 = omega tanh(ln 2) = 2 * (2 - 1/2)/(2 + 1/2) = 2 * 0.6 = 1.2
#   y* = -width / (2 + 0 * sigma2) = -width/2, yd* = sigma2 y*  (left stance)
#   deadbeat K = [1, T_DSP + coth(omega T)/omega], omega T = 2 ln 2:
#   coth = (4 + 1/4)/(4 - 1/4) = 17/15  ->  k2 = 17/30
T_SSP_P2 = 2.0 * math.log(2.0) / OMEGA


def _lateral(
    y: float,
    yd: float,
    stance: int,
    width: float,
    gain: float,
    remaining: float = 0.0,
) -> float:
    return lateral_step(y, yd, remaining, stance, OMEGA, T_SSP_P2, 0.0, width, gain, MIN_W, MAX_W)


def test_lateral_step_without_correction_is_the_width_to_the_swing_side():
    # gain 0 (the paper's rule): -width from a left stance foot, +width from a right one
    assert _lateral(0.0, 0.0, LEFT, 0.1, 0.0) == pytest.approx(-0.1, abs=1e-12)
    assert _lateral(0.0, 0.0, RIGHT, 0.1, 0.0) == pytest.approx(0.1, abs=1e-12)


def test_lateral_step_clamps_the_width_to_min_and_max():
    # 0.02 < min 0.06 -> 0.06; 0.6 > max 0.4 -> 0.4; the sign of the width is ignored
    assert _lateral(0.0, 0.0, LEFT, 0.02, 0.0) == pytest.approx(-0.06, abs=1e-12)
    assert _lateral(0.0, 0.0, RIGHT, 0.02, 0.0) == pytest.approx(0.06, abs=1e-12)
    assert _lateral(0.0, 0.0, LEFT, 0.6, 0.0) == pytest.approx(-0.4, abs=1e-12)
    assert _lateral(0.0, 0.0, RIGHT, 0.6, 0.0) == pytest.approx(0.4, abs=1e-12)
    assert _lateral(0.0, 0.0, LEFT, -0.1, 0.0) == pytest.approx(-0.1, abs=1e-12)


def test_lateral_step_on_the_p2_orbit_has_no_correction():
    # width 0.1: y* = -0.05, yd* = 1.2 * -0.05 = -0.06 (left stance); on the orbit the
    # deadbeat term is 0, so even with gain 1 the step is the width: -0.1; right: mirror
    assert _lateral(-0.05, -0.06, LEFT, 0.1, 1.0) == pytest.approx(-0.1, abs=1e-12)
    assert _lateral(0.05, 0.06, RIGHT, 0.1, 1.0) == pytest.approx(0.1, abs=1e-12)


def test_lateral_step_deadbeat_correction_on_a_velocity_error():
    # left stance, y = y* = -0.05, yd = -0.03 (0.03 slower towards the swing side than
    # yd* = -0.06): u = -0.1 + 1 * 0 + 17/30 * 0.03 = -0.1 + 0.017 = -0.083 (a narrower step,
    # since less lateral momentum has to be caught); right stance: the mirror image
    assert _lateral(-0.05, -0.03, LEFT, 0.1, 1.0) == pytest.approx(-0.083, abs=1e-12)
    assert _lateral(0.05, 0.03, RIGHT, 0.1, 1.0) == pytest.approx(0.083, abs=1e-12)


def test_lateral_step_deadbeat_correction_on_a_position_error_after_the_ssp_flow():
    # the state is flowed over the remaining SSP first: from (y, yd) = (-0.02, -0.02) over
    # omega t = ln 2: y^- = -0.02 * 1.25 + -0.02 * 0.75 / 2 = -0.025 - 0.0075 = -0.0325,
    # yd^- = -0.02 * 2 * 0.75 + -0.02 * 1.25 = -0.03 - 0.025 = -0.055
    # errors to (y*, yd*) = (-0.05, -0.06): 0.0175 and 0.005
    # u = -0.1 + 0.0175 + 17/30 * 0.005 = -0.0825 + 0.0028333... = -0.0796666...
    u = _lateral(-0.02, -0.02, LEFT, 0.1, 1.0, remaining=T_DOUBLE)
    assert u == pytest.approx(-0.1 + 0.0175 + 17.0 / 30.0 * 0.005, abs=1e-12)


def test_lateral_step_never_crosses_nor_splits_the_feet():
    # a huge push towards the stance side would ask for a step across the stance foot; a
    # huge push towards the swing side for a split: both are held at the limits
    # left stance: yd = +5 (towards +y, the left foot's side) -> clipped at -min_width
    assert _lateral(0.0, 5.0, LEFT, 0.1, 1.0) == pytest.approx(-MIN_W, abs=1e-12)
    # left stance: yd = -5 (towards -y) -> clipped at -max_width; right: the mirror
    assert _lateral(0.0, -5.0, LEFT, 0.1, 1.0) == pytest.approx(-MAX_W, abs=1e-12)
    assert _lateral(0.0, -5.0, RIGHT, 0.1, 1.0) == pytest.approx(MIN_W, abs=1e-12)
    assert _lateral(0.0, 5.0, RIGHT, 0.1, 1.0) == pytest.approx(MAX_W, abs=1e-12)


@pytest.mark.parametrize("stance", [LEFT, RIGHT])
def test_lateral_step_stays_on_the_swing_side_over_a_grid_of_states(stance: int):
    # the bound is structural, so it must hold for every state, gain and width, not only
    # at the extremes above: from LEFT u in [-max, -min], from RIGHT u in [min, max]
    lo, hi = (-MAX_W, -MIN_W) if stance == LEFT else (MIN_W, MAX_W)
    for y in np.linspace(-0.3, 0.3, 7):
        for yd in np.linspace(-2.0, 2.0, 9):
            for width in (0.0, 0.03, 0.1, 0.3, 1.0):
                for gain in (0.0, 0.5, 1.0, 2.0):
                    u = _lateral(float(y), float(yd), stance, width, gain, remaining=0.1)
                    assert lo <= u <= hi, (y, yd, width, gain, u)


def test_dsp_speed_ratio_is_the_median_of_the_last_window_within_its_bounds() -> None:
    from services.reference.foothold import DspSpeedRatio
    from services.reference.phase import D2S, NONE, S2D

    est = DspSpeedRatio(window=3, bounds=(0.5, 1.2), min_speed=0.03, max_dsp_s=0.2)
    t = 0.0
    for start, end in ((0.2, 0.16), (-0.1, -0.07), (0.15, 0.03)):  # 0.8, 0.7, 0.2 -> 0.5
        assert est.value == 1.0  # Eq. 3b until the window is full
        est.observe(S2D, start, t)
        est.observe(NONE, 0.5 * (start + end), t + 0.05)  # ticks inside the DSP: nothing
        est.observe(D2S, end, t + 0.1)
        t += 0.4
    assert est.value == pytest.approx(0.7)
    est.observe(S2D, 0.01, t)  # too slow to measure: this DSP is not counted
    est.observe(D2S, 0.5, t + 0.1)
    est.observe(S2D, 0.2, t + 1.0)  # held 0.3 s (the pilot lingers): not counted
    est.observe(D2S, 0.02, t + 1.3)
    est.observe(D2S, 0.1, t + 2.0)  # a lift-off without its touchdown: nothing
    assert est.value == pytest.approx(0.7)
    assert list(est.ratios) == pytest.approx([0.8, 0.7, 0.5])


def test_lateral_step_with_a_braking_dsp_model_steps_narrower_on_the_same_state() -> None:
    # the robot's state on the constant-velocity P2 orbit of 0.16 m: with the model of a
    # DSP that brakes to 0.73, the step is narrower than the H-LIP's (which widens it)
    from common import lip

    w = math.sqrt(9.81 / 0.58)
    y, yd = lip.p2_orbit(w, 0.205, 0.165, 0.16, LEFT)
    args = (y, yd, 0.0, LEFT, w, 0.205, 0.165, 0.10, 1.0, 0.06, 0.40)
    assert lateral_step(*args, 0.73) > lateral_step(*args)  # both negative: narrower
