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
    # Foxglove channels next to the recorded messages (/tf, /scene, /robot_model, /plot/**,
    # common/foxglove_view.py); false records the messages only
    foxglove: bool = True
    # /tf and /scene at most this often (sim time; 0: with every RobotState); the /plot/**
    # fields follow record.every
    scene_hz: float = 100.0


@dataclass
class RecorderConfig(ServiceConfig):
    recorder: RecorderTable = field(default_factory=RecorderTable)
