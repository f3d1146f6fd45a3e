"""Recorder node: writes the session to an MCAP file.

It subscribes to events, health and the publishers' recording copies of the 1 kHz streams
(tele/{robot}/rec/**, see common/node.py) and records each on its original topic.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from common.messages import BY_KIND, DecodeError
from common.node import Node, Subscription
from common.recording import MESSAGE_ENCODING, SCHEMA_ENCODING, json_schema
from services.recorder.config import RecorderConfig
from services.recorder.core import convert, subscriptions

STOP_DRAIN_S = 1.0  # at most this long writing the backlog at stop (Node.main joins 1.5 s)


class _FlushingFile:
    """A file that flushes after every write, so each finished MCAP chunk is on disk."""

    def __init__(self, path: Path) -> None:
        self._fh = path.open("wb")

    def write(self, data: bytes) -> int:
        n = self._fh.write(data)
        self._fh.flush()
        return n

    def tell(self) -> int:
        return self._fh.tell()

    def close(self) -> None:
        self._fh.close()


class RecorderNode(Node):
    SERVICE = "recorder"

    def __init__(self, cfg: RecorderConfig, session=None, bus=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        rc = cfg.recorder
        self.path = Path(rc.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _FlushingFile(self.path)
        compression = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }.get(rc.compression)
        if compression is None:
            raise ValueError(
                f"recorder.compression {rc.compression!r}: allowed values: zstd, lz4, none"
            )
        self.writer = Writer(self._file, chunk_size=rc.chunk_kib * 1024, compression=compression)
        self.writer.start(profile="", library="telelocomotion recorder")
        self._schema_ids = {
            kind: self.writer.register_schema(
                name=kind, encoding=SCHEMA_ENCODING, data=json.dumps(json_schema(cls)).encode()
            )
            for kind, cls in BY_KIND.items()
        }
        self._channels: dict[tuple[str, str], int] = {}
        self.subs = [
            Subscription(self.session, key, capacity=65536) for key in subscriptions(self.keys)
        ]
        self.written = 0

    def _channel(self, topic: str, kind: str) -> int:
        cid = self._channels.get((topic, kind))
        if cid is None:
            cid = self.writer.register_channel(
                topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=self._schema_ids[kind]
            )
            self._channels[(topic, kind)] = cid
        return cid

    def _write_pending(self) -> int:
        n = 0
        for key, payload in (item for sub in self.subs for item in sub.drain_raw()):
            n += 1
            if not payload:
                continue
            try:
                rec = convert(self.keys, key, payload)
            except DecodeError:
                self.count("rejected")
                continue
            self.writer.add_message(
                self._channel(rec.topic, rec.kind),
                log_time=time.time_ns(),
                data=rec.data,
                publish_time=rec.publish_time_ns,
            )
            self.written += 1
        return n

    def loop(self) -> None:
        self.set_state("active")
        while not self.stopping.is_set():
            t0 = time.perf_counter()
            n = self._write_pending()
            if n:
                self.record_tick(time.perf_counter() - t0)
            self.process_control()
            if n < 100:
                self.stopping.wait(0.005)

    def handle_control(self, op: str, args: dict) -> dict:
        if op == "flush":
            self._write_pending()
            return {"written": self.written}
        raise ValueError(f"unknown op {op!r}; allowed: status, flush")

    def on_stop(self) -> None:
        # What is still on its way (a recorder behind a 1 kHz stack has a backlog in
        # flight) is written too: drain until the inputs stay quiet, within Node.main's
        # join time.
        end = time.monotonic() + STOP_DRAIN_S
        quiet = 0
        while quiet < 2 and time.monotonic() < end:
            quiet = quiet + 1 if self._write_pending() == 0 else 0
            if quiet:
                time.sleep(0.02)
        for sub in self.subs:
            sub.undeclare()
        self.writer.finish()
        self._file.close()
