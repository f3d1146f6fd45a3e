"""Reading a recording the way a lab's tool would: the mcap reader, protobuf decoded from the
schemas in the file (google.protobuf, a dev dependency), JSON for the rest."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


@dataclass
class Mcap:
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)  # topic -> (log, msg)
    encodings: dict[str, tuple[str, str]] = field(default_factory=dict)  # topic -> (enc, schema)
    attachments: dict[str, bytes] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


def read_mcap(path: str | Path) -> Mcap:
    out = Mcap()
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None, f"{path}: no summary section (the recorder writes one on close)"
        classes = {}
        for sid, schema in summary.schemas.items():
            if schema.encoding == "protobuf":
                pool = descriptor_pool.DescriptorPool()
                for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                    pool.Add(fd)
                desc = pool.FindMessageTypeByName(schema.name)
                classes[sid] = message_factory.GetMessageClass(desc)
        for ch in summary.channels.values():
            out.encodings[ch.topic] = (ch.message_encoding, summary.schemas[ch.schema_id].name)
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            cls = classes.get(schema.id)
            value = cls.FromString(msg.data) if cls else json.loads(msg.data)
            out.messages.setdefault(channel.topic, []).append((msg.log_time, value))
        out.attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
        out.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return out
