from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.config import POSITIVE, ServiceConfig, check_table


@dataclass
class RecorderTable:
    path: str = "runs/session.mcap"
    # The 1 kHz streams arrive as the publishers' recording copies (tele/{robot}/rec/**,
    # one in `record.every` ticks, set in every service's config); events and health whole.
    chunk_kib: int = 256  # a killed recorder loses at most one chunk
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    # Foxglove channels next to the recorded messages (/tf, /scene, /robot_model, /plot/**,
    # common/foxglove_view.py); false records the messages only
    foxglove: bool = True
    # ... also in realtime. Off by default: the channels cost the recorder ~5 CPU-seconds a
    # minute on the HMI side's CPU, which the realtime stack already keeps ~90 % busy on a
    # 2-core machine (docs/results.md, "Long DSP, eleventh session"); `run --view` shows a
    # realtime run live instead
    foxglove_realtime: bool = False
    # /tf and /scene at most this often (sim time; 0: with every RobotState); the /plot/**
    # fields follow record.every
    scene_hz: float = 100.0

    def __post_init__(self) -> None:
        check_table(self, "recorder.", chunk_kib=POSITIVE, scene_hz=(0, None))

    def foxglove_now(self, mode: str) -> bool:
        """Whether a recorder in timing.mode ``mode`` writes the Foxglove channels."""
        return self.foxglove and (mode != "realtime" or self.foxglove_realtime)


@dataclass
class RecorderConfig(ServiceConfig):
    recorder: RecorderTable = field(default_factory=RecorderTable)
