"""Stance-leg joint torques (Eq. 12): tau_st = J^T R f (as -J^T f, world frame) + posture PD."""

from __future__ import annotations

import numpy as np


def stance_torque(
    JT: np.ndarray,
    f: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    q_posture: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
) -> np.ndarray:
    """Joint torques (10,) of both legs as stance legs for the QP forces f (12,) (Eq. 12).

    JT: (10, 12) J^T, block diagonal per leg (``MotorMap.JT``). -J^T f: the leg pushes the
    ground so that the ground pushes the robot with f at the toe and heel (the same map T
    the QP bounds in motor space); plus a joint-space posture PD (hip yaw holds the foot
    heading; light damping elsewhere). Both legs in one product: a swing leg's half is
    simply not used (its forces are zero anyway).
    """
    tau = kp * (q_posture - q) - kd * qd
    tau -= np.dot(JT, f)  # Eq. 12
    return tau
