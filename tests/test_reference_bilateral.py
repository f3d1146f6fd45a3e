"""The bilateral law, the scaling and the foothold rule (DESIGN section 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import lip
from common.messages import LEFT, RIGHT, HapticFlags, HumanState, RobotState
from services.reference.bilateral import BilateralLaw, saturate
from services.reference.config import ReferenceConfig
from services.reference.foothold import WalkSpeed, lateral_step, next_dcm_cap, sagittal_step
from services.reference.scaling import Scaling
from tests.conftest import walking_core

G = 9.81
W_H, W_R = lip.lip_omega(G, 1.05), lip.lip_omega(G, 0.58)
LAW = BilateralLaw(76.0, 1.05, W_H, 15.8, 0.58, W_R)
SC = Scaling(1.05, W_H, 0.58, W_R, "dcm")  # the DESIGN 8 law compares these


def test_haptic_force_is_zero_when_synchronised():
    for xd_h in (-0.4, 0.0, 0.1, 0.35):
        xd_r = SC.vel(xd_h)  # the robot at the scaled (normalised) velocity
        assert LAW.haptic_force(xd_r, xd_h) == pytest.approx(0.0, abs=1e-12)


def test_haptic_force_pulls_the_pilot_toward_the_robot():
    # robot ahead (faster than the scaled pilot): the pilot is pushed forward, and back
    assert LAW.haptic_force(SC.vel(0.2) + 0.05, 0.2) > 0
    assert LAW.haptic_force(SC.vel(0.2) - 0.05, 0.2) < 0
    # magnitude: m_H h_H w_H^2 times the normalised velocity error
    dv = 0.05 / (0.58 * W_R)
    assert LAW.haptic_force(SC.vel(0.2) + 0.05, 0.2) == pytest.approx(76 * 9.81 * dv)


def test_robot_force_is_the_scaled_pilot_force_plus_dcm_feedback():
    f_h = 50.0
    assert LAW.robot_force(f_h, 0.1, 0.1, k=1.0) == pytest.approx(f_h * 15.8 / 76.0)
    assert LAW.robot_force(f_h, 0.1, None, k=1.0) == pytest.approx(f_h * 15.8 / 76.0)
    # robot behind the pilot (smaller normalised DCM): pushed forward, K = k m_R g
    extra = LAW.robot_force(0.0, 0.12, 0.10, k=2.0)
    assert extra == pytest.approx(2.0 * 15.8 * 9.81 * 0.02)


big = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)


@given(big, big, big, big)
@settings(max_examples=200, deadline=None)
def test_haptic_and_robot_forces_are_finite_for_any_finite_input(xd_r, xd_h, a, b):
    f = LAW.haptic_force(xd_r, xd_h)
    assert math.isfinite(f)
    clipped, bad = saturate(f, 120.0)
    assert not bad and abs(clipped) <= 120.0
    assert math.isfinite(LAW.robot_force(a, b, a - b, k=1.0))


def test_saturate_turns_non_finite_into_zero():
    assert saturate(float("nan"), 80.0) == (0.0, True)
    assert saturate(float("inf"), 80.0) == (0.0, True)
    assert saturate(-500.0, 80.0) == (-80.0, False)


finite_state = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e3, max_value=1e3)


@given(
    st.lists(finite_state, min_size=6, max_size=6),
    st.lists(finite_state, min_size=6, max_size=6),
    st.integers(0, 600),
)
@settings(max_examples=60, deadline=None)
def test_core_haptic_command_is_finite_and_limited_for_any_finite_input(hv, rv, ticks):
    """Whatever finite HumanState and RobotState arrive, the haptic force is finite."""
    core = walking_core()
    feet = np.array([[0.0, 0.09, 0.0], [0.0, -0.09, 0.0]])
    for k in range(ticks % 7 + 1):
        human = HumanState(
            tick=k,
            com_pos=np.array(hv[:2]),
            com_vel=np.array(hv[2:4]),
            cop=np.array(hv[4:6]),
            foot_pos=feet if k % 2 else feet + np.array([[0, 0, 0.02], [0, 0, 0]]),
        )
        robot = RobotState(
            tick=k,
            com_pos=np.array([rv[0], rv[1], 0.58]),
            com_vel=np.array([rv[2], rv[3], 0.0]),
            foot_pos=np.array([[rv[4], 0.1, 0.0], [rv[5], -0.1, 0.0]]),
        )
        out = core.step(human, robot, k, k * 0.001)
        f = out.haptic.force
        assert np.all(np.isfinite(f))
        assert abs(f[0]) <= 120.0 and abs(f[1]) <= 80.0
        assert np.all(np.isfinite(out.reference.force_ff))
        assert np.all(np.isfinite(out.reference.foothold))


@pytest.mark.parametrize("velocity", ["kinematic", "dcm"])
@pytest.mark.parametrize("compare_to", ["reference", "pilot"])
def test_core_haptic_is_zero_for_a_synchronised_robot_and_flags_stale(velocity, compare_to):
    cfg = ReferenceConfig()
    cfg.scaling.velocity, cfg.bilateral.compare_to = velocity, compare_to
    # the law against the scaled pilot's lateral velocity: in a walking DSP the default
    # frontal reference is the robot's own orbit path (dsp_hold.walking_frontal)
    cfg.dsp_hold.walking_frontal = "pilot"
    core = walking_core(cfg)
    human = HumanState(tick=0, com_vel=np.array([0.0, 0.1]))
    # synchronised: the reference's velocity, or the normalised-velocity match (DESIGN law)
    v_sync = core.scaling.vel(0.1) if compare_to == "reference" else SC.vel(0.1)
    robot = RobotState(tick=0, com_vel=np.array([0.0, v_sync, 0.0]))
    out = core.step(human, robot, 0, 0.0)
    assert out.haptic.force == pytest.approx([0.0, 0.0], abs=1e-12)
    assert out.haptic.flags == 0
    robot = RobotState(tick=0, com_vel=np.array([0.0, v_sync + 0.1, 0.0]))
    assert core.step(human, robot, 1, 0.001).haptic.force[1] > 1.0  # pulled toward the robot
    out = core.step(None, robot, 200, 0.2)  # 200 ms without the pilot
    assert out.haptic.flags & HapticFlags.STALE and np.all(out.haptic.force == 0.0)


def test_sagittal_foothold_makes_the_next_step_dcm_match_the_scaled_hwr():
    x_rel, xd, remaining, t_dsp = 0.01, 0.2, 0.1, 0.1
    target = 0.03  # scaled HWR DCM relative to its next stance foot
    step = sagittal_step(x_rel, xd, remaining, W_R, t_dsp, target, max_step=0.5)
    x_pre, xd_pre = lip.ssp_flow(x_rel, xd, W_R, remaining)
    x_next, xd_next = lip.reset_d2s(*lip.dsp_flow(x_pre, xd_pre, t_dsp), step)
    assert lip.dcm(x_next, xd_next, W_R) == pytest.approx(target, abs=1e-12)
    assert sagittal_step(0.3, 3.0, 0.2, W_R, t_dsp, 0.0, max_step=0.5) == 0.5  # saturated


def test_next_dcm_cap_is_the_robots_own_orbit_when_it_walks_faster():
    t_s, t_d = 0.242, 0.138  # the scenarios' gait as detected
    # by hand: x* = v (T_S + T_D) / (2 + T_D sigma1), its DCM at SSP start x* (sigma1/w - 1)
    sigma1 = W_R / math.tanh(W_R * t_s / 2.0)
    x_star = 0.4 * (t_s + t_d) / (2.0 + t_d * sigma1)
    at_04 = x_star * (sigma1 / W_R - 1.0)
    assert at_04 == pytest.approx(0.055, abs=0.001)  # docs/results.md, "Short steps"
    assert next_dcm_cap(0.03, 0.4, W_R, t_s, t_d) == pytest.approx(at_04)
    assert next_dcm_cap(0.03, 0.1, W_R, t_s, t_d) == 0.03  # slower: the fixed cap
    assert next_dcm_cap(0.03, -0.4, W_R, t_s, t_d) == 0.03  # backward: no forward orbit
    assert next_dcm_cap(0.03, None, W_R, t_s, t_d) == 0.03  # "fixed"


def test_walk_speed_is_a_first_order_lag_of_the_robots_speed():
    w = WalkSpeed(tau=0.4)
    for k in range(401):  # 0.4 s at 1 kHz of 0.3 m/s after standing
        w.observe(0.3, k * 0.001)
    assert w.value == pytest.approx(0.3 * (1.0 - math.exp(-1.0)), rel=2e-3)
    # a speed that swings within a step (the P1 orbit's) averages out
    w = WalkSpeed(tau=0.4)
    for k in range(4000):
        w.observe(0.3 + 0.1 * math.sin(2.0 * math.pi * k * 0.001 / 0.38), k * 0.001)
    assert w.value == pytest.approx(0.3, abs=0.02)
    # after a gap of a time constant or more (a stalled input), the newest speed is it
    w.observe(0.0, 100.0)
    assert w.value == pytest.approx(0.0, abs=1e-9)


def test_lateral_foothold_paper_rule_and_saturation():
    assert ReferenceConfig().foothold.lateral_gain == 1.0  # default: with the correction
    for stance, sign in ((LEFT, -1.0), (RIGHT, 1.0)):
        u = lateral_step(0.0, 0.0, 0.1, stance, W_R, 0.2, 0.1, 0.1, 0.0, 0.06, 0.4)
        assert u == pytest.approx(sign * 0.1)  # gain 0: the (scaled) pilot's width
        # a huge outward error with the correction on still never crosses the feet
        u = lateral_step(0.0, -sign * 5.0, 0.1, stance, W_R, 0.2, 0.1, 0.1, 1.0, 0.06, 0.4)
        assert sign * u >= 0.06 and abs(u) <= 0.4


def test_scaling_modes():
    assert SC.pos(1.05) == pytest.approx(0.58)
    assert SC.vel(1.0) == pytest.approx(0.58 * W_R / (1.05 * W_H))
    kin = Scaling(1.05, W_H, 0.58, W_R, "kinematic")
    assert kin.vel(1.0) == pytest.approx(0.58 / 1.05)
    with pytest.raises(ValueError):
        Scaling(1.05, W_H, 0.58, W_R, "bogus")


def test_foothold_with_robot_state_is_relative_to_its_stance_foot():
    core = walking_core()
    feet = np.array([[0.0, 0.0875, 0.0], [0.0, -0.0875, 0.0]])
    robot = RobotState(
        com_pos=np.array([0.2, 0.0, 0.58]),
        foot_pos=np.array([[0.2, 0.126, 0.0], [0.2, -0.126, 0.0]]),
    )
    out = None
    for k in range(40):  # lift the right foot: SSP on the left
        f = feet.copy()
        f[RIGHT, 2] = 0.001 * k
        out = core.step(HumanState(tick=k, foot_pos=f), robot, k, k * 0.001)
    assert out.reference.stance == LEFT and out.reference.phase == 1
    fh = out.reference.foothold
    assert fh[1] < 0.126 - 0.06  # to the right of the left stance foot
    assert abs(fh[0] - 0.2) < 0.5


def _walk_with_robot_at_reference(cfg: ReferenceConfig, ticks: int = 1200):
    """Walk at ~0.2 m/s with a robot exactly at the previous tick's reference."""
    from tests.test_reference_core import ScriptedPilot

    pilot = ScriptedPilot(x_h=lip.p1_xh_for_speed(0.2, W_H, 0.2015, 0.1235))
    core = walking_core(cfg)
    prev = None
    outs = []
    for k in range(ticks):
        robot = None
        if prev is not None:
            r = prev.reference
            robot = RobotState(
                tick=k - 1,
                com_pos=r.com_pos.copy(),
                com_vel=r.com_vel.copy(),
                foot_pos=np.array([[r.com_pos[0], 0.05, 0], [r.com_pos[0], -0.05, 0]]),
            )
        prev = core.step(pilot.state(k), robot, k, k * 0.001)
        outs.append(prev)
    return outs


def test_compare_to_reference_equals_design_law_under_dcm_scaling():
    cfg_a = ReferenceConfig()
    cfg_a.scaling.velocity, cfg_a.bilateral.compare_to = "dcm", "pilot"
    a = _walk_with_robot_at_reference(cfg_a)
    cfg = ReferenceConfig()
    cfg.scaling.velocity, cfg.bilateral.compare_to = "dcm", "reference"
    b = _walk_with_robot_at_reference(cfg)
    for oa, ob in zip(a, b, strict=True):
        np.testing.assert_allclose(oa.haptic.force, ob.haptic.force, atol=1e-9)
        np.testing.assert_allclose(oa.reference.force_ff, ob.reference.force_ff, atol=1e-9)


def test_kinematic_scaling_drag_and_the_reference_comparison():
    """Under kinematic scaling the DESIGN law drags a perfectly tracking robot's pilot;
    comparing with the reference does not (only the one-tick lag remains)."""
    cfg = ReferenceConfig()
    cfg.scaling.velocity, cfg.bilateral.compare_to = "kinematic", "pilot"
    drag = _walk_with_robot_at_reference(cfg)
    cfg2 = ReferenceConfig()
    cfg2.scaling.velocity = "kinematic"
    cfg2.bilateral.compare_to = "reference"
    clean = _walk_with_robot_at_reference(cfg2)
    rms = lambda outs: float(np.sqrt(np.mean([o.haptic.force[0] ** 2 for o in outs[600:]])))  # noqa: E731
    assert rms(drag) > 5.0  # newtons: the robot walks at s * v, the law wants 0.742 v
    assert rms(clean) < 0.2 * rms(drag)
