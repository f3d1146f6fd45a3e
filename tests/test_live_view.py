"""The live view (deploy/live_view.py) as a real process: a Foxglove WebSocket client connects,
subscribes to /tf and gets the robot's frames from recording copies published over Zenoh."""

from __future__ import annotations

import base64
import json
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

from common.keys import Keys
from common.messages import RobotState
from common.robot import load_robot
from common.runtime.client import declare_publisher
from common.runtime.session import open_session
from tests.conftest import free_port

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def _proto_class(channel: dict):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def _connect(url: str, deadline: float):
    while True:
        try:
            return connect(url, subprotocols=SUBPROTOCOLS, open_timeout=2.0)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


@pytest.mark.timeout(120)
def test_a_client_receives_the_robots_frames(zenoh_cfg, router_endpoint) -> None:
    port = free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.live_view", "--connect", router_endpoint,
         "--port", str(port)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    keys = Keys()
    qpos = load_robot().stand_qpos.copy()
    try:
        deadline = time.monotonic() + 60.0
        with (
            open_session(zenoh_cfg) as session,
            _connect(f"ws://127.0.0.1:{port}", deadline) as ws,
        ):
            pub = declare_publisher(session, keys.rec(keys.robot_state), "bulk")
            channels: dict[str, dict] = {}
            subscribed = None
            got = None
            tick = 0
            while got is None:
                assert time.monotonic() < deadline, f"no /tf; advertised {sorted(channels)}"
                tick += 10
                qpos[0] = tick * 1e-4  # the robot moves: each frame says where
                pub.put(RobotState(tick=tick, t=tick * 1e-3, qpos=qpos))
                try:
                    frame = ws.recv(timeout=0.05)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op.get("op") == "advertise":
                        channels.update({c["topic"]: c for c in op["channels"]})
                    if "/tf" in channels and subscribed is None:
                        subscribed = channels["/tf"]
                        sub = {"id": 1, "channelId": subscribed["id"]}
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [sub]}))
                elif frame[0] == 0x01 and subscribed is not None:  # message data
                    sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
                    assert sub_id == 1
                    got = (log_time, _proto_class(subscribed).FromString(frame[13:]))
            pub.undeclare()
        log_time, tf = got
        assert {"/robot_model", "/scene", "/plot/robot/state"} <= set(channels)
        (torso,) = [t for t in tf.transforms if t.child_frame_id == "torso"]
        sent_tick = round(log_time / 1e6)  # log_time is the state's sim time
        assert torso.translation.x == pytest.approx(sent_tick * 1e-4, abs=1e-9)
        assert torso.translation.z == pytest.approx(qpos[2], abs=1e-9)
        assert len(tf.transforms) == load_robot().model.nbody - 1
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert "live view: ws://127.0.0.1" in out and "messages sent" in out


def test_the_live_view_needs_a_router() -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "deploy.live_view"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert p.returncode == 2 and "--connect ENDPOINT is required" in p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_run_with_a_stalled_viewer_records_every_tick(tmp_path) -> None:
    """`run --view` with a client that subscribes, takes one /tf and then stops reading:
    the ring and the server's backlog drop for it, the run and its recording are whole."""
    from telelocomotion import load_run
    from tests.scenarios import short_step_in_place

    port = free_port()
    scenario = short_step_in_place(tmp_path, 2.0)
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "run", "--quiet", "--scenario", str(scenario),
         "--out", str(out), "--view", str(port)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        with _connect(f"ws://127.0.0.1:{port}", deadline) as ws:
            tf = None
            while tf is None:
                assert time.monotonic() < deadline and proc.poll() is None
                frame = ws.recv(timeout=10.0)
                if isinstance(frame, str):
                    op = json.loads(frame)
                    for c in op.get("channels", []) if op.get("op") == "advertise" else ():
                        if c["topic"] == "/tf":
                            sub = {"id": 7, "channelId": c["id"]}
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [sub]}))
                elif frame[0] == 0x01:
                    tf = frame
            out_text, _ = proc.communicate(timeout=240)  # the client reads nothing more
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 0, out_text
    ticks = load_run(out)["robot/state"]["tick"]
    ticks = ticks[ticks >= 0]
    assert ticks.size > 150 and np.all(np.diff(ticks) == 10)  # record.every = 10, no gap
