"""Body poses of the robot model from a qpos (mj_kinematics): pure, no I/O.

Used by the recorder to write the robot's frames (foxglove.FrameTransforms) and by tests.
Each body's pose is given in its parent body's frame, so the frames form the model's
kinematic tree (the torso's parent is the world); world poses are given too.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from common.robot import RobotModel

WORLD_FRAME = "world"


@dataclass(frozen=True)
class BodyPoses:
    """Poses at one qpos. Quaternions are (w, x, y, z), MuJoCo's order."""

    local_pos: np.ndarray  # (nbody - 1, 3) in the parent body's frame
    local_quat: np.ndarray  # (nbody - 1, 4)
    world_pos: np.ndarray  # (nbody - 1, 3)
    world_quat: np.ndarray  # (nbody - 1, 4)
    contact_pos: np.ndarray  # (4, 3) world position of each contact site (CONTACT_POINTS)


class Kinematics:
    """mj_kinematics on a private MjData of ``robot``'s model (body 0, the world, left out)."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        model = robot.model
        self.model = model
        self.data = mujoco.MjData(model)
        ids = range(1, model.nbody)
        self.names: tuple[str, ...] = tuple(model.body(i).name for i in ids)
        self.parents: tuple[str, ...] = tuple(
            WORLD_FRAME if model.body_parentid[i] == 0 else model.body(model.body_parentid[i]).name
            for i in ids
        )
        self._parent_ids = model.body_parentid[1:].astype(int)

    def poses(self, qpos: np.ndarray) -> BodyPoses:
        model, data = self.model, self.data
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        world_pos = data.xpos[1:].copy()
        world_quat = data.xquat[1:].copy()
        # child in parent = inverse(parent in world) * child in world, for every body at once
        # (a loop of mju_negPose/mju_mulPose costs 5x more)
        parent = self._parent_ids
        rot = data.xmat[parent].reshape(-1, 3, 3)
        local_pos = np.einsum("nji,nj->ni", rot, world_pos - data.xpos[parent])
        local_quat = _quat_mul(_conj(data.xquat[parent]), world_quat)
        contact = data.site_xpos[self.robot.contact_site_ids].copy()
        return BodyPoses(local_pos, local_quat, world_pos, world_quat, contact)


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (n, 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=1,
    )
