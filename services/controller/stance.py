"""Stance-leg joint torques (Eq. 15): tau_st = J^T R f (as -J^T f, world frame) + posture PD."""

from __future__ import annotations

import numpy as np


def stance_torque(
    J_points: np.ndarray,
    f: np.ndarray,
    leg: int,
    q: np.ndarray,
    qd: np.ndarray,
    q_posture: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
) -> np.ndarray:
    """Joint torques (5,) of one stance leg for the QP forces f (12,) (Eq. 15).

    -J^T f: the leg pushes the ground so that the ground pushes the robot with f at the toe
    and heel (the same map T the QP bounds in motor space); plus a joint-space posture PD
    (hip yaw holds the foot heading; light damping elsewhere).
    """
    a = 2 * leg
    tau = -(
        np.dot(J_points[a].T, f[3 * a : 3 * a + 3])
        + np.dot(J_points[a + 1].T, f[3 * a + 3 : 3 * a + 6])
    )
    tau += kp * (q_posture - q) - kd * qd  # Eq. 15
    return tau
