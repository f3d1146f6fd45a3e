"""Every message that crosses Zenoh (DESIGN section 4), and its one codec.

- ``layout``: the wire layout of a message class, computed once when it is declared;
- ``codec``: ``Message``, the base class, its encoding and its checked decoding;
- ``indices``: the side, contact point and joint orders of every message array;
- ``human``: the human side's messages (HumanState, HapticCommand);
- ``robot``: the robot side's (Reference, RobotState, MotorCommand, ControllerStatus);
- ``control_plane``: Event and Health;
- ``catalog``: every type by kind, ``decode_any`` and ``to_jsonable``.

The names below are the package's API: code imports them from ``common.messages``.
"""

from common.messages.catalog import BY_KIND, MESSAGE_TYPES, decode_any, to_jsonable
from common.messages.codec import SCHEMA_VERSION, DecodeError, Message
from common.messages.control_plane import EVENT_KINDS, HEALTH_STATES, Event, Health
from common.messages.human import HapticCommand, HapticFlags, HumanState
from common.messages.indices import CONTACT_POINTS, LEFT, NQ, NU, NV, RIGHT, SIDES
from common.messages.robot import (
    ControllerStatus,
    ControlMode,
    MotorCommand,
    Phase,
    Reference,
    ReferenceFlags,
    RobotState,
)

__all__ = [
    "BY_KIND",
    "CONTACT_POINTS",
    "EVENT_KINDS",
    "HEALTH_STATES",
    "LEFT",
    "MESSAGE_TYPES",
    "NQ",
    "NU",
    "NV",
    "RIGHT",
    "SCHEMA_VERSION",
    "SIDES",
    "ControlMode",
    "ControllerStatus",
    "DecodeError",
    "Event",
    "HapticCommand",
    "HapticFlags",
    "Health",
    "HumanState",
    "Message",
    "MotorCommand",
    "Phase",
    "Reference",
    "ReferenceFlags",
    "RobotState",
    "decode_any",
    "to_jsonable",
]
