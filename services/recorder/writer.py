"""The session file: recorded messages, their Foxglove channels, attachments and metadata.

Everything the recorder does with a message after Zenoh hands it over, so that its cost can
be measured without Zenoh (bench/bench_recorder.py) and the node only moves payloads.
Time base: every message's log_time is its sim time t, its publish_time the recorder's
wall-clock receive time.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from common.config import ServiceConfig
from common.foxglove_view import FoxgloveView
from common.keys import Keys
from common.messages import BY_KIND
from common.recording import MESSAGE_ENCODING, SCHEMA_ENCODING, json_schema
from common.robot import ROBOT_DIR, load_robot
from services.recorder.core import TIME_BASE, convert

COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
ATTACHMENTS = ("tello.xml", "scene.xml")  # the MJCF: scene.xml includes tello.xml


def run_metadata(folder: Path, cfg: ServiceConfig) -> dict[str, dict[str, str]]:
    """MCAP metadata (name -> string map): the time base and the recording's own settings,
    the launcher's run record (``run.json``: commit, seeds, command, ...) and each service's
    resolved config (``config/<service>.toml``) when the run folder holds them (the
    launcher writes both before it starts the services)."""
    out: dict[str, dict[str, str]] = {
        "time_base": dict(TIME_BASE),
        "recording": {
            "robot": cfg.robot,
            "record.every": str(cfg.record.every),
            "omega_robot": repr(cfg.omega_robot),
        },
    }
    run_json = folder / "run.json"
    if run_json.is_file():
        try:
            record = json.loads(run_json.read_text())
        except ValueError:
            record = {}
        out["run"] = {k: v if isinstance(v, str) else json.dumps(v) for k, v in record.items()}
    configs = sorted((folder / "config").glob("*.toml"))
    if configs:
        out["config"] = {p.stem: p.read_text() for p in configs}
    return out


class SessionWriter:
    """An MCAP writer for one session. ``write`` raises DecodeError on a bad payload."""

    def __init__(
        self,
        out: IO[Any],
        cfg: ServiceConfig,
        *,
        chunk_kib: int = 256,
        compression: str = "zstd",
        foxglove: bool = True,
        scene_hz: float = 100.0,
        run_folder: Path | None = None,
    ) -> None:
        if compression not in COMPRESSION:
            raise ValueError(
                f"recorder.compression {compression!r}: allowed values: {', '.join(COMPRESSION)}"
            )
        self.keys = Keys(cfg.robot)
        self.writer = Writer(out, chunk_size=chunk_kib * 1024, compression=COMPRESSION[compression])
        self.writer.start(profile="", library="telelocomotion recorder")
        self._schema_ids = {
            kind: self.writer.register_schema(
                name=kind, encoding=SCHEMA_ENCODING, data=json.dumps(json_schema(cls)).encode()
            )
            for kind, cls in BY_KIND.items()
        }
        self._encodings = dict.fromkeys(BY_KIND, MESSAGE_ENCODING)
        self._channels: dict[tuple[str, str], int] = {}
        self.view = (
            FoxgloveView(self.keys, load_robot(), cfg.omega_robot, scene_hz) if foxglove else None
        )
        self.written = 0
        # attachments and metadata first, so a killed recorder's file still has them
        for name in ATTACHMENTS:
            self.writer.add_attachment(
                create_time=time.time_ns(), log_time=0, name=name, media_type="application/xml",
                data=(ROBOT_DIR / name).read_bytes(),
            )  # fmt: skip
        if run_folder is not None:
            for name, data in run_metadata(run_folder, cfg).items():
                self.writer.add_metadata(name, data)
        if self.view is not None:
            for name, sd in self.view.schemas.items():
                self._schema_ids[name] = self.writer.register_schema(name, sd.encoding, sd.data)
                self._encodings[name] = sd.message_encoding
            model = self.view.model_scene()
            self._add(model.topic, model.schema, model.log_time_ns, model.data, time.time_ns())

    def _add(self, topic: str, schema: str, log_ns: int, data: bytes, recv_ns: int) -> None:
        cid = self._channels.get((topic, schema))
        if cid is None:
            cid = self.writer.register_channel(
                topic=topic,
                message_encoding=self._encodings[schema],
                schema_id=self._schema_ids[schema],
            )
            self._channels[(topic, schema)] = cid
        self.writer.add_message(cid, log_time=log_ns, data=data, publish_time=recv_ns)

    def write(self, key: str, payload: bytes) -> None:
        """Record one wire message received on ``key``, and what Foxglove shows of it."""
        rec = convert(self.keys, key, payload)
        received = time.time_ns()
        self._add(rec.topic, rec.kind, rec.log_time_ns, rec.data, received)
        self.written += 1
        if self.view is not None:
            for vm in self.view.update(rec.topic, rec.msg):
                self._add(vm.topic, vm.schema, vm.log_time_ns, vm.data, received)

    def finish(self) -> None:
        self.writer.finish()
