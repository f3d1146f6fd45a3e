"""What the recorder keeps and how it looks: pure (no I/O)."""

from __future__ import annotations

from dataclasses import dataclass

import orjson

from common.keys import Keys
from common.messages import DecodeError, Message, decode_any, to_jsonable


def subscriptions(keys: Keys) -> tuple[str, ...]:
    """Events and health whole; the 1 kHz streams through their recording copies."""
    return (keys.events, keys.health("*"), keys.rec("**"))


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
    return Converted(
        topic=keys.unrec(key), kind=msg.KIND, data=data, publish_time_ns=int(msg.t * 1e9)
    )


__all__ = ["Converted", "DecodeError", "convert", "subscriptions"]
