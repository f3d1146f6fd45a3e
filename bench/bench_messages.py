"""Foundation figures: codec round trip, publish cost, one-way Zenoh hop between processes."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from bench import Row, row, time_us
from common.config import ServiceConfig, ZenohConfig
from common.messages import RobotState
from common.runtime.client import LivelinessWatch
from common.runtime.node import Node
from common.runtime.session import open_router
from deploy.compose import load_compose
from deploy.stack import stack_priority

ROOT = Path(__file__).resolve().parents[1]
LOST_AFTER_S = 1.0  # raw hop: a reply later than this counts as lost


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
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_router([endpoint])
    echo = subprocess.Popen(  # a subscriber on the far side, so each put goes on the wire
        [sys.executable, "-m", "bench.echo", "--connect", endpoint], cwd=ROOT, env=env
    )
    node = Node("bench_publish", ServiceConfig(zenoh=ZenohConfig(connect=[endpoint])))
    try:
        watch = LivelinessWatch(node.session, node.keys)
        end = time.monotonic() + 15
        while "bench_echo" not in watch.update() and time.monotonic() < end:
            time.sleep(0.02)
        watch.undeclare()
        pub = node.publisher(f"{node.keys.ns}/bench/ping")
        time.sleep(0.5)
        rows.append(row("zenoh publish cost (RobotState)", time_us(lambda: pub.put(msg), 3000)))
    finally:
        node.close()
        echo.terminate()
        echo.wait(5)
        router.close()
    # The stack puts its 1 kHz pair (sim, controller) on one CPU and runs its services at
    # one SCHED_FIFO priority (compose.yaml); the other placements show what a wake-up across CPUs
    # costs on this VM, the last row what the kernel's normal policy gives.
    stack_rt = stack_priority(load_compose({}, profiles={"pilot"}))
    for placement, ping_cpus, echo_cpus, rt in (
        ("both on one CPU", "[0]", "[0]", stack_rt),
        ("on two CPUs", "[0]", "[1]", stack_rt),
        ("unpinned", "[]", "[]", stack_rt),
        ("both on one CPU, normal scheduling", "[0]", "[0]", 0),
    ):
        rows.append(_node_hop(env, placement, ping_cpus, echo_cpus, rt))
    for lowlatency in (False, True):
        rows.append(_raw_hop(env, lowlatency))
    return rows


def _node_hop(env: dict, placement: str, ping_cpus: str, echo_cpus: str, rt: int) -> Row:
    """RobotState ping-pong between two Node processes (codec and Node included)."""
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = open_router([endpoint])
    common = ["--connect", endpoint, "--listen", "tcp/127.0.0.1:0",
              "--set", f"timing.rt_priority={rt}"]  # fmt: skip
    echo = subprocess.Popen(
        [sys.executable, "-m", "bench.echo", *common, "--set", f"timing.cpus={echo_cpus}"],
        cwd=ROOT, env=env,
    )  # fmt: skip
    try:
        ping = subprocess.run(
            [sys.executable, "-m", "bench.echo", "--ping", "3000", *common,
             "--set", f"timing.cpus={ping_cpus}"],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
    finally:
        echo.terminate()
        echo.wait(5)
        router.close()
    if ping.returncode != 0 or not ping.stdout.strip():
        raise RuntimeError(f"hop ping failed ({ping.returncode}): {ping.stderr[-500:]}")
    rtts = json.loads(ping.stdout.strip().splitlines()[-1])
    return row(
        f"zenoh hop between processes (RTT/2), {placement}",
        [r / 2 for r in rtts[100:]],
        target="<= 100 us p50",
        note=f"Node + codec, peer-to-peer via router discovery; cpus ping {ping_cpus} "
        f"echo {echo_cpus}; rt_priority {rt}",
    )


def _raw_hop(env: dict, lowlatency: bool) -> Row:
    """The transport alone: raw put/recv of 630 bytes (a RobotState), no Node, no codec."""
    import zenoh

    from bench.raw_echo import RAW_QOS
    from common.runtime.session import zenoh_config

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
        # A reply that never comes must not hang the bench (seen with lowlatency): a
        # watchdog puts an empty, session-local sample on the pong key after LOST_AFTER_S.
        waiting = [0.0]  # monotonic start of the current wait; 0 = not waiting
        done = threading.Event()

        def watchdog() -> None:
            while not done.wait(0.05):
                since = waiting[0]
                if since and time.monotonic() - since > LOST_AFTER_S:
                    waiting[0] = 0.0
                    session.put("bench/raw/pong", b"",
                                allowed_destination=zenoh.Locality.SESSION_LOCAL)  # fmt: skip

        guard = threading.Thread(target=watchdog, daemon=True)
        guard.start()
        rtts, lost = [], 0
        try:
            for _ in range(3000):
                t0 = time.perf_counter_ns()
                waiting[0] = time.monotonic()
                pub.put(payload)
                got = sub.recv().payload.to_bytes()
                waiting[0] = 0.0
                if not got:
                    lost += 1
                    if lost >= 5:
                        break
                    while sub.try_recv() is not None:  # a late reply, if any
                        pass
                    continue
                rtts.append((time.perf_counter_ns() - t0) / 1e3)
                time.sleep(0.0002)
        finally:
            done.set()
            guard.join()
        pub.put(b"stop")
        sub.undeclare()
        pub.undeclare()
    finally:
        session.close()
        try:
            echo.wait(5)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait()
        router.close()
    name = "zenoh transport hop, raw zenoh-python (RTT/2)" + (", lowlatency" if lowlatency else "")
    note = "no Node, no codec: the transport alone"
    if lost:
        note += f"; {lost} replies lost (none within {LOST_AFTER_S:.0f} s)"
        note += ", stopped there" if lost >= 5 else ""
    return row(name, [r / 2 for r in rtts[100:]] or [math.nan], target="<= 100 us p50",
               note=note)  # fmt: skip
