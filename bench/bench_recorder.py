"""The recorder core's rate: 1 kHz ticks of recorded messages per second it can write.

One tick is what a full-rate recording (``--set all.record.every=1``) brings each ms:
RobotState, MotorCommand, ControllerStatus, Reference, HumanState and two HapticCommands.
The SessionWriter (decode, JSON, Foxglove channels, zstd MCAP) writes them to memory, with
and without the Foxglove channels; the default record.every = 10 needs 100 ticks/s.
"""

from __future__ import annotations

import io
import time

import numpy as np

from bench import Row
from common.config import ServiceConfig
from common.keys import Keys
from common.messages import (
    ControllerStatus,
    HapticCommand,
    HumanState,
    MotorCommand,
    Reference,
    RobotState,
)
from common.robot import load_robot
from services.recorder.writer import SessionWriter


def tick_payloads(keys: Keys, tick: int, rng: np.random.Generator) -> list[tuple[str, bytes]]:
    """One tick's recording copies (keys as the recorder receives them)."""
    t = tick * 1e-3
    qpos = load_robot().stand_qpos + np.r_[np.zeros(7), rng.normal(0, 0.05, 10)]
    msgs = [
        (keys.robot_state, RobotState(tick=tick, t=t, qpos=qpos, qvel=rng.normal(size=16),
                                      contact_force=np.tile([1.0, 0.0, 40.0], (4, 1)),
                                      com_pos=[0.0, 0.0, 0.6],
                                      foot_quat=np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))),
        (keys.motor_command, MotorCommand(tick=tick, t=t, torque=rng.normal(size=10))),
        (keys.controller_status, ControllerStatus(tick=tick, t=t)),
        (keys.reference, Reference(tick=tick, t=t, foothold=[0.1, 0.1])),
        (keys.human_state, HumanState(tick=tick, t=t, foot_pos=rng.normal(size=(2, 3)))),
        (keys.haptic, HapticCommand(tick=tick, t=t, force=[3.0, 1.0])),
        (keys.haptic_sent, HapticCommand(tick=tick, t=t, force=[3.0, 1.0])),
    ]  # fmt: skip
    return [(keys.rec(k), m.to_bytes()) for k, m in msgs]


def ticks_per_s(foxglove: bool, ticks: int = 2000, scene_hz: float = 100.0) -> tuple[float, int]:
    """(ticks/s, bytes per tick) of a SessionWriter over ``ticks`` synthetic ticks."""
    cfg = ServiceConfig()
    keys = Keys(cfg.robot)
    rng = np.random.default_rng(0)
    payloads = [tick_payloads(keys, k, rng) for k in range(ticks)]
    out = io.BytesIO()
    writer = SessionWriter(out, cfg, foxglove=foxglove, scene_hz=scene_hz)
    t0 = time.perf_counter()
    for tick in payloads:
        for key, payload in tick:
            writer.write(key, payload)
    writer.finish()
    elapsed = time.perf_counter() - t0
    return ticks / elapsed, out.tell() // ticks


def run() -> list[Row]:
    rows: list[Row] = []
    for foxglove, scene_hz, label in (
        (False, 0.0, "foxglove off"),
        (True, 100.0, "foxglove on, scene 100 Hz"),
        (True, 0.0, "foxglove on, scene 1 kHz"),
    ):
        rate, size = ticks_per_s(foxglove, scene_hz=scene_hz)
        rows.append(
            {
                "name": f"recorder core, full rate, {label}",
                "p50": rate,
                "p99": rate,
                "unit": "ticks/s",
                "n": 2000,
                "target": ">= 1000 ticks/s (record.every = 1)",
                "note": f"{size} B/tick",
            }
        )
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
