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
from typing import NamedTuple

import mujoco
import numpy as np

from common.messages import SIDES


class _Frame(NamedTuple):
    """The target-independent part of one IK call (plain floats, unpacked by ``_solve``)."""

    side: int
    torso_pos: list  # (3,)
    R: list  # torso rotation, rows
    q1: float  # hip yaw
    yaw_rot: tuple  # cos, sin of q1 and of -q1
    m_row: tuple  # (m20, n21): last row of R R_z(q1), first two entries
    f0: tuple  # first guess of R_foot @ site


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
        # the same geometry and ranges as floats for ``_solve`` (read once, not per call)
        self._site = [p.tolist() for p in self.site]
        self._hip = [p.tolist() for p in self.hip]
        self._ranges = [self.lo.tolist(), self.hi.tolist()]
        L1, L2 = self.L1, self.L2  # reach limits and the law of cosines' constants
        self._two_link = (abs(L1 - L2) + 1e-4, L1 + L2 - 1e-5, L1 * L1, L2 * L2, 2.0 * L1 * L2)

    def solve(
        self,
        side: int,
        p_site: np.ndarray,
        torso_pos: np.ndarray,
        torso_R: np.ndarray,
        foot_yaw: float,
    ) -> np.ndarray:
        """Joint angles (5,) that put the foot-centre site at p_site (world), sole level."""
        p = np.asarray(p_site, dtype=float).tolist()
        return np.array(self._solve(p, self._frame(side, torso_pos, torso_R, foot_yaw)))

    def solve_with_rate(
        self,
        side: int,
        p_site: np.ndarray,
        v_site: np.ndarray,
        dt: float,
        torso_pos: np.ndarray,
        torso_R: np.ndarray,
        foot_yaw: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """solve() at p_site, and the joint velocity (5,) that moves the site with v_site
        (relative to the torso), by a finite difference over dt: (q(p + v dt) - q(p)) / dt."""
        px, py, pz = np.asarray(p_site, dtype=float).tolist()
        vx, vy, vz = np.asarray(v_site, dtype=float).tolist()
        frame = self._frame(side, torso_pos, torso_R, foot_yaw)  # shared by both solves
        q = self._solve([px, py, pz], frame)
        q2 = self._solve([px + vx * dt, py + vy * dt, pz + vz * dt], frame)
        return np.array(q), np.array([(b - a) / dt for a, b in zip(q, q2, strict=True)])

    def _frame(
        self, side: int, torso_pos: np.ndarray, torso_R: np.ndarray, foot_yaw: float
    ) -> _Frame:
        """What ``_solve`` needs that does not depend on the target, as plain floats."""
        t = np.asarray(torso_pos, dtype=float).tolist()
        R = np.asarray(torso_R, dtype=float).tolist()
        (r00, _, _), (r10, _, _), (r20, r21, _) = R
        lo, hi = self._ranges
        # yaw = desired foot yaw relative to the torso (the same in both passes)
        torso_yaw = math.atan2(r10, r00)
        q1 = (foot_yaw - torso_yaw + math.pi) % (2.0 * math.pi) - math.pi
        q1 = min(max(q1, lo[0]), hi[0])
        c1, s1 = math.cos(q1), math.sin(q1)
        cm, sm = math.cos(-q1), math.sin(-q1)
        m20, n21 = r20 * c1 + r21 * s1, -r20 * s1 + r21 * c1  # last row of R R_z(q1)
        # R_foot @ site, first guess R_foot = R_z(foot_yaw): sole level with the desired yaw
        sx, sy, sz = self._site[side]
        c, s = math.cos(foot_yaw), math.sin(foot_yaw)
        f0 = (c * sx - s * sy, s * sx + c * sy, sz)
        return _Frame(side, t, R, q1, (c1, s1, cm, sm), (m20, n21), f0)

    def _solve(self, p_site: list, frame: _Frame) -> tuple[float, float, float, float, float]:
        """The IK in scalar arithmetic (3x3 numpy products cost more than they compute).

        Rotations written out: R_z(a) = [[c, -s, 0], [s, c, 0], [0, 0, 1]],
        R_x(a) = [[1, 0, 0], [0, c, -s], [0, s, c]], R_y(a) = [[c, 0, s], [0, 1, 0], [-s, 0, c]].
        """
        px, py, pz = p_site
        side, (tx, ty, tz), R, q1, (c1, s1, cm, sm), (m20, n21), (fx, fy, fz) = frame
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
        lo, hi = self._ranges
        sx, sy, sz = self._site[side]
        hx, hy, hz = self._hip[side]
        L1, L2 = self.L1, self.L2
        d_min, d_max, L1L1, L2L2, L1L2x2 = self._two_link
        for it in range(2):
            ax, ay, az = px - fx - tx, py - fy - ty, pz - fz - tz  # ankle - torso (world)
            # ankle in the torso frame: R^T (ankle_w - torso_pos), minus the gimbal point
            ux = r00 * ax + r10 * ay + r20 * az - hx
            uy = r01 * ax + r11 * ay + r21 * az - hy
            uz = r02 * ax + r12 * ay + r22 * az - hz
            vx, vy, vz = cm * ux - sm * uy, sm * ux + cm * uy, uz  # R_z(-q1) u
            q2 = math.atan2(vy, -vz)
            q2 = min(max(q2, lo[1]), hi[1])
            wx = vx
            wz = -math.hypot(vy, vz)
            d = math.hypot(wx, wz)
            d = min(max(d, d_min), d_max)
            c4 = (d * d - L1L1 - L2L2) / L1L2x2
            q4 = math.acos(min(max(c4, -1.0), 1.0))
            alpha = math.atan2(-wx, -wz)
            beta = math.atan2(L2 * math.sin(q4), L1 + L2 * math.cos(q4))
            q3 = alpha - beta
            # M = R R_z(q1) R_x(q2); its last row gives the total pitch that levels the sole
            c2, s2 = math.cos(q2), math.sin(q2)
            theta = math.atan2(m20, -n21 * s2 + r22 * c2)
            q5 = theta - q3 - q4
            if it == 1:
                break
            # the orientation the foot actually gets (roll cannot be chosen):
            # R_foot @ site = M (R_y(theta) site)
            c, s = math.cos(theta), math.sin(theta)
            ex, ey, ez = c * sx + s * sz, sy, -s * sx + c * sz
            ey, ez = c2 * ey - s2 * ez, s2 * ey + c2 * ez  # R_x(q2)
            ex, ey = c1 * ex - s1 * ey, s1 * ex + c1 * ey  # R_z(q1)
            fx = r00 * ex + r01 * ey + r02 * ez
            fy = r10 * ex + r11 * ey + r12 * ez
            fz = r20 * ex + r21 * ey + r22 * ez
        # clip to the joint ranges (q1, q2 already are)
        return (
            q1,
            q2,
            min(max(q3, lo[2]), hi[2]),
            min(max(q4, lo[3]), hi[3]),
            min(max(q5, lo[4]), hi[4]),
        )
