"""The robot side's messages: the reference, the robot's state, its motor commands."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from common.messages.codec import Message
from common.messages.indices import LEFT, NQ, NU, NV
from common.messages.layout import bool_array, float_array, message_type


class Phase:
    """Walking phase in Reference (an int on the wire)."""

    DSP = 0
    SSP = 1


class ControlMode:
    """What a MotorCommand asks of the simulator's motors."""

    TORQUE = 0  # apply the torques
    DAMPING = 1  # safe state: joint damping only, torques ignored
    ZERO = 2  # motors off


class ReferenceFlags:
    STANDSTILL = 1 << 0  # pilot data stale: bringing the robot to rest
    PILOT_STALE = 1 << 1
    ROBOT_STALE = 1 << 2
    STANDBY = 1 << 3  # not engaged: the robot is held standing (DESIGN 5, engagement)


@message_type
class Reference(Message):
    """The robot 2D LIP reference for one tick, plus the HWR it came from (world frame)."""

    KIND: ClassVar[str] = "Reference"

    phase: int = Phase.DSP
    stance: int = LEFT  # stance side in SSP; in DSP the leading (newest) stance foot
    s: float = 0.0  # progress in the current phase, 0..1
    step_index: int = 0
    hwr_state: np.ndarray = float_array(2)  # HWR sagittal (x, xdot), relative to its stance foot
    hwr_target: np.ndarray = float_array(2)  # target pre-impact state x* (Eq. 4)
    com_pos: np.ndarray = float_array(3)  # desired robot CoM
    com_vel: np.ndarray = float_array(3)
    cop: np.ndarray = float_array(2)
    force_ff: np.ndarray = float_array(2)  # desired horizontal force on the robot CoM [N]
    torso_rpy: np.ndarray = float_array(3)
    foothold: np.ndarray = float_array(2)  # next swing-foot touchdown x, y
    t_ssp: float = 0.25
    t_dsp: float = 0.075
    z_cl: float = 0.06
    flags: int = 0  # ReferenceFlags


@message_type
class RobotState(Message):
    """The simulated robot after a physics step (world frame)."""

    KIND: ClassVar[str] = "RobotState"

    qpos: np.ndarray = float_array(NQ)
    qvel: np.ndarray = float_array(NV)
    motor_torque: np.ndarray = float_array(NU)  # applied at the motor output, after the motor model
    contact_force: np.ndarray = float_array(4, 3)  # CONTACT_POINTS order
    com_pos: np.ndarray = float_array(3)
    com_vel: np.ndarray = float_array(3)
    foot_pos: np.ndarray = float_array(2, 3)  # foot centres, rows LEFT, RIGHT
    foot_quat: np.ndarray = float_array(2, 4)  # w, x, y, z
    fallen: bool = False


@message_type
class MotorCommand(Message):
    """Ten motor torques [N m] at the motor output shaft (after the gearbox)."""

    KIND: ClassVar[str] = "MotorCommand"

    torque: np.ndarray = float_array(NU)
    state_tick: int = -1  # tick of the RobotState this answers
    mode: int = ControlMode.TORQUE


@message_type
class ControllerStatus(Message):
    KIND: ClassVar[str] = "ControllerStatus"

    qp_status: int = 0  # 0 solved, 1 reused last solution, 2 failed
    qp_iterations: int = 0
    qp_solve_time: float = 0.0  # seconds
    wrench_desired: np.ndarray = float_array(6)
    wrench_achieved: np.ndarray = float_array(6)
    contact_schedule: np.ndarray = bool_array(4)  # CONTACT_POINTS in the QP this tick
    tick_compute_time: float = 0.0  # seconds
    state: str = "stand"  # walking state machine
    # torso.law = "cop_limited": the CoP the torso PD's wrench needed and the one sent to
    # the QP (world x, y), and whether the wrench was projected (CoP clamped, force limited);
    # zeros and False with torso.law = "paper_pd" (nothing is projected)
    cop_desired: np.ndarray = float_array(2)
    cop: np.ndarray = float_array(2)
    balance_saturated: bool = False
    # recovery step: how far the controller moved the swing foothold from the Reference's
    # (world x, y; zero when it did not)
    foothold_shift: np.ndarray = float_array(2)
