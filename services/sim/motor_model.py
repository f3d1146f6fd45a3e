"""The motor model between a MotorCommand and the MuJoCo actuators (pure numpy, preallocated).

Commanded output torques are limited per motor by the torque-speed line of common/robot.py
(|tau| <= clip(15 - 0.358 |omega|, 0, 17.2)); non-finite values become zero and are counted,
so nothing non-finite reaches the physics. The safe state (e-stop, DAMPING commands, stale
commands) is joint damping produced by the motors themselves: tau_m = J_MJ^T (-c qd_j), limited
like any other command.
"""

from __future__ import annotations

import numpy as np

from common.robot import J_MJ_T, torque_speed_limit


class MotorModel:
    def __init__(self, n: int = 10) -> None:
        self.limit = np.zeros(n)
        self.torque = np.zeros(n)  # the torques of the last call (what the motors gave)
        self._tau_j = np.zeros(n)
        self.nonfinite = 0  # commands with a non-finite entry (zeroed)
        self.saturated = 0  # calls where at least one motor hit its limit

    def apply(self, command: np.ndarray, motor_vel: np.ndarray) -> np.ndarray:
        """Limit ``command`` (10,) at motor speeds ``motor_vel`` (10,); returns self.torque."""
        tau = self.torque
        np.copyto(tau, command)
        finite = np.isfinite(tau)
        if not finite.all():
            self.nonfinite += 1
            tau[~finite] = 0.0
        return self._limit(motor_vel)

    def damping(self, joint_vel: np.ndarray, motor_vel: np.ndarray, c: float) -> np.ndarray:
        """Joint damping -c qd_j through the transmission (tau_m = J_MJ^T tau_j), limited."""
        np.multiply(joint_vel, -c, out=self._tau_j)
        np.dot(J_MJ_T, self._tau_j, out=self.torque)
        self.torque[~np.isfinite(self.torque)] = 0.0
        return self._limit(motor_vel)

    def zero(self) -> np.ndarray:
        self.torque[:] = 0.0
        return self.torque

    def _limit(self, motor_vel: np.ndarray) -> np.ndarray:
        lim = torque_speed_limit(motor_vel, out=self.limit)
        tau = self.torque
        if (np.abs(tau) > lim).any():
            self.saturated += 1
            np.clip(tau, -lim, lim, out=tau)
        return tau
