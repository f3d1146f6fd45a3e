"""The Tello MJCF and common/robot.py, in the mujoco_menagerie spirit: real MuJoCo throughout."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest

from common.messages import CONTACT_POINTS, NQ, NU, NV
from common.robot import (
    GEAR,
    J_MJ,
    J_MJ_INV,
    LEG_JOINTS,
    MOTORS,
    ROTOR_INERTIA,
    SCENE_XML,
    joint_to_motor_torque,
    joint_velocity,
    load_robot,
    motor_to_joint_torque,
    motor_velocity,
    torque_speed_limit,
    torque_speed_limits,
)


@pytest.fixture(scope="module")
def robot():
    return load_robot()


def fresh(robot, keyframe="stand"):
    """A private model copy and data (tests may change options)."""
    model = copy.copy(robot.model)
    data = mujoco.MjData(model)
    if keyframe:
        mujoco.mj_resetDataKeyframe(model, data, robot.stand_key_id)
    mujoco.mj_forward(model, data)
    return model, data


def test_scene_compiles_with_the_contracted_sizes(robot) -> None:
    m = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    assert (m.nq, m.nv, m.nu, m.ntendon) == (NQ, NV, NU, 10)
    assert m.opt.timestep == pytest.approx(0.001)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert load_robot() is robot  # cached


def test_names_and_indices(robot) -> None:
    m = robot.model
    assert LEG_JOINTS[:5] == (
        "left_hip_yaw",
        "left_hip_roll",
        "left_hip_pitch",
        "left_knee",
        "left_ankle",
    )
    assert LEG_JOINTS[5].startswith("right_") and len(LEG_JOINTS) == 10
    assert tuple(f"{s}_m{i}" for s in ("left", "right") for i in range(1, 6)) == MOTORS
    assert list(robot.qpos_idx) == list(range(7, 17))
    assert list(robot.dof_idx) == list(range(6, 16))
    for i, name in enumerate(CONTACT_POINTS):
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, robot.contact_geom_ids[i]) == name
        assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, robot.contact_site_ids[i]) == name
    q = np.arange(17.0)
    v = np.arange(16.0)
    assert np.array_equal(robot.leg_qpos(q), np.arange(7.0, 17.0))
    assert np.array_equal(robot.leg_qvel(v), np.arange(6.0, 16.0))


def test_total_and_link_masses(robot) -> None:
    m = robot.model
    assert robot.mass == pytest.approx(15.8, abs=0.1)
    assert float(m.body_subtreemass[robot.torso_body_id]) == pytest.approx(15.8, abs=0.1)
    expected = {"hip_clamp": 1.33, "gimbal": 0.44, "thigh": 1.54, "shin": 0.31, "foot": 0.10}
    for side in ("left", "right"):
        for link, mass in expected.items():
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{side}_{link}")
            assert m.body_mass[b] == pytest.approx(mass, abs=1e-9)
    rotors = [i for i in range(m.nbody) if "rotor" in (m.body(i).name or "")]
    assert len(rotors) == 10
    assert m.body_mass[rotors].sum() == pytest.approx(0.7)


def test_transmission_matrix_matches_the_lab_map() -> None:
    rng = np.random.default_rng(0)
    qd_m = rng.normal(size=10)
    qd_j = joint_velocity(qd_m)
    for leg in (0, 5):
        m1, m2, m3, m4, m5 = qd_m[leg : leg + 5]
        assert qd_j[leg + 0] == pytest.approx(m1)
        assert qd_j[leg + 1] == pytest.approx(0.465 * (m2 - m3))
        assert qd_j[leg + 2] == pytest.approx((m2 + m3) / 2)
        assert qd_j[leg + 3] == pytest.approx((m4 + m5) / 2)
        assert qd_j[leg + 4] == pytest.approx((m4 - m5) / 2)
    assert np.allclose(motor_velocity(qd_j), qd_m)
    tau_j = rng.normal(size=10)
    assert np.allclose(motor_to_joint_torque(joint_to_motor_torque(tau_j)), tau_j)
    # power balance: tau_m . qd_m == tau_j . qd_j
    assert joint_to_motor_torque(tau_j) @ qd_m == pytest.approx(tau_j @ qd_j)


def test_tendon_velocity_is_motor_velocity(robot) -> None:
    model, data = fresh(robot)
    rng = np.random.default_rng(1)
    for _ in range(5):
        data.qvel[:] = rng.normal(size=NV)
        mujoco.mj_forward(model, data)
        qd_m = motor_velocity(data.qvel[robot.dof_idx])
        assert np.allclose(data.ten_velocity[robot.tendon_ids], qd_m, atol=1e-9)
        assert np.allclose(data.actuator_velocity[robot.actuator_ids], qd_m, atol=1e-9)


def test_motor_torque_gives_the_joint_torques_of_j_mj_inverse_transpose(robot) -> None:
    model, data = fresh(robot)
    data.qpos[2] += 0.5  # in the air: no contact forces in the inverse dynamics
    rng = np.random.default_rng(2)
    tau_m = rng.uniform(-10.0, 10.0, size=NU)
    data.ctrl[robot.actuator_ids] = tau_m
    mujoco.mj_forward(model, data)
    expected = J_MJ_INV.T @ tau_m
    assert np.allclose(data.actuator_force[robot.actuator_ids], tau_m)
    assert np.allclose(data.qfrc_actuator[robot.dof_idx], expected, atol=1e-9)
    assert np.allclose(data.qfrc_actuator[:6], 0.0)
    # inverse dynamics of the accelerations these torques produce recovers them
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    mujoco.mj_forward(model, data)
    mujoco.mj_inverse(model, data)
    assert np.allclose(data.qfrc_inverse[robot.dof_idx], expected, atol=1e-6)
    assert np.allclose(data.qfrc_inverse[:6], 0.0, atol=1e-6)


def test_armature_is_the_reflected_rotor_inertia(robot) -> None:
    reflected = GEAR**2 * ROTOR_INERTIA * (J_MJ_INV.T @ J_MJ_INV)
    assert np.allclose(reflected, np.diag(np.diag(reflected)))  # exactly diagonal
    arm = robot.model.dof_armature[robot.dof_idx]
    assert np.allclose(arm, np.diag(reflected), rtol=1e-4)


def test_torque_speed_limit() -> None:
    lim = torque_speed_limit(np.array([0.0, 10.0, -10.0, 41.0, 100.0]))
    assert lim == pytest.approx([15.0, 11.42, 11.42, 15 - 0.358 * 41, 0.0])
    assert (lim <= 17.2).all()
    assert torque_speed_limit(np.zeros((2, 10))).shape == (2, 10)


def _clip_reference(motor_vel: np.ndarray) -> np.ndarray:
    """The formula as first written (np.clip), the reference of the faster forms."""
    return np.clip(15.0 - 0.358 * np.abs(motor_vel), 0.0, 17.2)


def test_torque_speed_limit_forms_agree_to_the_bit() -> None:
    rng = np.random.default_rng(7)
    edge = [0.0, -0.0, 15 / 0.358, -15 / 0.358, np.nextafter(15 / 0.358, 0), 1e300, np.inf]
    w = np.concatenate([rng.normal(0.0, 30.0, 5000), edge, [-np.inf, np.nan]])
    ref = _clip_reference(w)
    assert torque_speed_limit(w).tobytes() == ref.tobytes()
    assert np.array(torque_speed_limits(w.tolist())).tobytes() == ref.tobytes()
    assert float(torque_speed_limit(3.0)) == torque_speed_limits([3.0])[0]


def test_joint_axes_make_the_stand_a_bent_knee_stance(robot) -> None:
    model, data = fresh(robot)
    q = robot.leg_qpos(data.qpos)
    lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
    assert ((q > lo) & (q < hi)).all()
    for leg in (0, 5):
        assert q[leg + 3] > 0.5  # knee flexed, inside [0.285, 2.031]
        assert q[leg + 2] < 0.0  # hip flexed (thigh forward)
    # positive knee moves the foot backwards (flexion with the +y axis)
    foot = robot.foot_site_ids[0]
    x0 = data.site_xpos[foot, 0]
    data.qpos[robot.qpos_idx[3]] += 0.1
    mujoco.mj_kinematics(model, data)
    assert data.site_xpos[foot, 0] < x0


def test_stand_keyframe(robot) -> None:
    model, data = fresh(robot)
    com = data.subtree_com[robot.torso_body_id]
    assert com[2] == pytest.approx(0.58, abs=0.005)
    feet = data.site_xpos[robot.foot_site_ids]
    # CoM over the middle of the support (between toes and heels)
    toes = data.site_xpos[robot.contact_site_ids]
    assert toes[:, 0].min() < com[0] < toes[:, 0].max()
    assert com[0] == pytest.approx(feet[:, 0].mean(), abs=0.005)
    # feet flat on the ground, under the hips
    assert np.allclose(toes[:, 2], 0.0, atol=1e-4)
    for side in range(2):
        R = data.xmat[robot.foot_body_ids[side]].reshape(3, 3)
        assert R[2, 2] == pytest.approx(1.0, abs=1e-4)
    hips = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{s}_gimbal") for s in ("left", "right")
    ]
    assert np.allclose(feet[:, 1], data.xpos[hips, 1], atol=1e-6)
    assert np.allclose(feet[:, 0], data.xpos[hips, 0], atol=0.03)


def test_only_feet_touch_the_floor_and_links_never_collide(robot) -> None:
    m = robot.model
    floor = robot.floor_geom_id
    for g in range(m.ngeom):
        if g == floor:
            continue
        collide_robot = m.geom_contype[g] & m.geom_conaffinity[g]
        assert collide_robot == 0, f"geom {m.geom(g).name} collides with the robot"
    for g in robot.contact_geom_ids:
        assert m.geom_conaffinity[g] & m.geom_contype[floor]
        assert m.geom_friction[g][0] == pytest.approx(1.0)
    _, data = fresh(robot)
    pairs = {tuple(sorted(c)) for c in data.contact.geom[: data.ncon]}
    assert pairs == {tuple(sorted((floor, int(g)))) for g in robot.contact_geom_ids}


def test_random_motor_commands_raise_no_warning_and_respect_joint_ranges(robot) -> None:
    """2 s of random motor torques inside the torque-speed limits, robot held in the air
    half the time and dropped on the floor the other half: no MuJoCo warning, finite state."""
    model, data = fresh(robot)
    rng = np.random.default_rng(3)
    lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
    worst = 0.0
    tau = np.zeros(NU)
    for k in range(2000):
        if k % 50 == 0:
            tau = rng.uniform(-1.0, 1.0, size=NU)
        lim = torque_speed_limit(data.actuator_velocity[robot.actuator_ids])
        data.ctrl[robot.actuator_ids] = tau * lim
        mujoco.mj_step(model, data)
        q = robot.leg_qpos(data.qpos)
        worst = max(worst, float(np.max(np.maximum(lo - q, q - hi))))
    assert all(w.number == 0 for w in data.warning), [
        (mujoco.mjtWarning(i).name, w.number) for i, w in enumerate(data.warning) if w.number
    ]
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
    assert worst < 0.05, f"joint range exceeded by {worst:.3f} rad"  # soft limits: small overshoot


def test_j_mj_is_block_diagonal() -> None:
    assert np.allclose(J_MJ[:5, 5:], 0.0) and np.allclose(J_MJ[5:, :5], 0.0)
    assert np.allclose(J_MJ[:5, :5], J_MJ[5:, 5:])
