"""The simulator core: real MuJoCo, a joint-space PD through the motors as the controller."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.messages import ControlMode, MotorCommand, RobotState
from common.robot import joint_to_motor_torque, load_robot, motor_velocity, torque_speed_limit
from services.sim.config import FallConfig, SimConfig, SimSettings
from services.sim.core import SimCore

ROBOT = load_robot()
Q_STAND = ROBOT.stand_leg_qpos.copy()


def pd_command(st: RobotState, kp: float = 300.0, kd: float = 8.0) -> MotorCommand:
    """Hold the stand keyframe: joint PD mapped to motors, tau_m = J_MJ^T tau_j."""
    qj = st.qpos[ROBOT.qpos_idx]
    vj = st.qvel[ROBOT.dof_idx]
    tau_j = kp * (Q_STAND - qj) - kd * vj
    return MotorCommand(torque=joint_to_motor_torque(tau_j), tick=st.tick, state_tick=st.tick)


def run(core: SimCore, ticks: int, command=pd_command) -> RobotState:
    st = core.state()
    for _ in range(ticks):
        st = core.step(command(st))
    return st


def cfg_with(**sim) -> SimConfig:
    return SimConfig(sim=dataclasses.replace(SimSettings(), **sim))


def test_initial_state_is_the_keyframe_at_tick_zero() -> None:
    core = SimCore()
    st = core.state()
    assert st.tick == 0 and st.t == 0.0
    assert np.array_equal(st.qpos, ROBOT.stand_qpos)
    assert st.com_pos[2] == pytest.approx(0.58, abs=0.005)
    assert np.allclose(st.foot_pos[:, 1], [0.126, -0.126])
    assert not st.fallen
    assert core.state() is st  # built once per tick


def test_step_advances_one_tick_and_time() -> None:
    core = SimCore()
    st = core.step(pd_command(core.state()))
    assert st.tick == 1 and st.t == pytest.approx(0.001)
    assert core.data.time == pytest.approx(0.001)


def test_standing_10_s_with_joint_pd_through_the_motors() -> None:
    core = SimCore()
    z0 = ROBOT.stand_qpos[2]
    heights = []
    st = core.state()
    for _ in range(10):
        st = run(core, 1000)
        heights.append(st.qpos[2])
    assert not st.fallen and not core.pop_events()
    assert max(abs(h - z0) for h in heights) < 0.02
    # the floor carries the weight, shared by the four contact points
    total = st.contact_force.sum(axis=0)
    assert total[2] == pytest.approx(ROBOT.mass * 9.81, rel=0.01)
    assert (st.contact_force[:, 2] > 10.0).all()
    assert np.allclose(st.contact_force[0], st.contact_force[2], atol=1e-6)  # left == right
    # the applied torques are the commanded ones (inside the limits here)
    cmd = pd_command(st)
    st2 = core.step(cmd)
    assert np.allclose(st2.motor_torque, cmd.torque)
    assert st2.com_vel.shape == (3,) and np.abs(st2.com_vel).max() < 0.01


def test_motor_model_limits_torque_by_speed() -> None:
    core = SimCore()
    st = core.step(MotorCommand(torque=np.full(10, 100.0)))
    assert np.allclose(np.abs(st.motor_torque), 15.0)  # at rest the line gives 15 N m
    assert core.counters["saturated_ticks"] == 1
    # spinning motors get less
    core.reset()
    core.data.qvel[ROBOT.dof_idx] = 5.0
    import mujoco

    mujoco.mj_forward(core.model, core.data)
    vel = motor_velocity(core.data.qvel[ROBOT.dof_idx])
    st = core.step(MotorCommand(torque=np.full(10, -100.0)))
    assert np.allclose(-st.motor_torque, torque_speed_limit(vel))
    assert (np.abs(st.motor_torque) < 15.0).any()


def test_non_finite_command_becomes_zero_and_is_counted() -> None:
    core = SimCore()
    torque = np.full(10, 1.0)
    torque[3] = np.nan
    torque[7] = np.inf
    st = core.step(MotorCommand(torque=torque))
    assert core.counters["nonfinite_commands"] == 1
    assert st.motor_torque[3] == 0.0 and st.motor_torque[7] == 0.0
    assert st.motor_torque[0] == pytest.approx(1.0)
    assert np.isfinite(st.qpos).all() and np.isfinite(core.data.ctrl).all()


def test_push_20n_is_an_event_and_the_robot_stays_up() -> None:
    core = SimCore()
    run(core, 500)
    core.pop_events()
    x0 = core.state().com_pos[0]
    info = core.push([20.0, 0.0, 0.0], 0.1)
    assert info["ticks"] == 100
    events = core.pop_events()
    assert [e.kind for e in events] == ["push"] and events[0].payload["force"] == [20.0, 0, 0]
    peak = 0.0
    st = core.state()
    for _ in range(1500):
        st = core.step(pd_command(st))
        peak = max(peak, st.com_pos[0] - x0)
        if _ == 50:
            assert core.pushing and core.data.xfrc_applied[ROBOT.torso_body_id, 0] == 20.0
    assert not core.pushing and core.data.xfrc_applied[ROBOT.torso_body_id, 0] == 0.0
    assert peak > 1e-4  # the push did move the robot
    assert not st.fallen and not core.pop_events()
    assert st.qpos[2] == pytest.approx(ROBOT.stand_qpos[2], abs=0.02)


def test_scheduled_pushes_fire_at_their_ticks_in_order() -> None:
    from common.config import ConfigError, load

    cfg = load(
        SimConfig,
        overrides=["sim.push.schedule=[[0.5, 0, 30, 0, 0.1], [0.2, 40, 0, 0, 0.05]]"],
        env={},
    )
    core = SimCore(cfg)
    st = core.state()
    fired = []
    for _ in range(800):
        st = core.step(pd_command(st))
        fired += [(e.tick, e.payload["force"], e.payload["ticks"]) for e in core.pop_events()]
    assert fired == [(200, [40.0, 0.0, 0.0], 50), (500, [0.0, 30.0, 0.0], 100)]
    with pytest.raises(ConfigError, match=r"sim.push.schedule\[0\]"):
        load(SimConfig, overrides=["sim.push.schedule=[[1.0, 0, 30, 0]]"], env={})


def test_large_push_fires_the_fall_detector() -> None:
    core = SimCore()
    run(core, 200)
    core.push([400.0, 0.0, 0.0], 0.2)
    st = core.state()
    for _ in range(3000):
        st = core.step(pd_command(st))
        if st.fallen:
            break
    assert st.fallen
    kinds = [e.kind for e in core.pop_events()]
    assert kinds == ["push", "fall"]
    assert core.fall_reason
    # latched: one event only, until a reset
    run(core, 50)
    assert not core.pop_events()
    st = core.reset()
    assert not st.fallen and [e.kind for e in core.pop_events()] == ["reset"]


def test_non_foot_contact_is_a_fall() -> None:
    """Motors off: the robot folds up; only the contact rule can fire with these thresholds."""
    core = SimCore(cfg_with(fall=FallConfig(min_torso_height=0.0, max_tilt=3.2)))
    st = run(core, 3000, lambda st: MotorCommand(mode=ControlMode.ZERO))
    assert st.fallen
    assert core.fall_reason.startswith("contact:")


def test_estop_is_joint_damping_and_ignores_commands() -> None:
    core = SimCore()
    run(core, 100)
    core.estop()
    assert [e.kind for e in core.pop_events()] == ["estop"]
    before = core.counters["damping_ticks"]
    st = core.step(MotorCommand(torque=np.full(10, 10.0)))
    assert core.counters["damping_ticks"] == before + 1
    vj = core.data.qvel[ROBOT.dof_idx]
    assert np.abs(st.motor_torque).max() < 5.0  # damping torques, not the 10 N m asked
    assert np.isfinite(vj).all()
    core.clear_estop()
    st = core.step(MotorCommand(torque=np.full(10, 1.0)))
    assert np.allclose(st.motor_torque, 1.0)


def test_damping_mode_torque_opposes_joint_velocity() -> None:
    core = SimCore()
    core.data.qvel[ROBOT.dof_idx] = 0.5
    import mujoco

    mujoco.mj_forward(core.model, core.data)
    st = core.step(MotorCommand(mode=ControlMode.DAMPING))
    tau_j = np.linalg.solve(ROBOT.J_MJ.T, st.motor_torque)
    assert np.allclose(tau_j, -core.cfg.sim.estop_damping * 0.5, rtol=1e-6)


def test_no_command_means_damping() -> None:
    core = SimCore()
    core.step(None)
    assert core.counters["damping_ticks"] == 1


def test_reset_restores_the_keyframe_and_keeps_the_tick() -> None:
    core = SimCore()
    run(core, 300, lambda st: MotorCommand(mode=ControlMode.ZERO))
    st = core.reset()
    assert st.tick == 300
    assert np.array_equal(st.qpos, ROBOT.stand_qpos)
    assert np.allclose(st.qvel, 0.0)


def test_bad_push_requests_are_refused() -> None:
    core = SimCore()
    with pytest.raises(ValueError, match="3 numbers"):
        core.push([1.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        core.push([np.nan, 0, 0])
    with pytest.raises(ValueError, match="max"):
        core.push([1e5, 0, 0])
    with pytest.raises(ValueError, match="duration"):
        core.push([1.0, 0, 0], duration=0.0)
    assert not core.pop_events() and not core.pushing


def test_unknown_keyframe_names_the_problem() -> None:
    with pytest.raises(ValueError, match="no keyframe 'crouch'"):
        SimCore(cfg_with(keyframe="crouch"))


def test_two_cores_are_bit_for_bit_repeatable() -> None:
    a, b = SimCore(), SimCore()
    for core in (a, b):
        run(core, 200)
        core.push([60.0, -20.0, 0.0], 0.05)
        run(core, 300)
    sa, sb = a.state(), b.state()
    assert sa == sb  # every array equal to the last bit
    assert sa.to_bytes() == sb.to_bytes()


def test_physics_warning_is_a_fault_event_and_the_state_stays_finite() -> None:
    core = SimCore()
    run(core, 10)
    core.pop_events()
    core.data.qvel[3] = np.nan  # a corrupted state: MuJoCo warns and resets the data
    st = core.step(pd_command(core.state()))
    events = core.pop_events()
    assert [e.kind for e in events][:1] == ["fault"]
    assert events[0].payload["reason"] == "physics_warning"
    assert core.counters["physics_warnings"] >= 1
    assert np.isfinite(st.qpos).all() and np.isfinite(st.qvel).all()


def _numpy_motor_reference(command: np.ndarray, motor_vel: np.ndarray) -> np.ndarray:
    """The motor model as first written with numpy calls: the reference of the float one."""
    tau = np.array(command, dtype=float)
    tau[~np.isfinite(tau)] = 0.0
    lim = np.clip(15.0 - 0.358 * np.abs(motor_vel), 0.0, 17.2)
    if (np.abs(tau) > lim).any():
        np.clip(tau, -lim, lim, out=tau)
    return tau


def test_motor_model_matches_the_numpy_formulation_to_the_bit() -> None:
    from services.sim.motor_model import MotorModel

    rng = np.random.default_rng(3)
    motors = MotorModel()
    for i in range(3000):
        command = rng.normal(0.0, 20.0, 10)
        motor_vel = rng.normal(0.0, 30.0, 10)
        if i % 7 == 0:  # the edges: zero limits, signed zeros, non-finite entries
            motor_vel[:3] = [50.0, -50.0, 15 / 0.358]
            command[:4] = [-0.0, 0.0, np.nan, -np.inf]
        ref = _numpy_motor_reference(command, motor_vel)
        assert motors.apply(command, motor_vel).tobytes() == ref.tobytes()
        assert motors.limit.tobytes() == torque_speed_limit(motor_vel).tobytes()
    assert motors.nonfinite == 3000 // 7 + 1 and motors.saturated > 1000


def test_state_owns_its_arrays_and_reads_the_right_rows() -> None:
    """RobotState is built from live mjData views (no copies): it must still own its data."""
    core = SimCore()
    st = run(core, 20)
    before = st.to_bytes()
    run(core, 20)
    assert st.to_bytes() == before
    d = core.data
    assert np.array_equal(core.state().foot_pos, d.site_xpos[ROBOT.foot_site_ids])
    assert np.array_equal(core.state().foot_quat, d.xquat[ROBOT.foot_body_ids])
    assert np.array_equal(core.state().com_pos, d.subtree_com[ROBOT.torso_body_id])


def test_counters_are_gathered_when_asked() -> None:
    core = SimCore()
    core.step(None)
    core.step(MotorCommand(mode=99))
    core.step(MotorCommand(torque=np.full(10, np.nan)))
    core.step(MotorCommand(torque=np.full(10, 100.0)))
    assert core.counters == {
        "nonfinite_commands": 1,
        "saturated_ticks": 1,
        "damping_ticks": 2,
        "physics_warnings": 0,
        "bad_mode": 1,
    }


def test_contact_forces_match_a_direct_computation() -> None:
    """The remembered contact classification and the float sums against mj_contactForce."""
    import mujoco

    core = SimCore()
    run(core, 300)
    d, f6 = core.data, np.zeros(6)
    mujoco.mj_forward(core.model, d)  # contacts and their forces of one and the same state
    expected = np.zeros((4, 3))
    cp_of = {int(g): i for i, g in enumerate(ROBOT.contact_geom_ids)}
    for i in range(d.ncon):
        g1, g2 = (int(g) for g in d.contact.geom[i])
        if g1 == ROBOT.floor_geom_id and g2 in cp_of:
            mujoco.mj_contactForce(core.model, d, i, f6)
            expected[cp_of[g2]] += d.contact.frame[i].reshape(3, 3).T @ f6[:3]
    core._contact_forces()
    assert (expected[:, 2] > 10.0).all()
    assert np.allclose(core._cf, expected, rtol=1e-12, atol=1e-12)
