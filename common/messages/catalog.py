"""Every message type by kind, for code that handles any message (recorder, tools)."""

from __future__ import annotations

from typing import Any

import numpy as np

from common.messages.codec import SCHEMA_VERSION, DecodeError, Message, unpack
from common.messages.control_plane import Event, Health
from common.messages.human import HapticCommand, HumanState
from common.messages.robot import ControllerStatus, MotorCommand, Reference, RobotState

MESSAGE_TYPES: tuple[type[Message], ...] = (
    HumanState,
    HapticCommand,
    Reference,
    RobotState,
    MotorCommand,
    ControllerStatus,
    Event,
    Health,
)
BY_KIND: dict[str, type[Message]] = {cls.KIND: cls for cls in MESSAGE_TYPES}


def decode_any(payload: bytes | bytearray | memoryview) -> Message:
    """Decode a message whose type is not known in advance (recorder, tools)."""
    wire = unpack("message", payload)
    kind = wire[1] if type(wire) is list and len(wire) > 1 else None
    cls = BY_KIND.get(kind) if type(kind) is str else None
    if cls is None:
        if type(wire) is dict:  # another schema version's map
            raise DecodeError(f"schema version {wire.get('v')!r}, expected {SCHEMA_VERSION}")
        raise DecodeError(f"unknown message kind {kind!r}")
    return cls._from_wire(wire)


def to_jsonable(msg: Message) -> dict[str, Any]:
    """Plain-JSON view of a message (arrays become nested lists)."""
    out: dict[str, Any] = {"k": msg.KIND}
    for name in msg._LAYOUT.fields:
        value = getattr(msg, name)
        out[name] = value.tolist() if isinstance(value, np.ndarray) else value
    return out
