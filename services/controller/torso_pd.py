"""Torso task-space PD (Eq. 10): desired net wrench on the CoM from q_s = [p, Theta]."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class TorsoPD:
    kp: np.ndarray  # (6,) [x, y, z, roll, pitch, yaw]
    kd: np.ndarray  # (6,)
    mass: float
    g: float
    ff_gain: float = 1.0
    max_pos_error: float = 0.15
    max_rot_error: float = 0.5

    def __post_init__(self) -> None:
        # the gains as floats once: the wrench is scalar arithmetic on six axes
        self._kp = np.asarray(self.kp, dtype=float).tolist()
        self._kd = np.asarray(self.kd, dtype=float).tolist()
        self._weight = self.mass * self.g

    def wrench(
        self,
        p: np.ndarray,
        v: np.ndarray,
        rpy: np.ndarray,
        omega_world: np.ndarray,
        p_d: np.ndarray,
        v_d: np.ndarray,
        rpy_d: np.ndarray,
        force_ff: np.ndarray,
    ) -> np.ndarray:
        """F_d = Kp (q_s^d - q_s) + Kd (qdot_s^d - qdot_s) + feedforward (Eq. 10).

        Feedforward: the Reference's horizontal force and the robot's weight (m g) on z.
        The rotational error uses roll-pitch-yaw differences (small-angle: the torso is kept
        level, so the Euler-rate to angular-velocity map is taken as identity, and the
        torque is expressed in the world frame like the QP's wrench map).
        """
        lim_p, lim_r = self.max_pos_error, self.max_rot_error
        kp, kd = self._kp, self._kd
        p, v, rpy, w = p.tolist(), v.tolist(), rpy.tolist(), omega_world.tolist()
        p_d, v_d, rpy_d = p_d.tolist(), v_d.tolist(), rpy_d.tolist()
        out = [0.0] * 6
        for i in range(3):
            e_p = min(max(p_d[i] - p[i], -lim_p), lim_p)
            out[i] = kp[i] * e_p + kd[i] * (v_d[i] - v[i])  # Eq. 10
            e_r = rpy_d[i] - rpy[i]
            if i == 2:
                e_r = (e_r + math.pi) % (2.0 * math.pi) - math.pi  # yaw wraps
            e_r = min(max(e_r, -lim_r), lim_r)
            out[3 + i] = kp[3 + i] * e_r - kd[3 + i] * w[i]
        ff_x, ff_y = force_ff.tolist()
        out[0] += self.ff_gain * ff_x
        out[1] += self.ff_gain * ff_y
        out[2] += self._weight
        return np.array(out)
