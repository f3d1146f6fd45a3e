"""The controller's own MuJoCo view of the measured robot: kinematics, Jacobians, bias.

One MjData, updated from RobotState qpos/qvel each tick with mj_kinematics, mj_comPos
(and mj_comVel + mj_rne for the bias forces); all output buffers are preallocated.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from common.robot import RobotModel


def _index(idx: np.ndarray) -> slice | np.ndarray:
    """Evenly spaced indices as a slice (a cheap view), anything else unchanged."""
    idx = np.asarray(idx)
    step = int(idx[1] - idx[0]) if len(idx) > 1 else 1
    if len(idx) and step > 0 and np.array_equal(idx, idx[0] + step * np.arange(len(idx))):
        return slice(int(idx[0]), int(idx[-1]) + 1, step)
    return idx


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
        self._dof = _index(self.dof)
        self._qadr = _index(self.qadr)
        self._jac = np.zeros((6, 3, nv))  # contact points, then foot sites (C-contiguous rows)
        site_ids = [int(i) for i in (*self.contact_sites, *self.foot_sites)]
        self._jac_sites = [(self._jac[k], sid) for k, sid in enumerate(site_ids)]
        self._bias = np.zeros(nv)
        # views into MjData (the buffers live as long as self.d)
        d = self.d
        self._xmat_torso = d.xmat[self.torso].reshape(3, 3)
        self._com_torso = d.subtree_com[self.torso]
        self._site_xpos = d.site_xpos
        self._qpos = d.qpos
        self._qvel = d.qvel
        # outputs; the Jacobians and the site positions are views of one buffer each, so
        # that one take() per tick gathers them (flat indices into _jac and site_xpos)
        jac_out = np.zeros(4 * 3 * 5 + 2 * 3 * 5 + 2 * 3 * 6)
        self.J_points = jac_out[:60].reshape(4, 3, 5)  # each point w.r.t. its own leg's joints
        self.J_feet = jac_out[60:90].reshape(2, 3, 5)
        self.J_feet_base = jac_out[90:].reshape(2, 3, 6)  # foot sites w.r.t. the base dofs
        jac_idx = np.arange(self._jac.size).reshape(self._jac.shape)
        self._jac_out = jac_out
        self._jac_take = np.concatenate(
            [
                jac_idx[:2][:, :, self.dof[:5]].ravel(),
                jac_idx[2:4][:, :, self.dof[5:]].ravel(),
                jac_idx[4][:, self.dof[:5]].ravel(),
                jac_idx[5][:, self.dof[5:]].ravel(),
                jac_idx[4:, :, :6].ravel(),
            ]
        )
        pos_out = np.zeros(6 * 3)
        self.point_pos = pos_out[:12].reshape(4, 3)  # contact points (world)
        self.foot_pos = pos_out[12:].reshape(2, 3)  # foot-centre sites
        site_idx = np.arange(d.site_xpos.size).reshape(d.site_xpos.shape)
        self._pos_out = pos_out
        self._pos_take = site_idx[[*self.contact_sites, *self.foot_sites]].ravel()
        self.com = np.zeros(3)
        self.R = np.eye(3)
        self.rpy = np.zeros(3)
        self.omega_world = np.zeros(3)
        self.q = np.zeros(10)
        self.qd = np.zeros(10)
        self.bias = np.zeros(10)  # gravity + Coriolis generalized forces at the leg joints

    def update(self, qpos: np.ndarray, qvel: np.ndarray, with_bias: bool = True) -> None:
        m, d = self.m, self.d
        self._qpos[:] = qpos
        self._qvel[:] = qvel
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        self.q[:] = qpos[self._qadr]
        self.qd[:] = qvel[self._dof]
        R = self.R
        R[:] = self._xmat_torso
        r = R.tolist()
        self.rpy[:] = (
            math.atan2(r[2][1], r[2][2]),
            -math.asin(max(-1.0, min(1.0, r[2][0]))),
            math.atan2(r[1][0], r[0][0]),
        )
        # free-joint angular velocity is in the body frame
        np.dot(R, qvel[3:6], out=self.omega_world)
        self.com[:] = self._com_torso
        for jac_site, sid in self._jac_sites:
            mujoco.mj_jacSite(m, d, jac_site, None, sid)
        self._jac.take(self._jac_take, out=self._jac_out)  # J_points, J_feet, J_feet_base
        self._site_xpos.take(self._pos_take, out=self._pos_out)  # point_pos, foot_pos
        if with_bias:
            mujoco.mj_comVel(m, d)
            mujoco.mj_rne(m, d, 0, self._bias)
            self.bias[:] = self._bias[self._dof]
