"""The controller's own MuJoCo view of the measured robot: kinematics, Jacobians, bias.

One MjData, updated from RobotState qpos/qvel each tick with mj_kinematics, mj_comPos
(and mj_comVel + mj_rne for the bias forces); all output buffers are preallocated.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from common.robot import RobotModel


class RobotKinematics:
    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.m = robot.model
        self.d = mujoco.MjData(self.m)
        nv = self.m.nv
        self.torso = robot.torso_body_id
        self.contact_sites = np.asarray(robot.contact_site_ids)
        self.foot_sites = np.asarray(robot.foot_site_ids)
        self.dof = np.asarray(robot.dof_idx)
        self.qadr = np.asarray(robot.qpos_idx)
        self._jacp = np.zeros((3, nv))
        self._bias = np.zeros(nv)
        # outputs
        self.point_pos = np.zeros((4, 3))  # contact points (world)
        self.J_points = np.zeros((4, 3, 5))  # each point w.r.t. its own leg's joints
        self.foot_pos = np.zeros((2, 3))  # foot-centre sites
        self.J_feet = np.zeros((2, 3, 5))
        self.J_feet_base = np.zeros((2, 3, 6))  # foot sites w.r.t. the floating base dofs
        self.com = np.zeros(3)
        self.R = np.eye(3)
        self.rpy = np.zeros(3)
        self.omega_world = np.zeros(3)
        self.q = np.zeros(10)
        self.qd = np.zeros(10)
        self.bias = np.zeros(10)  # gravity + Coriolis generalized forces at the leg joints

    def update(self, qpos: np.ndarray, qvel: np.ndarray, with_bias: bool = True) -> None:
        m, d = self.m, self.d
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        self.q[:] = qpos[self.qadr]
        self.qd[:] = qvel[self.dof]
        self.R[:] = d.xmat[self.torso].reshape(3, 3)
        R = self.R
        self.rpy[0] = math.atan2(R[2, 1], R[2, 2])
        self.rpy[1] = -math.asin(max(-1.0, min(1.0, R[2, 0])))
        self.rpy[2] = math.atan2(R[1, 0], R[0, 0])
        self.omega_world[:] = R @ qvel[3:6]  # free-joint angular velocity is in the body frame
        self.com[:] = d.subtree_com[self.torso]
        jacp = self._jacp
        for i, sid in enumerate(self.contact_sites):
            mujoco.mj_jacSite(m, d, jacp, None, int(sid))
            leg = i // 2
            self.J_points[i] = jacp[:, self.dof[5 * leg : 5 * leg + 5]]
            self.point_pos[i] = d.site_xpos[sid]
        for side, sid in enumerate(self.foot_sites):
            mujoco.mj_jacSite(m, d, jacp, None, int(sid))
            self.J_feet[side] = jacp[:, self.dof[5 * side : 5 * side + 5]]
            self.J_feet_base[side] = jacp[:, :6]
            self.foot_pos[side] = d.site_xpos[sid]
        if with_bias:
            mujoco.mj_comVel(m, d)
            mujoco.mj_rne(m, d, 0, self._bias)
            self.bias[:] = self._bias[self.dof]
