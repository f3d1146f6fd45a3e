"""What the recorder keeps and how it looks: pure (no I/O)."""

from __future__ import annotations

from dataclasses import dataclass

import orjson

from common.keys import Keys
from common.messages import DecodeError, Message, decode_any, to_jsonable


def subscriptions(keys: Keys) -> tuple[str, ...]:
    """Events, the e-stop and health whole; the 1 kHz streams through their recording copies."""
    return (keys.events, keys.estop, keys.health("*"), keys.rec("**"))


@dataclass(frozen=True)
class Converted:
    topic: str
    kind: str
    data: bytes
    publish_time_ns: int


def convert(keys: Keys, key: str, payload: bytes) -> Converted:
    """A wire message as recorded JSON, on its original topic. Raises DecodeError."""
    msg: Message = decode_any(payload)
    data = orjson.dumps(to_jsonable(msg))  # 30x faster than json.dumps on these arrays
    # MCAP times are unsigned: a message stamped before its clock began (t < 0, e.g. the
    # reference before the robot's time is known) is recorded at 0, its own t kept in data
    publish = int(msg.t * 1e9) if msg.t > 0.0 else 0
    return Converted(topic=keys.unrec(key), kind=msg.KIND, data=data, publish_time_ns=publish)


__all__ = ["Converted", "DecodeError", "convert", "subscriptions"]
