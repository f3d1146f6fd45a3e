"""The Tello robot description: names, indices, the motor transmission and the motor limits.

Loaded once from ``common/robots/tello/scene.xml`` (``load_robot()`` is cached). Everything
here is read-only data plus small numpy maps, shared by the simulator and the controller.

Conventions (docs/robot.md):
- order of the 10 leg joints: left then right, each (hip_yaw, hip_roll, hip_pitch, knee, ankle);
- order of the 10 motors: left then right, each m1..m5;
- the free joint is qpos[0:7] (position, quaternion w x y z) and qvel[0:6] (linear velocity in
  the world frame, angular velocity in the torso frame, as MuJoCo defines them);
- the transmission ``J_MJ`` maps motor output velocity to joint velocity, qd_j = J_MJ qd_m, so
  by power balance tau_m = J_MJ^T tau_j and tau_j = J_MJ^-T tau_m.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from common.messages import CONTACT_POINTS, SIDES

ROBOT_DIR = Path(__file__).resolve().parent / "robots" / "tello"
SCENE_XML = ROBOT_DIR / "scene.xml"

JOINTS_PER_LEG = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle")
LEG_JOINTS: tuple[str, ...] = tuple(f"{s}_{j}" for s in SIDES for j in JOINTS_PER_LEG)
MOTORS_PER_LEG = ("m1", "m2", "m3", "m4", "m5")
MOTORS: tuple[str, ...] = tuple(f"{s}_{m}" for s in SIDES for m in MOTORS_PER_LEG)
FOOT_SITES: tuple[str, ...] = tuple(f"{s}_foot" for s in SIDES)  # midpoint of toe and heel
FOOT_BODIES: tuple[str, ...] = tuple(f"{s}_foot" for s in SIDES)
IMU_SITE = "imu"
TORSO_BODY = "torso"
STAND_KEY = "stand"

# Transmission (Tello lab code, linearised differentials). Per leg, motor -> joint velocity:
#   yaw = m1; roll = 0.465 (m2 - m3); pitch = (m2 + m3) / 2; knee = (m4 + m5) / 2;
#   ankle = (m4 - m5) / 2.
ROLL_LEVER = 0.465
J_MJ_LEG = np.array(
    [
        [1.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, ROLL_LEVER, -ROLL_LEVER, 0.0, 0.0],
        [0.0, 0.5, 0.5, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.5, 0.5],
        [0.0, 0.0, 0.0, 0.5, -0.5],
    ]
)
J_MJ = np.kron(np.eye(2), J_MJ_LEG)  # 10x10 block diagonal, left leg first
J_MJ_INV = np.linalg.inv(J_MJ)  # rows = fixed-tendon coefficients of each motor
J_MJ_T = np.ascontiguousarray(J_MJ.T)
J_MJ_INV_T = np.ascontiguousarray(J_MJ_INV.T)
for _a in (J_MJ, J_MJ_INV, J_MJ_T, J_MJ_INV_T):
    _a.flags.writeable = False

# Motors (Tello lab code): 6:1 gearbox; torques and speeds here are at the output shaft.
GEAR = 6.0
TAU_PEAK = 17.2  # N m, absolute output torque limit (actuator ctrlrange)
TAU_LINE_0 = 15.0  # N m, torque-speed line intercept
TAU_LINE_SLOPE = 0.358  # N m per rad/s of output speed
ROTOR_INERTIA = 5.1512e-5  # kg m^2 about the spin axis (grbda Tello), reflected x GEAR^2


def torque_speed_limit(motor_vel: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Largest |torque| [N m] each motor can give at output speed ``motor_vel`` [rad/s].

    limit = clip(15 - 0.358 |omega|, 0, 17.2): the torque-speed line bounds every motor; the
    17.2 N m peak is the hard cap on top (inactive while the line is below it, which with
    these numbers is always; it stays in the formula so either constant can be changed in
    one place). Symmetric in the torque sign. Vectorised over any shape.
    """
    w = np.asarray(motor_vel, dtype=float)
    if out is None:
        out = np.empty_like(w)
    np.abs(w, out=out)
    out *= -TAU_LINE_SLOPE
    out += TAU_LINE_0
    # The ufuncs, not np.clip (four times their cost on 10 motors, every tick of the sim and
    # the controller); same result: NaN stays NaN, and 15 - 0.358 |omega| is never -0.0
    # (the one input where maximum and clip differ). A line that starts at or below the
    # peak never reaches it, so the cap is skipped then (an exact no-op).
    np.maximum(out, 0.0, out=out)
    if TAU_LINE_0 > TAU_PEAK:
        np.minimum(out, TAU_PEAK, out=out)
    return out


def torque_speed_limits(motor_vel: Iterable[float]) -> list[float]:
    """``torque_speed_limit`` over plain floats, for a caller that works on lists.

    The same floating-point operations in the same order, so the same bits (NaN stays NaN);
    on 10 motors this is cheaper than the numpy calls (the simulator's motor model, 1 kHz).
    """
    lims = []
    for w in motor_vel:
        lim = abs(w) * -TAU_LINE_SLOPE + TAU_LINE_0
        if lim < 0.0:  # written so that NaN falls through, like np.maximum
            lim = 0.0
        elif lim > TAU_PEAK:
            lim = TAU_PEAK
        lims.append(lim)
    return lims


def joint_to_motor_torque(tau_j: np.ndarray) -> np.ndarray:
    """tau_m = J_MJ^T tau_j (10,) -> (10,)."""
    return J_MJ_T @ np.asarray(tau_j, dtype=float)


def motor_to_joint_torque(tau_m: np.ndarray) -> np.ndarray:
    """tau_j = J_MJ^-T tau_m (10,) -> (10,)."""
    return J_MJ_INV_T @ np.asarray(tau_m, dtype=float)


def motor_velocity(qd_j: np.ndarray) -> np.ndarray:
    """qd_m = J_MJ^-1 qd_j (10,) -> (10,)."""
    return J_MJ_INV @ np.asarray(qd_j, dtype=float)


def joint_velocity(qd_m: np.ndarray) -> np.ndarray:
    """qd_j = J_MJ qd_m (10,) -> (10,)."""
    return J_MJ @ np.asarray(qd_m, dtype=float)


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, names: tuple[str, ...]) -> np.ndarray:
    out = []
    for name in names:
        i = mujoco.mj_name2id(model, obj, name)
        if i < 0:
            raise ValueError(f"robot model has no {obj.name} named {name!r}")
        out.append(i)
    return np.array(out, dtype=int)


@dataclass(frozen=True, eq=False)
class RobotModel:
    """The compiled scene and every index the services need. Treat ``model`` as read-only;
    a service that must change it copies it first (``copy.copy(robot.model)``)."""

    model: mujoco.MjModel
    xml_path: Path
    mass: float
    joint_ids: np.ndarray  # (10,) LEG_JOINTS
    qpos_idx: np.ndarray  # (10,) qpos addresses of LEG_JOINTS
    dof_idx: np.ndarray  # (10,) dof addresses of LEG_JOINTS
    joint_range: np.ndarray  # (10, 2) [rad]
    actuator_ids: np.ndarray  # (10,) MOTORS
    tendon_ids: np.ndarray  # (10,) the fixed tendon of each motor
    contact_geom_ids: np.ndarray  # (4,) CONTACT_POINTS
    contact_site_ids: np.ndarray  # (4,) CONTACT_POINTS (the lowest point of each sphere)
    foot_site_ids: np.ndarray  # (2,) LEFT, RIGHT foot centres
    foot_body_ids: np.ndarray  # (2,)
    imu_site_id: int
    torso_body_id: int
    floor_geom_id: int
    stand_key_id: int
    stand_qpos: np.ndarray  # (17,)
    J_MJ: np.ndarray = field(default_factory=lambda: J_MJ)
    J_MJ_inv: np.ndarray = field(default_factory=lambda: J_MJ_INV)

    # -- names, re-exported for convenience -----------------------------------------------
    LEG_JOINTS = LEG_JOINTS
    MOTORS = MOTORS
    CONTACT_POINTS = CONTACT_POINTS
    FOOT_SITES = FOOT_SITES

    # -- maps ----------------------------------------------------------------------------
    joint_to_motor_torque = staticmethod(joint_to_motor_torque)
    motor_to_joint_torque = staticmethod(motor_to_joint_torque)
    motor_velocity = staticmethod(motor_velocity)
    joint_velocity = staticmethod(joint_velocity)
    torque_speed_limit = staticmethod(torque_speed_limit)

    def leg_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """The 10 leg joint angles (LEG_JOINTS order) out of a full qpos (17,)."""
        return np.asarray(qpos)[self.qpos_idx]

    def leg_qvel(self, qvel: np.ndarray) -> np.ndarray:
        """The 10 leg joint velocities out of a full qvel (16,)."""
        return np.asarray(qvel)[self.dof_idx]

    @property
    def stand_leg_qpos(self) -> np.ndarray:
        return self.stand_qpos[self.qpos_idx]

    def keyframe_qpos(self, name: str = STAND_KEY) -> np.ndarray:
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, name)
        if key < 0:
            raise ValueError(f"robot model has no keyframe {name!r}")
        return self.model.key_qpos[key].copy()

    def new_data(self, keyframe: str | None = STAND_KEY) -> mujoco.MjData:
        """A fresh MjData, reset to ``keyframe`` (None: the model's qpos0), kinematics done."""
        data = mujoco.MjData(self.model)
        if keyframe is not None:
            key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
            if key < 0:
                raise ValueError(f"robot model has no keyframe {keyframe!r}")
            mujoco.mj_resetDataKeyframe(self.model, data, key)
        mujoco.mj_forward(self.model, data)
        return data


def _build(xml_path: Path) -> RobotModel:
    model = mujoco.MjModel.from_xml_path(str(xml_path))
    obj = mujoco.mjtObj
    joint_ids = _ids(model, obj.mjOBJ_JOINT, LEG_JOINTS)
    torso = int(_ids(model, obj.mjOBJ_BODY, (TORSO_BODY,))[0])
    stand = int(_ids(model, obj.mjOBJ_KEY, (STAND_KEY,))[0])
    actuator_ids = _ids(model, obj.mjOBJ_ACTUATOR, MOTORS)
    stand_qpos = model.key_qpos[stand].copy()
    stand_qpos.flags.writeable = False
    robot = RobotModel(
        model=model,
        xml_path=xml_path,
        mass=float(model.body_subtreemass[torso]),
        joint_ids=joint_ids,
        qpos_idx=model.jnt_qposadr[joint_ids].astype(int),
        dof_idx=model.jnt_dofadr[joint_ids].astype(int),
        joint_range=model.jnt_range[joint_ids].copy(),
        actuator_ids=actuator_ids,
        tendon_ids=model.actuator_trnid[actuator_ids, 0].astype(int),
        contact_geom_ids=_ids(model, obj.mjOBJ_GEOM, CONTACT_POINTS),
        contact_site_ids=_ids(model, obj.mjOBJ_SITE, CONTACT_POINTS),
        foot_site_ids=_ids(model, obj.mjOBJ_SITE, FOOT_SITES),
        foot_body_ids=_ids(model, obj.mjOBJ_BODY, FOOT_BODIES),
        imu_site_id=int(_ids(model, obj.mjOBJ_SITE, (IMU_SITE,))[0]),
        torso_body_id=torso,
        floor_geom_id=int(_ids(model, obj.mjOBJ_GEOM, ("floor",))[0]),
        stand_key_id=stand,
        stand_qpos=stand_qpos,
    )
    for arr in (
        robot.joint_ids,
        robot.qpos_idx,
        robot.dof_idx,
        robot.joint_range,
        robot.actuator_ids,
        robot.tendon_ids,
        robot.contact_geom_ids,
        robot.contact_site_ids,
        robot.foot_site_ids,
        robot.foot_body_ids,
    ):
        arr.flags.writeable = False
    return robot


@functools.cache
def _load_cached(path: str) -> RobotModel:
    return _build(Path(path))


def load_robot(xml_path: str | Path | None = None) -> RobotModel:
    """The robot model of ``xml_path`` (default: the Tello scene), compiled once per path."""
    path = Path(xml_path) if xml_path is not None else SCENE_XML
    return _load_cached(str(path.resolve()))
