"""Foundation figures: codec round trip, publish cost, one-way Zenoh hop between processes."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench import Row, row, time_us
from common.config import ServiceConfig, ZenohConfig
from common.messages import RobotState
from common.node import LivelinessWatch, Node, open_router

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _robot_state() -> RobotState:
    rng = np.random.default_rng(0)
    return RobotState(
        tick=12345,
        t=12.345,
        qpos=rng.normal(size=17),
        qvel=rng.normal(size=16),
        motor_torque=rng.normal(size=10),
        contact_force=rng.normal(size=(4, 3)),
        com_pos=rng.normal(size=3),
        com_vel=rng.normal(size=3),
        foot_pos=rng.normal(size=(2, 3)),
        foot_quat=rng.normal(size=(2, 4)),
    )


def run() -> list[Row]:
    msg = _robot_state()
    payload = msg.to_bytes()
    rows = [
        row(
            "codec RobotState encode+decode",
            time_us(lambda: RobotState.from_bytes(msg.to_bytes()), 5000),
            target="<= 30 us",
        ),
        row("codec RobotState encode", time_us(msg.to_bytes, 5000)),
        row("codec RobotState decode", time_us(lambda: RobotState.from_bytes(payload), 5000)),
    ]
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_router([endpoint])
    cfg = ServiceConfig(zenoh=ZenohConfig(connect=[endpoint]))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    echo = subprocess.Popen(
        [sys.executable, "-m", "bench.echo", "--connect", endpoint], cwd=ROOT, env=env
    )
    node = Node("bench_ping", cfg)
    try:
        watch = LivelinessWatch(node.session, node.keys)
        end = time.monotonic() + 15
        while "bench_echo" not in watch.update() and time.monotonic() < end:
            time.sleep(0.02)
        watch.undeclare()
        pub = node.publisher(f"{node.keys.ns}/bench/ping")
        back = node.latest_input(f"{node.keys.ns}/bench/pong", RobotState)
        rows.append(row("zenoh publish cost (RobotState)", time_us(lambda: pub.put(msg), 3000)))
        time.sleep(0.5)
        back.poll()
        rtts = []
        for k in range(3000):
            m = RobotState(tick=k)
            t0 = time.perf_counter_ns()
            pub.put(m)
            got = back.wait(1.0)
            dt = (time.perf_counter_ns() - t0) / 1e3
            if got is not None and got.tick == k:
                rtts.append(dt)
            time.sleep(0.0002)
        rows.append(
            row(
                "zenoh hop between processes (RTT/2)",
                [r / 2 for r in rtts[100:]],
                target="<= 100 us p50",
                note="peer-to-peer via router discovery",
            )
        )
    finally:
        node.close()
        echo.terminate()
        echo.wait(5)
        router.close()
    for lowlatency in (False, True):
        rows.append(_raw_hop(env, lowlatency))
    return rows


def _raw_hop(env: dict, lowlatency: bool) -> Row:
    """The transport alone: raw put/recv of 630 bytes (a RobotState), no Node, no codec."""
    import zenoh

    from bench.raw_echo import RAW_QOS
    from common.node import zenoh_config

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_router([endpoint], lowlatency=lowlatency)
    echo = subprocess.Popen(
        [sys.executable, "-m", "bench.raw_echo", endpoint, "1" if lowlatency else "0"],
        cwd=ROOT, env=env,
    )  # fmt: skip
    session = zenoh.open(zenoh_config(ZenohConfig(connect=[endpoint], lowlatency=lowlatency)))
    try:
        sub = session.declare_subscriber("bench/raw/pong", zenoh.handlers.FifoChannel(64))
        pub = session.declare_publisher("bench/raw/ping", **RAW_QOS)
        payload = bytes(630)
        end = time.monotonic() + 15  # until the echo answers
        while time.monotonic() < end:
            pub.put(payload)
            time.sleep(0.05)
            if sub.try_recv() is not None:
                break
        while sub.try_recv() is not None:
            pass
        rtts = []
        for _ in range(3000):
            t0 = time.perf_counter_ns()
            pub.put(payload)
            sub.recv()
            rtts.append((time.perf_counter_ns() - t0) / 1e3)
            time.sleep(0.0002)
        pub.put(b"stop")
        sub.undeclare()
        pub.undeclare()
    finally:
        session.close()
        echo.wait(5)
        router.close()
    name = "zenoh transport hop, raw zenoh-python (RTT/2)" + (", lowlatency" if lowlatency else "")
    return row(name, [r / 2 for r in rtts[100:]], target="<= 100 us p50",
               note="no Node, no codec: the transport alone")  # fmt: skip
