"""Recorder node: writes the session to an MCAP file.

It subscribes to events, health and the publishers' recording copies of the 1 kHz streams
(tele/{robot}/rec/**, see common/runtime/publish.py) and hands each payload to a SessionWriter
(services/recorder/writer.py): the message on its original topic, plus what Foxglove shows
of it, the robot's MJCF as attachments and the run's record as metadata.
"""

from __future__ import annotations

import time
from pathlib import Path

from common.messages import DecodeError
from common.runtime.client import Subscription
from common.runtime.node import Node
from services.recorder.config import RecorderConfig
from services.recorder.core import subscriptions
from services.recorder.writer import SessionWriter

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
        try:
            self.session_writer = SessionWriter(
                self._file, cfg, chunk_kib=rc.chunk_kib, compression=rc.compression,
                foxglove=rc.foxglove_now(cfg.timing.mode), scene_hz=rc.scene_hz,
                run_folder=self.path.parent,
            )  # fmt: skip
        except ValueError:
            self._file.close()
            raise
        self.subs = [
            Subscription(self.session, key, capacity=65536) for key in subscriptions(self.keys)
        ]

    @property
    def written(self) -> int:
        return self.session_writer.written

    def _write_pending(self) -> int:
        n = 0
        for key, payload in (item for sub in self.subs for item in sub.drain_raw()):
            n += 1
            if not payload:
                continue
            try:
                self.session_writer.write(key, payload)
            except DecodeError:
                self.count("rejected")
        return n

    def wait_for_start(self) -> bool:
        return True  # what comes before the clocks start is recorded too

    def serve_once(self) -> None:
        t0 = time.perf_counter()
        n = self._write_pending()
        if n:
            self.record_tick(time.perf_counter() - t0)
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
        self.session_writer.finish()
        self._file.close()
