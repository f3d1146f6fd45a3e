"""The human side's messages: the pilot as the HMI measures it, the force sent back."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from common.messages.codec import Message
from common.messages.layout import bool_array, float_array, message_type


class HapticFlags:
    ESTOP = 1 << 0
    STALE = 1 << 1
    FAULT = 1 << 2
    SHUTDOWN = 1 << 3


@message_type
class HumanState(Message):
    """The pilot, as the HMI measures it (HMI frame, metres, seconds)."""

    KIND: ClassVar[str] = "HumanState"

    com_pos: np.ndarray = float_array(2)  # x (sagittal, along the HMI), y (frontal)
    com_vel: np.ndarray = float_array(2)
    cop: np.ndarray = float_array(2)
    torso_rpy: np.ndarray = float_array(3)
    foot_pos: np.ndarray = float_array(2, 3)  # rows LEFT, RIGHT
    foot_vel: np.ndarray = float_array(2, 3)
    wrench: np.ndarray = float_array(6)  # force plate: fx, fy, fz, mx, my, mz
    contact: np.ndarray = bool_array(2)  # LEFT, RIGHT foot on the ground
    source_seq: int = 0  # the cRIO packet's own sequence number
    crio_time: float = 0.0


@message_type
class HapticCommand(Message):
    """Force to apply on the pilot's torso [N] (x sagittal, y frontal)."""

    KIND: ClassVar[str] = "HapticCommand"

    force: np.ndarray = float_array(2)
    limits: np.ndarray = float_array(2)
    flags: int = 0  # HapticFlags
