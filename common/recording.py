"""The recording format: MCAP, each message as JSON with a JSON schema on its original topic.

Written by services/recorder, next to the Foxglove channels of common/foxglove_view.py
(which the readers here skip); read by telelocomotion.load_run, the report, the video
renderer and tests. Time base: log_time is sim time (the message's t), publish_time the
recorder's wall-clock receive time. Reading tolerates a truncated file (a killed
recorder): everything up to the last complete chunk is returned.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from common.messages import BY_KIND, Message

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"


def sim_time_ns(t: float) -> int:
    """MCAP times are unsigned: a message stamped before its clock began (t < 0, e.g. the
    reference before the robot's time is known) is recorded at 0, its own t kept in data."""
    return int(t * 1e9) if t > 0.0 else 0


_SCALAR_SCHEMA = {
    "int": {"type": "integer"},
    "float": {"type": "number"},
    "bool": {"type": "boolean"},
    "str": {"type": "string"},
    "dict": {"type": "object"},
}


def json_schema(cls: type[Message]) -> dict[str, Any]:
    props: dict[str, Any] = {"k": {"type": "string", "const": cls.KIND}}
    for f in dataclasses.fields(cls):
        shape = f.metadata.get("shape")
        if shape is None:
            props[f.name] = _SCALAR_SCHEMA[str(f.type).split("[")[0]]
            continue
        item: dict[str, Any] = {"type": "boolean" if f.metadata["dtype"].kind == "b" else "number"}
        for n in reversed(shape):
            item = {"type": "array", "items": item, "minItems": n, "maxItems": n}
        props[f.name] = item
    return {
        "title": cls.KIND,
        "type": "object",
        "properties": props,
        "required": sorted(props),
    }


@dataclasses.dataclass(frozen=True)
class Record:
    topic: str
    kind: str
    log_time_ns: int  # sim time
    recv_ns: int  # the recorder's wall clock
    data: dict[str, Any]


def read_records(path: str | Path) -> Iterator[Record]:
    """Every recorded message (a kind of common.messages) in file order, not the Foxglove
    channels; stops quietly at a truncated end."""
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as fh:
        reader = StreamReader(fh, skip_magic=False, emit_chunks=False)
        records = reader.records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception:  # a truncated chunk or record at the end of a killed recording
                return
            name = type(rec).__name__
            if name == "Schema":
                schemas[rec.id] = rec.name
            elif name == "Channel":
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
            elif name == "Message":
                topic, kind = channels.get(rec.channel_id, ("", ""))
                if kind not in BY_KIND:
                    continue
                try:
                    data = json.loads(rec.data)
                except ValueError:
                    continue
                yield Record(topic, kind, rec.log_time, rec.publish_time, data)


def load_by_kind(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Messages grouped by kind (HumanState, RobotState, ...), each a JSON dict.

    Each dict also holds ``_recv_ns``, the recorder's wall-clock receive time, and
    ``_topic``, the key it was published on.
    """
    out: dict[str, list[dict[str, Any]]] = {kind: [] for kind in BY_KIND}
    for rec in read_records(path):
        rec.data["_recv_ns"] = rec.recv_ns
        rec.data["_topic"] = rec.topic
        out.setdefault(rec.kind, []).append(rec.data)
    return out
