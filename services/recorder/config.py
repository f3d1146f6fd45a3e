from __future__ import annotations

from dataclasses import dataclass, field

from common.config import ServiceConfig


@dataclass
class RecorderTable:
    path: str = "runs/session.mcap"
    # Keep one in `decimate` samples of each 1 kHz stream (events and health: all).
    # 5 -> 200 Hz, enough for the report and video; 1 keeps everything.
    decimate: int = 5
    chunk_kib: int = 256  # a killed recorder loses at most one chunk
    compression: str = "zstd"


@dataclass
class RecorderConfig(ServiceConfig):
    recorder: RecorderTable = field(default_factory=RecorderTable)
