"""Torso task-space PD (Eq. 13): desired net wrench on the CoM from q_s = [p, Theta]."""

from __future__ import annotations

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
        """F_d = Kp (q_s^d - q_s) + Kd (qdot_s^d - qdot_s) + feedforward (Eq. 13).

        Feedforward: the Reference's horizontal force and the robot's weight (m g) on z.
        The rotational error uses roll-pitch-yaw differences (small-angle: the torso is kept
        level, so the Euler-rate to angular-velocity map is taken as identity, and the
        torque is expressed in the world frame like the QP's wrench map).
        """
        e_p = np.clip(p_d - p, -self.max_pos_error, self.max_pos_error)
        e_r = rpy_d - rpy
        e_r[2] = (e_r[2] + np.pi) % (2.0 * np.pi) - np.pi  # yaw wraps
        e_r = np.clip(e_r, -self.max_rot_error, self.max_rot_error)
        out = np.empty(6)
        out[:3] = self.kp[:3] * e_p + self.kd[:3] * (v_d - v)  # Eq. 13
        out[3:] = self.kp[3:] * e_r - self.kd[3:] * omega_world
        out[0] += self.ff_gain * force_ff[0]
        out[1] += self.ff_gain * force_ff[1]
        out[2] += self.mass * self.g
        return out
