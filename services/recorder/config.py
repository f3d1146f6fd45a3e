from __future__ import annotations

from dataclasses import dataclass, field

from common.config import ServiceConfig


@dataclass
class RecorderTable:
    path: str = "runs/session.mcap"
    # The 1 kHz streams arrive as the publishers' recording copies (tele/{robot}/rec/**,
    # one in `record.every` ticks, set in every service's config); events and health whole.
    chunk_kib: int = 256  # a killed recorder loses at most one chunk
    compression: str = "zstd"


@dataclass
class RecorderConfig(ServiceConfig):
    recorder: RecorderTable = field(default_factory=RecorderTable)
