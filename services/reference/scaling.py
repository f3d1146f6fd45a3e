"""Human -> robot scaling (DESIGN section 8): lengths by h_R / h_H, normalised DCM xi / h.

Positions scale by s = h_R / h_H. ``velocity = "kinematic"`` (the default) scales
velocities by s too, so com_vel is the time derivative of com_pos (a trajectory the robot
can track). ``velocity = "dcm"`` scales them so that the normalised velocity
xd / (h omega) is the same on both sides: then the reference's DCM x + xd / omega_R is
h_R times the pilot's normalised DCM, but com_vel is no longer d/dt com_pos. Why the
default is kinematic: docs/reference.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from common import lip


@dataclass
class Scaling:
    h_h: float
    omega_h: float
    h_r: float
    omega_r: float
    velocity_mode: str = "kinematic"

    def __post_init__(self) -> None:
        self.length = self.h_r / self.h_h  # s
        if self.velocity_mode == "dcm":
            self.velocity = (self.h_r * self.omega_r) / (self.h_h * self.omega_h)
        elif self.velocity_mode == "kinematic":
            self.velocity = self.length
        else:
            raise ValueError(f"scaling.velocity: {self.velocity_mode!r}; allowed: dcm, kinematic")

    def pos(self, x_h: float) -> float:
        return lip.scale_length(x_h, self.h_h, self.h_r)

    def vel(self, xd_h: float) -> float:
        return xd_h * self.velocity

    def human_ndcm(self, x: float, xd: float) -> float:
        """Pilot (or HWR) normalised DCM xi_H / h_H."""
        return lip.normalised_dcm(x, xd, self.omega_h, self.h_h)

    def robot_ndcm(self, x: float, xd: float) -> float:
        """Robot normalised DCM xi_R / h_R."""
        return lip.normalised_dcm(x, xd, self.omega_r, self.h_r)
