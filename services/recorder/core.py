"""What to record and how it looks: pure (no I/O)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from common.keys import Keys
from common.messages import BY_KIND, DecodeError, Message, decode_any, to_jsonable


@dataclass
class RecordPolicy:
    """Decimates the 1 kHz streams; keeps every event and health sample."""

    keys: Keys
    decimate: int = 5
    _counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.decimate < 1:
            raise ValueError(f"recorder.decimate must be >= 1, got {self.decimate}")
        k = self.keys
        self.control_keys = {
            k.human_state,
            k.haptic,
            k.reference,
            k.robot_state,
            k.motor_command,
            k.controller_status,
        }

    def keep(self, key: str) -> bool:
        if key not in self.control_keys:
            return True
        n = self._counts.get(key, 0)
        self._counts[key] = n + 1
        return n % self.decimate == 0


@dataclass(frozen=True)
class Converted:
    topic: str
    kind: str
    data: bytes
    publish_time_ns: int


def convert(key: str, payload: bytes) -> Converted:
    """A wire message as recorded JSON. Raises DecodeError for anything else."""
    msg: Message = decode_any(payload)
    data = json.dumps(to_jsonable(msg), separators=(",", ":")).encode()
    return Converted(topic=key, kind=msg.KIND, data=data, publish_time_ns=int(msg.t * 1e9))


KINDS = tuple(BY_KIND)
__all__ = ["KINDS", "Converted", "DecodeError", "RecordPolicy", "convert"]
