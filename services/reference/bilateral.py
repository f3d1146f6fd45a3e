"""The bilateral law, per plane (DESIGN section 8, after Ramos & Kim's DCM teleoperation).

Robot horizontal force:  F_R = (m_R h_R w_R^2) / (m_H h_H w_H^2) F_H + K (xi_H/h_H - xi_R/h_R),
                         K = k m_R h_R w_R^2;
haptic force on pilot:   F_fb = m_H h_H w_H^2 (xd_R / (h_R w_R) - xd_H / (h_H w_H)).

F_fb is zero when the normalised velocities agree and pushes the pilot the way the robot
moves faster (it pulls the pilot toward the robot). Non-finite inputs give 0 and a flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class BilateralLaw:
    m_h: float
    h_h: float
    omega_h: float
    m_r: float
    h_r: float
    omega_r: float

    def __post_init__(self) -> None:
        self.force_scale = (self.m_r * self.h_r * self.omega_r**2) / (
            self.m_h * self.h_h * self.omega_h**2
        )
        self.k_unit = self.m_r * self.h_r * self.omega_r**2  # K = k * this
        self.haptic_unit = self.m_h * self.h_h * self.omega_h**2

    def robot_force(self, f_h: float, ndcm_h: float, ndcm_r: float | None, k: float) -> float:
        """Robot horizontal force [N]; without a robot state only the scaled pilot force."""
        feedback = 0.0 if ndcm_r is None else k * self.k_unit * (ndcm_h - ndcm_r)
        return self.force_scale * f_h + feedback

    def haptic_force(self, xd_r: float, xd_h: float) -> float:
        """Force on the pilot's torso [N] before gains, signs and limits."""
        return self.haptic_unit * (
            xd_r / (self.h_r * self.omega_r) - xd_h / (self.h_h * self.omega_h)
        )


def saturate(value: float, limit: float) -> tuple[float, bool]:
    """Clip to [-limit, limit]; a non-finite value becomes 0. Returns (value, was_bad)."""
    if not math.isfinite(value):
        return 0.0, True
    return min(max(value, -limit), limit), False
