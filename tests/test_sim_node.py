"""SimNode over real Zenoh (a router on loopback from tests/conftest.py)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common.config import TimingConfig
from common.keys import Keys
from common.messages import Event, Health, MotorCommand, RobotState
from common.robot import joint_to_motor_torque, load_robot
from common.runtime.client import Subscription, control, declare_publisher
from common.runtime.session import open_session
from services.sim.config import SimConfig, SimSettings
from services.sim.node import SimNode

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_robot()
Q_STAND = ROBOT.stand_leg_qpos.copy()
KEYS = Keys("tello")


def pd(st: RobotState) -> np.ndarray:
    qj = st.qpos[ROBOT.qpos_idx]
    vj = st.qvel[ROBOT.dof_idx]
    return joint_to_motor_torque(300.0 * (Q_STAND - qj) - 8.0 * vj)


def sim_cfg(make_cfg, mode: str = "lockstep", **sim) -> SimConfig:
    cfg = make_cfg(SimConfig)
    return dataclasses.replace(
        cfg,
        timing=dataclasses.replace(TimingConfig(), mode=mode, lockstep_timeout_s=1.0),
        sim=dataclasses.replace(SimSettings(), **sim),
    )


class Client:
    """A trivial controller: answers RobotState(k) with MotorCommand(k) (joint PD)."""

    def __init__(self, zenoh_cfg) -> None:
        self.session = open_session(zenoh_cfg)
        self.states = Subscription(self.session, KEYS.robot_state, RobotState)
        self.events = Subscription(self.session, KEYS.events, Event)
        self.cmd = declare_publisher(self.session, KEYS.motor_command)
        self.seq = 0
        self.received: list[RobotState] = []
        self.raw: list[bytes] = []

    def next_state(self, timeout: float = 5.0) -> RobotState:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for _key, payload in self.states.drain_raw():
                if payload:
                    self.raw.append(payload)
                    self.received.append(RobotState.from_bytes(payload))
            if self.received:
                return self.received.pop(0)
            time.sleep(0.0002)
        raise TimeoutError("no RobotState")

    def answer(self, st: RobotState) -> None:
        self.seq += 1
        self.cmd.put(MotorCommand(seq=self.seq, tick=st.tick, state_tick=st.tick, torque=pd(st)))

    def close(self) -> None:
        self.session.close()


def run_lockstep(make_cfg, zenoh_cfg, ticks: int) -> tuple[list[RobotState], list[bytes]]:
    client = Client(zenoh_cfg)
    node = SimNode(sim_cfg(make_cfg))
    try:
        time.sleep(0.3)  # let the peers meet before the first state
        node.start()
        states = []
        for _ in range(ticks):
            st = client.next_state()
            states.append(st)
            client.answer(st)
        last = client.next_state()  # RobotState(ticks): the answer to the last command
        states.append(last)
        time.sleep(0.3)
        # no command for `last` -> no further tick (only a republish after the lockstep timeout)
        extra = [p for _k, p in client.states.drain_raw() if p]
        assert all(RobotState.from_bytes(p).tick == ticks for p in extra)
        return states, client.raw[: ticks + 1]
    finally:
        node.stop()
        assert node.join(5.0)
        client.close()


def test_lockstep_advances_one_tick_per_command_and_is_bit_for_bit_repeatable(
    make_cfg, zenoh_cfg
) -> None:
    n = 300
    a, raw_a = run_lockstep(make_cfg, zenoh_cfg, n)
    assert [s.tick for s in a] == list(range(n + 1))
    assert [s.seq for s in a] == list(range(1, n + 2))
    assert not a[-1].fallen
    b, raw_b = run_lockstep(make_cfg, zenoh_cfg, n)
    assert raw_a == raw_b  # identical payloads, to the last bit
    assert all(x == y for x, y in zip(a, b, strict=True))
    # and it moved: the robot settled onto its contacts
    assert not np.array_equal(a[0].qpos, a[-1].qpos)


def test_ctl_push_estop_reset_and_events(make_cfg, zenoh_cfg) -> None:
    client = Client(zenoh_cfg)
    node = SimNode(sim_cfg(make_cfg))
    try:
        time.sleep(0.3)
        node.start()
        for _ in range(20):
            client.answer(client.next_state())
        # the node answers control requests between ticks, so keep ticking while asking
        import threading

        replies: dict[str, dict] = {}

        def ask() -> None:
            replies["push"] = control(
                client.session, KEYS, "sim", "push", force=[20, 0, 0], duration=0.1
            )
            replies["bad"] = control(client.session, KEYS, "sim", "push", force=[1, 2])
            replies["estop"] = control(client.session, KEYS, "sim", "estop")
            replies["reset"] = control(client.session, KEYS, "sim", "reset")
            replies["nope"] = control(client.session, KEYS, "sim", "fly")

        t = threading.Thread(target=ask)
        t.start()
        while t.is_alive():
            client.answer(client.next_state())
        t.join()
        for _ in range(20):
            client.answer(client.next_state())
        assert replies["push"]["ok"] and replies["push"]["ticks"] == 100
        assert not replies["bad"]["ok"] and "3 numbers" in replies["bad"]["error"]
        assert replies["estop"]["ok"] and replies["estop"]["estop"] is True
        assert replies["reset"]["ok"] and replies["reset"]["fallen"] is False
        assert not replies["nope"]["ok"] and "unknown op" in replies["nope"]["error"]
        time.sleep(0.2)
        kinds = [e.kind for e in client.events.drain() if e.source == "sim"]
        assert kinds == ["push", "estop", "reset"]
    finally:
        node.stop()
        assert node.join(5.0)
        client.close()


def test_max_ticks_stops_cleanly(make_cfg, zenoh_cfg) -> None:
    client = Client(zenoh_cfg)
    node = SimNode(sim_cfg(make_cfg, max_ticks=5))
    try:
        time.sleep(0.3)
        thread = node.start()
        for _ in range(5):
            client.answer(client.next_state())
        thread.join(5.0)
        assert not thread.is_alive() and node.exit_code == 0
        assert node.steps == 5 and node.core.tick == 5
        time.sleep(0.1)
        info = [e for e in client.events.drain() if e.kind == "info"]
        assert info and info[-1].payload["reason"] == "max_ticks"
    finally:
        node.stop()
        node.join(5.0)
        client.close()


def test_realtime_holds_commands_then_damps_when_stale(make_cfg, zenoh_cfg) -> None:
    client = Client(zenoh_cfg)
    health = Subscription(client.session, KEYS.health("sim"), Health)
    node = SimNode(sim_cfg(make_cfg, mode="realtime"))
    try:
        time.sleep(0.3)
        node.start()
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:  # a live controller for 0.5 s
            client.answer(client.next_state())
        ticks_live = node.core.tick
        damp_live = node.core.counters["damping_ticks"]
        time.sleep(0.3)  # controller gone: stale after 20 ms
        assert node.core.tick > ticks_live + 50  # the clock keeps going without commands
        assert node.core.counters["damping_ticks"] > damp_live + 50
        assert node.counters["stale_commands"] > 50
        assert node.state == "degraded"
        time.sleep(0.2)
        last = health.drain()[-1]
        assert last.counters["stale_commands"] > 0 and last.loop_rate_hz > 100
    finally:
        node.stop()
        assert node.join(5.0)
        client.close()


def test_process_runs_n_ticks_and_exits_zero(zenoh_cfg, router_endpoint) -> None:
    client = Client(zenoh_cfg)
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.sim",
            "--ticks",
            "20",
            "--connect",
            router_endpoint,
            "--listen",
            "tcp/127.0.0.1:0",
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        ticks = []
        for _ in range(20):
            st = client.next_state(timeout=20.0)
            ticks.append(st.tick)
            client.answer(st)
        assert proc.wait(timeout=20) == 0, proc.stderr.read().decode()
        assert ticks[-1] == 19 and ticks == sorted(set(ticks))
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(5)
        client.close()


def test_lost_controller_means_damping_not_a_frozen_robot(make_cfg, zenoh_cfg) -> None:
    client = Client(zenoh_cfg)
    cfg = sim_cfg(make_cfg)
    cfg = dataclasses.replace(cfg, timing=dataclasses.replace(cfg.timing, lockstep_timeout_s=0.3))
    node = SimNode(cfg)
    try:
        time.sleep(0.3)
        node.start()
        for _ in range(50):
            client.answer(client.next_state())
        # The controller goes silent: after the timeout the sim damps on the wall clock.
        t0 = time.monotonic()
        seen = []
        while time.monotonic() - t0 < 1.5:
            seen.append(client.next_state().tick)
        assert node.state == "degraded"
        assert seen[-1] > 50 + 500, seen[-1]  # ~1 kHz of damped ticks after the 0.3 s timeout
        assert node.counters["damped_ticks"] > 500
        # The controller comes back: it answers the newest state and lockstep resumes.
        while True:
            st = client.next_state()
            if not client.received:
                break
        client.answer(st)
        nxt = client.next_state()
        client.answer(nxt)
        events: list[str] = []
        end = time.monotonic() + 5.0
        while "recovered" not in events and time.monotonic() < end:
            events += [e.kind for e in client.events.drain()]
            time.sleep(0.02)
        assert "fault" in events and "recovered" in events, events
        assert node.state == "active"
    finally:
        node.stop()
        assert node.join(3.0)
        client.close()


def _ticks_per_wall_tick_when_starved(make_cfg, zenoh_cfg, catch_up: int) -> float:
    """Sim ticks per wall-clock period while the loop loses 5 ms every 10 periods (as a
    loaded host takes the CPU away: the periods in between are missed)."""
    client = Client(zenoh_cfg)
    node = SimNode(sim_cfg(make_cfg, mode="realtime", max_catch_up_ticks=catch_up))
    answer = node.process_control
    calls = [0]
    starve = threading.Event()

    def process_control_then_lose_the_cpu() -> int:
        calls[0] += 1
        if starve.is_set() and calls[0] % 10 == 0:
            time.sleep(0.005)
        return answer()

    node.process_control = process_control_then_lose_the_cpu
    try:
        time.sleep(0.3)
        node.start()
        end = time.monotonic() + 5.0
        while node.steps == 0 and time.monotonic() < end:  # a command releases the robot
            client.answer(client.next_state())
        assert node.steps > 0
        starve.set()
        tick0, t0 = node.core.tick, time.monotonic()
        time.sleep(1.0)
        ticks, wall = node.core.tick - tick0, time.monotonic() - t0
        return ticks / (wall / node.core.dt)
    finally:
        node.stop()
        assert node.join(5.0)
        client.close()


def test_realtime_sim_time_keeps_the_wall_clock_when_periods_are_missed(
    make_cfg, zenoh_cfg
) -> None:
    behind = _ticks_per_wall_tick_when_starved(make_cfg, zenoh_cfg, catch_up=0)
    kept = _ticks_per_wall_tick_when_starved(make_cfg, zenoh_cfg, catch_up=50)
    assert behind < 0.9, (behind, kept)  # the starvation is real: without catching up, lag
    assert kept > 0.97, (behind, kept)
