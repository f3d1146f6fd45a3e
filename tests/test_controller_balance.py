"""The wrench projection of ``torso.law = "cop_limited"`` (services/controller/balance.py)
against hand-derived values, and its place in the controller core."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.config import load
from common.messages import ControllerStatus
from services.controller.balance import CopLimiter, clamp_cop
from services.controller.config import ControllerConfig
from services.controller.core import QP_SOLVED, ControllerCore
from services.sim.config import SimConfig
from services.sim.core import SimCore

COM = (0.0, 0.0, 0.5)  # h = 0.5 m above the ground plane z = 0
FZ = 150.0
WEIGHT = 150.0


def _foot(x_heel: float, x_toe: float, y: float):
    return ((x_heel, y, 0.0), (x_toe, y, 0.0))


def _lim(**kw) -> CopLimiter:
    kw.setdefault("margin_toe", 0.0)
    kw.setdefault("margin_heel", 0.0)
    return CopLimiter(**kw)


def _cop_of(w, com=COM):
    """The CoP a wrench about the CoM needs (module docstring), ground z = 0."""
    h = com[2]
    return com[0] - (w[4] + h * w[0]) / w[2], com[1] + (w[3] - h * w[1]) / w[2]


def test_feasible_wrench_passes_unchanged():
    feet = [_foot(-0.05, 0.10, 0.1), _foot(-0.05, 0.10, -0.1)]
    w = [10.0, -5.0, FZ, 1.0, -2.0, 0.3]
    # CoP: x = -(-2 + 0.5 * 10) / 150 = -0.02, y = (1 + 0.5 * 5) / 150 = 0.0233: inside
    r = _lim().limit(w, COM, feet, 0.0, WEIGHT, one_foot=False)
    assert r.wrench == pytest.approx(w)
    assert not r.saturated and r.clamp == 0.0
    assert r.cop_desired == pytest.approx((-0.02, 3.5 / 150))
    assert r.cop == pytest.approx(r.cop_desired)


def test_one_foot_lateral_cop_is_the_foot_line_and_the_share_picks_force_or_moment():
    feet = [_foot(-0.05, 0.10, 0.1)]
    w = [0.0, 0.0, FZ, 0.0, 0.0, 0.0]  # needs the CoP under the CoM, 0.1 m off the foot line
    # b = 1 (the moment is kept): e_y = (0 - 0) - 0.1 * 150 = -15, F_y = e_y / h = -30 N,
    # the LIP force m g (c - p) / h = 150 * (-0.1) / 0.5
    r = _lim(frontal_force_share_ssp=1.0).limit(w, COM, feet, 0.0, WEIGHT, one_foot=True)
    assert r.saturated and r.clamp == pytest.approx(0.1)
    assert r.cop == pytest.approx((0.0, 0.1))
    assert r.wrench == pytest.approx([0.0, -30.0, FZ, 0.0, 0.0, 0.0])
    # b = 0 (the force is kept): M_x = -(1 - 0) e_y = +15 N m = (p_y - c_y) F_z
    r = _lim(frontal_force_share_ssp=0.0).limit(w, COM, feet, 0.0, WEIGHT, one_foot=True)
    assert r.wrench == pytest.approx([0.0, 0.0, FZ, 15.0, 0.0, 0.0])
    # b = 0.25: F_y = 0.25 * -15 / 0.5 = -7.5 N, M_x = 0.75 * 15 = 11.25 N m
    r = _lim(frontal_force_share_ssp=0.25).limit(w, COM, feet, 0.0, WEIGHT, one_foot=True)
    assert r.wrench == pytest.approx([0.0, -7.5, FZ, 11.25, 0.0, 0.0])
    for share in (0.0, 0.25, 1.0):  # whatever the split, the output's CoP is on the foot
        r = _lim(frontal_force_share_ssp=share).limit(w, COM, feet, 0.0, WEIGHT, True)
        assert _cop_of(r.wrench) == pytest.approx((0.0, 0.1))


def test_sagittal_toe_clamp_with_margin_and_split():
    feet = [_foot(-0.05, 0.10, 0.0)]
    w = [-40.0, 0.0, FZ, 0.0, 0.0, 0.0]
    # needs p_x = -(0 + 0.5 * -40) / 150 = 0.1333, beyond the toe; margin 0.01 -> 0.09.
    # e_x = (h F_x + M_y) + p_x F_z = -20 + 13.5 = -6.5; a = 0.5:
    # F_x = -40 - 0.5 * (-6.5) / 0.5 = -33.5, M_y = 0 - 0.5 * (-6.5) = 3.25
    lim = _lim(margin_toe=0.01, sagittal_force_share=0.5)
    r = lim.limit(w, COM, feet, 0.0, WEIGHT, one_foot=True)
    assert r.cop_desired == pytest.approx((0.4 / 3, 0.0))
    assert r.cop == pytest.approx((0.09, 0.0))
    assert r.wrench == pytest.approx([-33.5, 0.0, FZ, 0.0, 3.25, 0.0])
    assert _cop_of(r.wrench) == pytest.approx((0.09, 0.0))


def test_clamp_cop_nearest_point_and_lateral_weight():
    square = [((-0.05, 0.1), (0.1, 0.1)), ((-0.05, -0.1), (0.1, -0.1))]
    assert clamp_cop(0.0, 0.05, square) == (0.0, 0.05)  # inside
    assert clamp_cop(0.2, 0.05, square) == pytest.approx((0.1, 0.05))
    assert clamp_cop(0.2, 0.3, square) == pytest.approx((0.1, 0.1))  # a corner
    # staggered feet: left (front) x in [0.15, 0.3] at y = 0.1, right x in [-0.1, 0.05] at -0.1;
    # (0.3, 0) lies ahead of the edge from the right toe (0.05, -0.1) to the left toe
    # (0.3, 0.1): nearest point t = (0.25 * 0.25 + 0.1 * 0.2) / (0.25^2 + 0.2^2) = 0.80488
    stag = [((0.15, 0.1), (0.3, 0.1)), ((-0.1, -0.1), (0.05, -0.1))]
    t = (0.25 * 0.25 + 0.1 * 0.2) / (0.25**2 + 0.2**2)
    assert clamp_cop(0.3, 0.0, stag) == pytest.approx((0.05 + 0.25 * t, -0.1 + 0.2 * t))
    # a heavy lateral weight keeps y (the roll moment): the edge at y = 0, t = 0.5
    x, y = clamp_cop(0.3, 0.0, stag, lateral_weight=1e6)
    assert (x, y) == pytest.approx((0.175, 0.0), abs=1e-4)


def test_friction_limit_keeps_the_cop():
    feet = [_foot(-0.05, 0.10, 0.1), _foot(-0.05, 0.10, -0.1)]
    w = [200.0, 0.0, FZ, 0.0, -100.0, 0.0]  # CoP x = -(-100 + 100) / 150 = 0: inside
    r = _lim(mu=0.7).limit(w, COM, feet, 0.0, WEIGHT, one_foot=False)
    assert r.saturated
    assert math.hypot(r.wrench[0], r.wrench[1]) == pytest.approx(0.7 * FZ)
    assert r.wrench[0] == pytest.approx(105.0)
    assert _cop_of(r.wrench) == pytest.approx((0.0, 0.0), abs=1e-12)  # M_y = -52.5


def test_heading_frame_rotation():
    """The one-foot lateral case turned by 90 degrees gives the turned answer."""
    yaw = math.pi / 2
    # the foot along world +y (heading), at world x = -0.1 (its 'left' in the heading frame)
    feet = [((-0.1, -0.05, 0.0), (-0.1, 0.10, 0.0))]
    w = [0.0, 0.0, FZ, 0.0, 0.0, 0.0]
    r = _lim(frontal_force_share_ssp=1.0).limit(w, COM, feet, yaw, WEIGHT, one_foot=True)
    assert r.cop == pytest.approx((-0.1, 0.0), abs=1e-12)
    assert r.wrench == pytest.approx([30.0, 0.0, FZ, 0.0, 0.0, 0.0], abs=1e-9)  # toward +x


def test_low_normal_force_is_not_projected():
    feet = [_foot(-0.05, 0.10, 0.1)]
    w = [50.0, 0.0, 10.0, 0.0, 0.0, 0.0]
    r = _lim().limit(w, COM, feet, 0.0, WEIGHT, one_foot=True)
    assert r.wrench == w and not r.saturated


def test_core_reports_cop_and_keeps_standing_with_the_cop_limited_law():
    cfg = load(ControllerConfig, overrides=['torso.law="cop_limited"'], env={})
    sim = SimCore(load(SimConfig, env={}))
    ctl = ControllerCore(cfg)
    for k in range(300):
        cmd, status, _ = ctl.step(sim.state(), None, k)
        assert status.qp_status == QP_SOLVED
        sim.step(cmd)
    st = sim.state()
    assert not st.fallen and np.linalg.norm(st.com_vel) < 0.02
    feet = st.foot_pos
    # standing: the CoP under the CoM, between the feet, nothing clamped
    assert not status.balance_saturated
    assert min(feet[:, 1]) < status.cop[1] < max(feet[:, 1])
    np.testing.assert_allclose(status.cop, status.cop_desired)
    back = ControllerStatus.from_bytes(status.to_bytes())
    np.testing.assert_array_equal(back.cop, status.cop)
    assert back.balance_saturated == status.balance_saturated


def test_paper_pd_law_sends_the_pd_wrench_unchanged():
    cfg = load(ControllerConfig, overrides=['torso.law="paper_pd"'], env={})
    assert ControllerCore(cfg).balance is None


# -- recovery step --------------------------------------------------------------------------
def test_recovery_step_moves_the_foothold_to_capture_the_predicted_dcm():
    from common.messages import LEFT, RIGHT
    from services.controller.state_machine import StepInfo

    cfg = load(ControllerConfig, overrides=["swing.recovery=true"], env={})
    sim = SimCore(load(SimConfig, env={}))
    ctl = ControllerCore(cfg)
    st0 = sim.state()
    ctl.kin.update(st0.qpos, st0.qvel, with_bias=True)
    pts = ctl.kin.point_pos
    ax, ay = (0.5 * (pts[0, :2] + pts[1, :2])).tolist()  # left (stance) foot's segment middle
    w = ctl.omega
    step = StepInfo(swing=RIGHT, stance=LEFT, t_start=1.0, step_index=3, s=0.5, s_rate=4.0)
    e = math.exp(w * 0.125)  # (1 - s) / s_rate = 0.125 s to touchdown
    # DCM now 0.2 ahead and 0.2 to the right of the stance foot; at touchdown (0.2 e, -0.2 e)
    px, py, vx, vy = ax, ay, 0.2 * w, -0.2 * w
    tx, ty = ax + 0.05, ay - 0.25  # the Reference's foothold
    fh, pts = ctl.foothold, ctl.kin.point_pos
    nx, ny = fh.recovery(step, pts, tx, ty, px, py, vx, vy, 1.0, 0.0, ctl.info)
    # sagittal: 0.2 e - 0.05 beyond the foothold, kept to 0.15; lateral: the DCM 0.2 e - 0.25
    # beyond the new (right) foot, kept to 0.02 outward
    assert nx - tx == pytest.approx(0.2 * e - 0.05 - 0.15)
    assert ny - ty == pytest.approx(-(0.2 * e - 0.25 - 0.02))
    assert ctl.info.foothold_shift == pytest.approx((nx - tx, ny - ty))
    assert [p["what"] for _, p in fh.events] == ["recovery_step"]
    # past recovery_freeze_s the shift is held whatever the state does
    step.s = 0.9
    assert fh.recovery(step, pts, tx, ty, px, py, 0.0, 0.0, 1.0, 0.0, ctl.info) == (nx, ny)
    assert len(fh.events) == 1  # reported once per step
    # a DCM the foothold captures: no shift
    step2 = StepInfo(swing=RIGHT, stance=LEFT, t_start=2.0, step_index=4, s=0.5, s_rate=4.0)
    assert fh.recovery(step2, pts, tx, ty, px, py, 0.0, -0.1 * w, 1.0, 0.0, ctl.info) == (tx, ty)


def test_swing_target_lands_at_s_1_with_the_touchdown_speed():
    from services.controller.swing import swing_target

    p_i, p_f = np.array([0.0, -0.1, 0.01]), np.array([0.2, -0.12, 0.01])
    pos, vel = swing_target(1.0, p_i, p_f, 0.05, 4.0, 0.0, td_speed=0.3)
    assert pos[2] == pytest.approx(0.01) and vel[2] == pytest.approx(-0.3)
    pos, vel = swing_target(0.0, p_i, p_f, 0.05, 4.0, 0.0, td_speed=0.3)
    assert pos[2] == pytest.approx(0.01) and vel[2] == pytest.approx(0.0)
    for s in (0.2, 0.7, 0.95):  # vel = dz/ds * s_rate
        h = 1e-6
        zp = swing_target(s + h, p_i, p_f, 0.05, 4.0, 0.0, 0.3)[0][2]
        zm = swing_target(s - h, p_i, p_f, 0.05, 4.0, 0.0, 0.3)[0][2]
        v = swing_target(s, p_i, p_f, 0.05, 4.0, 0.0, 0.3)[1][2]
        assert v == pytest.approx(4.0 * (zp - zm) / (2 * h), abs=1e-6)
