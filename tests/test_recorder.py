"""Recorder: MCAP with JSON schemas, decimation, and a readable file after SIGKILL."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from common.config import RecordConfig, ServiceConfig
from common.messages import BY_KIND, Event, RobotState
from common.recording import load_by_kind, read_records
from common.runtime.client import LivelinessWatch, declare_publisher
from common.runtime.node import Node
from services.recorder.config import RecorderConfig, RecorderTable
from services.recorder.node import RecorderNode
from tests.conftest import wait_until

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]


def _wait(pred, timeout: float = 10.0) -> bool:
    return wait_until(pred, timeout)


def test_records_json_with_schemas_and_decimates(make_cfg, tmp_path) -> None:
    path = tmp_path / "s.mcap"
    cfg = make_cfg(RecorderConfig)
    cfg = dataclasses.replace(cfg, recorder=RecorderTable(path=str(path)))
    rec = RecorderNode(cfg)
    rec.start()
    src_cfg = make_cfg(ServiceConfig)
    src = Node("src", dataclasses.replace(src_cfg, record=RecordConfig(every=4)))
    try:
        watch = LivelinessWatch(src.session, src.keys)
        assert _wait(lambda: "recorder" in watch.update())
        watch.undeclare()
        time.sleep(0.5)
        state_pub = src.publisher(src.keys.robot_state, qos="control")
        for k in range(100):
            state_pub.put(RobotState(tick=k, t=k * 1e-3, qpos=np.full(17, k * 0.01)))
            time.sleep(0.0005)
        src.event("touchdown", tick=42, side=1)
        declare_publisher(src.session, src.keys.rec(src.keys.robot_state)).put_bytes(b"garbage")
        time.sleep(0.5)
    finally:
        rec.stop()
        assert rec.join(5.0)
        src.close()
    by_kind = load_by_kind(path)
    from mcap.reader import make_reader as _mr

    with path.open("rb") as fh:
        topics = {c.topic for c in _mr(fh).get_summary().channels.values()}
    assert "tele/tello/robot/state" in topics  # recorded on the original topic
    ticks = [m["tick"] for m in by_kind["RobotState"]]
    assert ticks == list(range(0, 100, 4))
    assert by_kind["RobotState"][1]["qpos"][0] == 0.04
    assert any(e["kind"] == "touchdown" and e["payload"]["side"] == 1 for e in by_kind["Event"])
    assert rec.counters["rejected"] == 1
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        recorded = {s.id: s for s in summary.schemas.values() if s.name in BY_KIND}
        schemas = {s.name: json.loads(s.data) for s in recorded.values()}
        assert {s.encoding for s in recorded.values()} == {"jsonschema"}
        encodings = {
            c.message_encoding for c in summary.channels.values() if c.schema_id in recorded
        }
        assert encodings == {"json"}  # the Foxglove channels are protobuf (test_foxglove.py)
    schema = schemas["RobotState"]
    sample = by_kind["RobotState"][0]
    assert set(schema["required"]) == set(sample) - {"_recv_ns", "_topic"}
    assert schema["properties"]["qpos"]["minItems"] == 17


def test_killed_recorder_leaves_a_readable_file(router_endpoint, tmp_path, make_cfg) -> None:
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.recorder",
            "--connect",
            router_endpoint,
            "--set",
            f'recorder.path="{path}"',
            "--set",
            "record.every=1",
            "--set",
            "recorder.chunk_kib=16",
        ],
        cwd=ROOT,
        env=env,
    )
    src = Node("src", make_cfg(ServiceConfig))
    try:
        watch = LivelinessWatch(src.session, src.keys)
        assert _wait(lambda: "recorder" in watch.update(), 15.0)
        watch.undeclare()
        time.sleep(0.5)
        pub = declare_publisher(src.session, src.keys.events, "event")
        for k in range(3000):
            pub.put(Event(tick=k, kind="info", payload={"k": k, "pad": "x" * 50}))
            if k % 100 == 0:
                time.sleep(0.01)
        time.sleep(1.0)
        proc.kill()
        proc.wait(5)
    finally:
        if proc.poll() is None:
            proc.kill()
        src.close()
    got = [
        r.data["tick"] for r in read_records(path) if r.kind == "Event" and r.data["kind"] == "info"
    ]
    assert len(got) > 1000, len(got)  # everything up to the last complete chunk
    assert got == sorted(got)


def test_a_message_stamped_before_its_clock_is_recorded_at_zero() -> None:
    from common.keys import Keys
    from common.messages import HapticCommand
    from services.recorder.core import convert

    keys = Keys("tello")
    rec = convert(keys, keys.haptic, HapticCommand(tick=-1, t=-0.001).to_bytes())
    assert rec.log_time_ns == 0 and b'"t":-0.001' in rec.data
