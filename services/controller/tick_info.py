"""What a controller tick did (TickInfo, for ControllerStatus and tests), and the safe
damping command it falls back to (a fault, a bad state or reference, a failed QP)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.messages import ControllerStatus, ControlMode, MotorCommand, RobotState
from common.robot import torque_speed_limit
from services.controller.force_distribution_qp import N_VARS

QP_SOLVED, QP_REUSED, QP_FAILED = 0, 1, 2


@dataclass
class TickInfo:
    """What the last tick did (for tests and the status message)."""

    f: np.ndarray = field(default_factory=lambda: np.zeros(N_VARS))
    wrench_desired: np.ndarray = field(default_factory=lambda: np.zeros(6))
    wrench_achieved: np.ndarray = field(default_factory=lambda: np.zeros(6))
    tau_joint: np.ndarray = field(default_factory=lambda: np.zeros(10))
    tau_motor: np.ndarray = field(default_factory=lambda: np.zeros(10))
    motor_limit: np.ndarray = field(default_factory=lambda: np.zeros(10))
    fz_ub: np.ndarray = field(default_factory=lambda: np.zeros(4))
    swing_target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    qp_status: int = QP_SOLVED
    qp_iterations: int = 0
    qp_solve_time: float = 0.0
    safe: bool = False
    wrench_pd: np.ndarray = field(default_factory=lambda: np.zeros(6))  # Eq. 10, unprojected
    cop_desired: tuple[float, float] = (0.0, 0.0)
    cop: tuple[float, float] = (0.0, 0.0)
    balance_saturated: bool = False
    foothold_shift: tuple[float, float] = (0.0, 0.0)


def damping_command(
    robot: RobotState, tick: int, dt: float, seq: int, J_MJ_inv: np.ndarray, dof_idx: Any,
    kd: float, info: TickInfo,
) -> tuple[MotorCommand, ControllerStatus]:  # fmt: skip
    """tau_m = -kd * motor speed, within the motors' torque-speed limits (the sim also
    damps in DAMPING mode)."""
    qv = robot.qvel
    tau_m = np.zeros(10)
    if np.isfinite(qv).all():
        qd_m = J_MJ_inv @ np.asarray(qv)[np.asarray(dof_idx)]
        tau_m = -kd * qd_m
        lim = torque_speed_limit(qd_m)
        np.clip(tau_m, -lim, lim, out=tau_m)
    if not np.isfinite(tau_m).all():
        tau_m = np.zeros(10)
    info.safe = True
    info.tau_motor = tau_m
    cmd = MotorCommand(seq=seq, tick=tick, t=tick * dt, torque=tau_m, state_tick=robot.tick,
                       mode=ControlMode.DAMPING)  # fmt: skip
    status = ControllerStatus(seq=seq, tick=tick, t=tick * dt, qp_status=QP_FAILED, state="fault")
    return cmd, status
