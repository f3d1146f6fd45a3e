"""Unit tests of the controller's parts: swing trajectories, blend, IK, state machine, core."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from common.config import load
from common.messages import LEFT, RIGHT, ControlMode, Phase, Reference, RobotState
from common.robot import load_robot, torque_speed_limit
from services.controller import core as core_module
from services.controller.blend import sigmoid_blend
from services.controller.config import ControllerConfig
from services.controller.core import QP_REUSED, QP_SOLVED, ControllerCore
from services.controller.leg_ik import LegIK
from services.controller.state_machine import STANCE, SWING, WalkingStateMachine
from services.controller.swing import swing_target, swing_xy, swing_z
from services.sim.config import SimConfig
from services.sim.core import SimCore


# -- Eq. 13 / 14 --------------------------------------------------------------------------
def test_swing_xy_endpoints_and_derivative():
    p_i, p_f = np.array([0.1, -0.2]), np.array([0.4, 0.1])
    np.testing.assert_allclose(swing_xy(0.0, p_i, p_f)[0], p_i)
    np.testing.assert_allclose(swing_xy(1.0, p_i, p_f)[0], p_f)
    np.testing.assert_allclose(swing_xy(0.5, p_i, p_f)[0], 0.5 * (p_i + p_f))
    for s in (0.1, 0.37, 0.8):
        h = 1e-6
        num = (swing_xy(s + h, p_i, p_f)[0] - swing_xy(s - h, p_i, p_f)[0]) / (2 * h)
        np.testing.assert_allclose(swing_xy(s, p_i, p_f)[1], num, atol=1e-6)
    np.testing.assert_allclose(swing_xy(0.0, p_i, p_f)[1], 0.0, atol=1e-12)  # starts at rest


def test_swing_z_clearance_and_return():
    z_i, z_cl = 0.002, 0.06
    assert swing_z(0.0, z_i, z_cl)[0] == pytest.approx(z_i)
    assert swing_z(0.5, z_i, z_cl)[0] == pytest.approx(z_i + z_cl)
    assert swing_z(1.0, z_i, z_cl)[0] == pytest.approx(z_i)
    for s in (0.2, 0.6, 0.9):
        h = 1e-6
        num = (swing_z(s + h, z_i, z_cl)[0] - swing_z(s - h, z_i, z_cl)[0]) / (2 * h)
        assert swing_z(s, z_i, z_cl)[1] == pytest.approx(num, abs=1e-6)


def test_swing_target_velocity_scales_with_s_rate_and_descends():
    p_i, p_f = np.array([0.0, -0.1, 0.0]), np.array([0.2, -0.12, 0.0])
    pos, vel = swing_target(1.0, p_i, p_f, 0.05, 4.0, descent=0.01)
    np.testing.assert_allclose(pos, [0.2, -0.12, -0.01], atol=1e-12)
    np.testing.assert_allclose(vel, 0.0, atol=1e-12)  # lands at rest
    _, v1 = swing_target(0.3, p_i, p_f, 0.05, 1.0)
    _, v4 = swing_target(0.3, p_i, p_f, 0.05, 4.0)
    np.testing.assert_allclose(v4, 4.0 * v1)


def test_sigmoid_blend_is_monotone_from_0_to_1():
    ts = np.linspace(-0.01, 0.08, 200)
    b = np.array([sigmoid_blend(t, 0.06, 0.015) for t in ts])
    assert b[0] == 0.0 and b[-1] == 1.0
    assert np.all(np.diff(b) >= 0.0)
    assert sigmoid_blend(0.03, 0.06, 0.015) == pytest.approx(0.5)


# -- inverse kinematics ------------------------------------------------------------------------
def test_leg_ik_reaches_targets_on_the_mujoco_model():
    robot = load_robot()
    m = robot.model
    d = robot.new_data()
    ik = LegIK(m, np.asarray(robot.joint_range[:5]))
    rng = np.random.default_rng(2)
    errs = []
    n_inside = 0
    for _ in range(40):
        d.qpos[:] = robot.stand_qpos
        quat = np.array([1.0, *rng.normal(0.0, 0.03, 3)])
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        mujoco.mj_kinematics(m, d)
        R = d.xmat[robot.torso_body_id].reshape(3, 3).copy()
        tp = d.xpos[robot.torso_body_id].copy()
        yaw = math.atan2(R[1, 0], R[0, 0])
        for side in (LEFT, RIGHT):
            sid = int(robot.foot_site_ids[side])
            target = d.site_xpos[sid] + np.array(
                [rng.uniform(-0.1, 0.1), rng.uniform(-0.04, 0.04), rng.uniform(0.0, 0.04)]
            )
            q = ik.solve(side, target, tp, R, yaw)
            d.qpos[robot.qpos_idx[5 * side : 5 * side + 5]] = q
            mujoco.mj_kinematics(m, d)
            errs.append(np.linalg.norm(d.site_xpos[sid] - target))
            lo, hi = robot.joint_range[:5, 0], robot.joint_range[:5, 1]
            if np.all((q > lo + 1e-9) & (q < hi - 1e-9)):  # inside the joint ranges
                foot_x = d.site_xmat[sid].reshape(3, 3)[:, 0]
                assert abs(foot_x[2]) < 1e-6  # sole level (zero world pitch)
                n_inside += 1
            d.qpos[:] = robot.stand_qpos
            d.qpos[3:7] = quat / np.linalg.norm(quat)
    errs = np.array(errs)
    assert n_inside > 30
    assert np.median(errs) < 1e-3, f"IK median position error {np.median(errs) * 1e3:.2f} mm"


# -- state machine -----------------------------------------------------------------------------
def _ref(phase, stance=LEFT, s=0.0, step=1):
    return Reference(phase=phase, stance=stance, s=s, step_index=step)


def test_state_machine_step_cycle_with_early_and_late_touchdown():
    sm = WalkingStateMachine(touchdown_force=15.0, early_touchdown_s=0.5, late_timeout=0.1)
    feet = np.zeros((2, 3))
    none = np.zeros(2)
    sm.update(0.0, None, none, feet)
    assert sm.state == "stand"
    sm.update(0.001, _ref(Phase.SSP, LEFT, 0.0, 1), none, feet)
    assert sm.state == "ssp" and sm.leg_mode == [STANCE, SWING]
    assert sm.events[0][0] == "step_start"
    # contact before s = 0.5 is ignored (a scuff at liftoff)
    sm.update(0.05, _ref(Phase.SSP, LEFT, 0.2, 1), np.array([150.0, 30.0]), feet)
    assert sm.state == "ssp"
    # early touchdown: contact while the reference still says SSP
    sm.update(0.2, _ref(Phase.SSP, LEFT, 0.8, 1), np.array([150.0, 30.0]), feet)
    assert sm.state == "dsp" and sm.leg_mode == [STANCE, STANCE]
    assert sm.events[-1] == ("touchdown", {"side": RIGHT, "timing": "early"})
    # the same step is not restarted while the reference finishes it
    sm.update(0.21, _ref(Phase.SSP, LEFT, 0.85, 1), np.array([100.0, 60.0]), feet)
    assert sm.state == "dsp"
    sm.update(0.26, _ref(Phase.DSP, LEFT, 0.1, 1), np.array([80.0, 80.0]), feet)
    # next step, right stance; the reference ends it but no contact yet: late touchdown
    sm.update(0.33, _ref(Phase.SSP, RIGHT, 0.0, 2), np.array([80.0, 80.0]), feet)
    assert sm.leg_mode == [SWING, STANCE]
    sm.update(0.58, _ref(Phase.DSP, RIGHT, 0.0, 2), np.array([0.0, 150.0]), feet)
    assert sm.state == "ssp" and sm.step.late_since == pytest.approx(0.58)
    sm.update(0.62, _ref(Phase.DSP, RIGHT, 0.5, 2), np.array([40.0, 110.0]), feet)
    assert sm.state == "dsp" and sm.events[-1][1]["timing"] == "late"
    # a reference that never sees contact: the step still ends after late_timeout
    sm.update(0.7, _ref(Phase.SSP, LEFT, 0.0, 3), none + 150.0, feet)
    sm.update(0.95, _ref(Phase.DSP, LEFT, 0.0, 3), np.array([150.0, 0.0]), feet)
    sm.update(1.06, _ref(Phase.DSP, LEFT, 0.4, 3), np.array([150.0, 0.0]), feet)
    assert sm.state == "dsp" and sm.events[-1][1]["timing"] == "timeout"


# -- the core: safety paths --------------------------------------------------------------------
def _sim_and_core(*overrides: str):
    cfg = load(ControllerConfig, overrides=list(overrides), env={})
    return SimCore(load(SimConfig, env={})), ControllerCore(cfg)


def test_non_finite_state_gives_damping_command_never_nan():
    sim, ctl = _sim_and_core()
    st = sim.state()
    qpos = st.qpos.copy()
    qpos[9] = np.nan
    bad = RobotState(qpos=np.zeros(17), tick=0).__class__.__new__(RobotState)
    for name in (
        "qpos",
        "qvel",
        "motor_torque",
        "contact_force",
        "com_pos",
        "com_vel",
        "foot_pos",
        "foot_quat",
    ):
        object.__setattr__(bad, name, getattr(st, name))
    object.__setattr__(bad, "qpos", qpos)
    for attr in ("seq", "tick", "t", "fallen"):
        object.__setattr__(bad, attr, getattr(st, attr))
    cmd, status, events = ctl.step(bad, None, 0)
    assert cmd.mode == ControlMode.DAMPING
    assert np.isfinite(cmd.torque).all()
    assert any(k == "fault" for k, _ in events)
    # the next good state is controlled normally again
    cmd, status, _ = ctl.step(st, None, 1)
    assert cmd.mode == ControlMode.TORQUE and status.qp_status == QP_SOLVED


def test_non_finite_reference_is_dropped_with_a_fault_event():
    sim, ctl = _sim_and_core()
    st = sim.state()
    ctl.step(st, None, 0)
    good = Reference(com_pos=np.array([0.0, 0.0, 0.6]), z_cl=0.05)
    _, _, events = ctl.step(st, good, 1)
    assert not any(kind == "fault" for kind, _ in events)
    fields = ("com_pos", "com_vel", "force_ff", "torso_rpy", "foothold", "s", "t_ssp", "z_cl")
    for k, name in enumerate(fields, start=2):
        value = getattr(good, name)
        bad = np.full_like(value, np.nan) if isinstance(value, np.ndarray) else math.inf
        cmd, _, events = ctl.step(st, good.replace(**{name: bad}), k)
        assert ("fault", {"reason": "non-finite reference"}) in events, name
        assert cmd.mode == ControlMode.TORQUE and np.isfinite(cmd.torque).all()
    # values whose sum overflows are still finite, field by field
    huge = good.replace(com_vel=np.array([1e308, 1e308, 0.0]), foothold=np.array([1e308, 0.0]))
    assert core_module._ref_finite(huge)
    assert not core_module._ref_finite(huge.replace(s=math.nan))


def test_qp_failure_reuses_last_solution_10_ticks_then_faults():
    sim, ctl = _sim_and_core()
    st = sim.state()
    cmd, status, _ = ctl.step(st, None, 0)
    assert status.qp_status == QP_SOLVED
    assert type(ctl.qp).__name__ == "NativeForceQP"
    ctl.qp.settings.max_iter = 1
    ctl.qp._solver = type(ctl.qp._solver)(*_rebuild_args(ctl.qp))
    statuses = []
    faults = []
    for k in range(1, 13):
        cmd, status, events = ctl.step(st, None, k)
        statuses.append((status.qp_status, cmd.mode))
        faults += [k for kind, _ in events if kind == "fault"]
    assert faults == [11]  # one fault event, on the 11th failed tick
    assert all(s == (QP_REUSED, ControlMode.TORQUE) for s in statuses[:10])
    assert statuses[10][1] == ControlMode.DAMPING and ctl.faulted
    assert statuses[11][1] == ControlMode.DAMPING


def _rebuild_args(qp):
    """Arguments that rebuild the native solver with its (changed) settings."""
    import clarabel
    import scipy.sparse as sp

    from services.controller.force_distribution_qp import N_VARS

    P = sp.csc_matrix((np.ones(len(qp._P_rows)), (qp._P_rows, qp._P_cols)), shape=(N_VARS, N_VARS))
    A = sp.csc_matrix((qp._A_data.copy(), (qp._A_rows, qp._A_cols)), shape=(qp.n_rows, N_VARS))
    return (
        P,
        np.zeros(N_VARS),
        A,
        np.zeros(qp.n_rows),
        [clarabel.NonnegativeConeT(qp.n_rows)],
        qp.settings,
    )


def test_commands_respect_torque_speed_limits_at_high_joint_speed():
    sim, ctl = _sim_and_core()
    st = sim.state()
    robot = load_robot()
    qvel = st.qvel.copy()
    qvel[robot.dof_idx] = np.linspace(-30.0, 30.0, 10)  # fast joints: low torque headroom
    fast = RobotState(
        qpos=st.qpos,
        qvel=qvel,
        contact_force=st.contact_force,
        com_pos=st.com_pos,
        com_vel=st.com_vel,
        foot_pos=st.foot_pos,
    )
    cmd, _, _ = ctl.step(fast, None, 0)
    lim = torque_speed_limit(robot.motor_velocity(qvel[robot.dof_idx]))
    assert np.all(np.abs(cmd.torque) <= lim + 1e-12)


def test_standing_command_holds_the_robot_in_the_sim():
    sim, ctl = _sim_and_core()
    for k in range(500):
        cmd, status, _ = ctl.step(sim.state(), None, k)
        assert status.qp_status == QP_SOLVED
        sim.step(cmd)
    st = sim.state()
    assert not st.fallen
    assert abs(st.com_pos[2] - 0.58) < 0.01
    assert np.linalg.norm(st.com_vel) < 0.02


def test_cvxpy_path_is_selectable_and_controls_the_robot():
    sim, ctl = _sim_and_core("qp.solver=cvxpy")
    for k in range(100):
        cmd, status, _ = ctl.step(sim.state(), None, k)
        assert status.qp_status == QP_SOLVED
        sim.step(cmd)
    assert not sim.state().fallen


def test_config_loads_overrides_and_rejects_bad_values():
    from common.config import ConfigError

    cfg = load(ControllerConfig, overrides=["qp.solver=cvxpy", "qp.w_du=2.5"], env={})
    assert cfg.qp.solver == "cvxpy" and cfg.qp.w_du == 2.5
    with pytest.raises(ConfigError, match=r"qp\.solver"):
        load(ControllerConfig, overrides=["qp.solver=osqp"], env={})
    with pytest.raises(ConfigError, match="unknown config key"):
        load(ControllerConfig, overrides=["qp.w_wrenchh=1"], env={})


def test_non_finite_reference_is_ignored_and_never_reaches_the_motors():
    sim, ctl = _sim_and_core()
    st = sim.state()
    bad = Reference(phase=Phase.SSP, stance=LEFT, s=0.3, step_index=1)
    object.__setattr__(bad, "foothold", np.array([np.nan, 0.1]))  # as if decoded unchecked
    cmd, status, events = ctl.step(st, bad, 0)
    assert np.isfinite(cmd.torque).all()
    assert cmd.mode == ControlMode.TORQUE and status.state == "stand"  # stands instead
    assert any(k == "fault" and "reference" in p["reason"] for k, p in events)


def test_step_without_status_gives_the_same_command():
    """``with_status=False`` (the node when nobody reads ControllerStatus) changes nothing else."""
    cfg = load(ControllerConfig, env={})
    sim = SimCore(load(SimConfig, env={}))
    a, b = ControllerCore(cfg), ControllerCore(cfg)
    for k in range(300):
        st = sim.state()
        cmd_a, status_a, _ = a.step(st, None, k)
        cmd_b, status_b, _ = b.step(st, None, k, with_status=False)
        assert status_a is not None and status_b is None
        assert np.array_equal(cmd_a.torque, cmd_b.torque)
        sim.step(cmd_a)


def test_a_late_reference_carries_the_swing_on_at_its_rate():
    """A Reference older than the lockstep delay (a stalled human side): s goes on from
    its stamp at 1 / T_SSP, so the foot lands on time; an on-time one is taken as it is."""
    sm = WalkingStateMachine()
    feet = np.zeros((2, 3))
    ref = Reference(tick=100, t=0.1, phase=Phase.SSP, stance=LEFT, s=0.2, step_index=1,
                    t_ssp=0.25)  # fmt: skip
    sm.update(0.101, ref, (300.0, 0.0), feet)  # on time (lockstep: Reference(k-1))
    assert sm.step is not None and sm.step.s == pytest.approx(0.2)
    sm.update(0.2, ref, (300.0, 0.0), feet)  # the same Reference, 100 ms later
    assert sm.step.s == pytest.approx(0.2 + (0.1 - 0.0015) / 0.25)
    sm.update(0.5, ref, (300.0, 0.0), feet)  # long past its end: the swing is over
    assert sm.step.s == 1.0
