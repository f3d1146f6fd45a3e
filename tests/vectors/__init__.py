"""The samples behind the hex test vectors of docs/protocol.md (the .hex files here).

Every value is exactly representable in float32, so a round trip is bit-exact.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.hmi_wire import HapticReply, HmiSample

VECTORS = Path(__file__).parent


def state_sample(codec: str) -> HmiSample:
    s = HmiSample(
        time=1.234 if codec == "tele-v1" else 1.25,
        seq=1234 if codec == "tele-v1" else None,
        com_pos=np.array([0.125, -0.0625]),
        com_vel=np.array([0.5, 0.25]),
        cop=np.array([0.09375, -0.03125]),
        torso_rpy=np.array([0.015625, -0.03125, 0.0]),
        foot_pos=np.array([[0.03125, 0.09375, 0.0], [-0.03125, -0.09375, 0.0625]]),
        foot_vel=np.array([[0.0, 0.0, 0.0], [0.25, 0.0, 0.5]]),
        wrench=(
            np.array([1.5, -2.0, 745.5, 0.25, -0.5, 0.0]) if codec == "tele-v1" else np.zeros(6)
        ),
        contact=(True, False) if codec == "tele-v1" else None,
    )
    if codec == "tello-hmi":
        s.rotation = np.eye(3)
        s.arms = np.array([0.5, -0.25, 0.125, 0.0, -0.5, 0.25, -0.125, 0.0])
        s.dsp_trigger = 0.0
    return s


def haptic_reply() -> HapticReply:
    return HapticReply(
        seq=1234,
        time=1.234,
        force=np.array([12.5, -40.0]),
        limits=np.array([120.0, 80.0]),
        flags=0,
    )


def read_vector(name: str) -> bytes:
    """A .hex file: hex digits, whitespace ignored, '#' starts a comment."""
    text = (VECTORS / f"{name}.hex").read_text()
    digits = "".join(line.split("#", 1)[0] for line in text.splitlines())
    return bytes.fromhex("".join(digits.split()))
