"""The motor model between a MotorCommand and the MuJoCo actuators.

Commanded output torques are limited per motor by the torque-speed line of common/robot.py
(|tau| <= clip(15 - 0.358 |omega|, 0, 17.2)); non-finite values become zero and are counted,
so nothing non-finite reaches the physics. The safe state (e-stop, DAMPING commands, stale
commands) is joint damping produced by the motors themselves: tau_m = J_MJ^T (-c qd_j), limited
like any other command.

This runs every 1 ms tick on 10 motors, where a numpy call costs far more than its arithmetic
(and more again when the tick starts with cold caches): the limits work on plain floats, with
the same operations as the numpy formulation, so the torques are the same to the bit.
"""

from __future__ import annotations

import math

import numpy as np

from common.robot import J_MJ_T, torque_speed_limits

_isfinite = math.isfinite


def _clip(x: float, lim: float) -> float:
    """np.clip(x, -lim, lim) for one float: numpy's min(max(x, lo), hi), NaN kept."""
    if x == x:  # not NaN
        x = x if x > -lim else -lim
        if x == x:  # -lim was not NaN
            x = x if x < lim else lim
    return x


def _zero_nonfinite(tau: list[float]) -> list[float]:
    return [t if _isfinite(t) else 0.0 for t in tau]


class MotorModel:
    def __init__(self, n: int = 10) -> None:
        self.limit = np.zeros(n)  # the limits of the last call
        self.torque = np.zeros(n)  # the torques of the last call (what the motors gave)
        self._tau_j = np.zeros(n)
        self.nonfinite = 0  # commands with a non-finite entry (zeroed)
        self.saturated = 0  # calls where at least one motor hit its limit

    def apply(self, command: np.ndarray, motor_vel: np.ndarray) -> np.ndarray:
        """Limit ``command`` (10,) at motor speeds ``motor_vel`` (10,); returns self.torque."""
        tau = np.asarray(command, dtype=float).tolist()
        if not all(map(_isfinite, tau)):
            self.nonfinite += 1
            tau = _zero_nonfinite(tau)
        return self._limit(tau, motor_vel)

    def damping(self, joint_vel: np.ndarray, motor_vel: np.ndarray, c: float) -> np.ndarray:
        """Joint damping -c qd_j through the transmission (tau_m = J_MJ^T tau_j), limited."""
        np.multiply(joint_vel, -c, out=self._tau_j)
        np.dot(J_MJ_T, self._tau_j, out=self.torque)
        tau = self.torque.tolist()
        if not all(map(_isfinite, tau)):
            tau = _zero_nonfinite(tau)
        return self._limit(tau, motor_vel)

    def zero(self) -> np.ndarray:
        self.torque.fill(0.0)
        return self.torque

    def _limit(self, tau: list[float], motor_vel: np.ndarray) -> np.ndarray:
        """Clip finite torques to the limits at ``motor_vel``; store and return them."""
        lim = torque_speed_limits(motor_vel.tolist())
        for t, lm in zip(tau, lim, strict=True):
            if abs(t) > lm:
                self.saturated += 1
                tau = list(map(_clip, tau, lim))
                break
        self.torque[:] = tau
        self.limit[:] = lim
        return self.torque
