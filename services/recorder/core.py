"""What the recorder keeps and how it looks: pure (no I/O)."""

from __future__ import annotations

from dataclasses import dataclass

import orjson

from common.keys import Keys
from common.messages import DecodeError, Message, decode_any, to_jsonable
from common.recording import sim_time_ns


def subscriptions(keys: Keys) -> tuple[str, ...]:
    """Events, the e-stop and health whole; the 1 kHz streams through their recording copies."""
    return (keys.events, keys.estop, keys.health("*"), keys.rec("**"))


@dataclass(frozen=True)
class Converted:
    topic: str
    kind: str
    data: bytes
    log_time_ns: int  # sim time (the message's t), the recording's one time base
    msg: Message


def convert(keys: Keys, key: str, payload: bytes) -> Converted:
    """A wire message as recorded JSON, on its original topic. Raises DecodeError."""
    msg: Message = decode_any(payload)
    data = orjson.dumps(to_jsonable(msg))  # 30x faster than json.dumps on these arrays
    return Converted(keys.unrec(key), msg.KIND, data, sim_time_ns(msg.t), msg)


__all__ = ["Converted", "DecodeError", "convert", "subscriptions"]


TIME_BASE = {
    "log_time": "sim time: the message's t in ns (t < 0 recorded at 0); Foxglove's clock "
    "reads 1970-01-01 00:00:00 + sim seconds",
    "publish_time": "the recorder's wall-clock receive time, ns since the Unix epoch",
    "tick": "the 1 kHz step number in each message (t = tick * 0.001 s)",
}
