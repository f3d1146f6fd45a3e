"""Closed-form inverse kinematics of one Tello leg (yaw, roll, pitch, knee, ankle).

The leg (tello.xml): hip yaw about the torso z axis at the hip clamp; roll (x) and pitch (y)
axes meet at the gimbal below it; thigh and shin along -z; ankle pitch; the foot-centre site
below and ahead of the ankle. The geometry is read from the MuJoCo model, not repeated here.

Given the foot-centre target in the world, the torso pose and the foot's desired world yaw,
with the sole level (zero world pitch; a 5-DoF leg has no ankle roll, so the sole's roll
follows the torso and hip roll):
  yaw   = desired foot yaw relative to the torso
  roll  = angle of the gimbal->ankle vector in the yawed frame's y-z plane
  pitch, knee = planar two-link solution (knee flexion positive)
  ankle = what makes the foot's x axis horizontal
One refinement pass recomputes the ankle point with the foot orientation actually reached.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from common.messages import SIDES


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


class LegIK:
    def __init__(self, model: mujoco.MjModel, joint_ranges: np.ndarray | None = None) -> None:
        self.hip = []  # gimbal point in the torso frame, per side
        self.site = []  # foot-centre site in the foot (ankle) frame
        for side in SIDES:
            clamp = model.body(f"{side}_hip_clamp").pos.copy()
            gimbal = model.body(f"{side}_gimbal").pos.copy()
            self.hip.append(clamp + gimbal)  # yaw axis is z through the clamp origin
            self.site.append(model.site(f"{side}_foot").pos.copy())
        self.L1 = float(-model.body(f"{SIDES[0]}_shin").pos[2])
        self.L2 = float(-model.body(f"{SIDES[0]}_foot").pos[2])
        if joint_ranges is None:
            names = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle")
            joint_ranges = np.array(
                [[model.joint(f"{SIDES[0]}_{n}").range[k] for k in (0, 1)] for n in names]
            )
        self.lo = joint_ranges[:, 0].copy()
        self.hi = joint_ranges[:, 1].copy()

    def solve(
        self,
        side: int,
        p_site: np.ndarray,
        torso_pos: np.ndarray,
        torso_R: np.ndarray,
        foot_yaw: float,
    ) -> np.ndarray:
        """Joint angles (5,) that put the foot-centre site at p_site (world), sole level."""
        R = torso_R
        R_foot = _rz(foot_yaw)  # first guess: sole level with the desired yaw
        q = np.zeros(5)
        for _ in range(2):
            ankle_w = p_site - R_foot @ self.site[side]
            ankle_t = R.T @ (ankle_w - torso_pos)
            torso_yaw = math.atan2(R[1, 0], R[0, 0])
            q1 = (foot_yaw - torso_yaw + math.pi) % (2.0 * math.pi) - math.pi
            q1 = min(max(q1, self.lo[0]), self.hi[0])
            v = _rz(-q1) @ (ankle_t - self.hip[side])
            q2 = math.atan2(v[1], -v[2])
            q2 = min(max(q2, self.lo[1]), self.hi[1])
            wx = v[0]
            wz = -math.hypot(v[1], v[2])
            L1, L2 = self.L1, self.L2
            d = math.hypot(wx, wz)
            d = min(max(d, abs(L1 - L2) + 1e-4), L1 + L2 - 1e-5)
            c4 = (d * d - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
            q4 = math.acos(min(max(c4, -1.0), 1.0))
            alpha = math.atan2(-wx, -wz)
            beta = math.atan2(L2 * math.sin(q4), L1 + L2 * math.cos(q4))
            q3 = alpha - beta
            M = R @ _rz(q1) @ _rx(q2)
            theta = math.atan2(M[2, 0], M[2, 2])  # total pitch that levels the sole
            q5 = theta - q3 - q4
            q[:] = (q1, q2, q3, q4, q5)
            # the orientation the foot actually gets (roll cannot be chosen)
            c, s = math.cos(theta), math.sin(theta)
            R_foot = M @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        np.clip(q, self.lo, self.hi, out=q)
        return q
