"""The pilot node over real UDP into the real gateway node, with a stand-in robot side."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest

from common.config import RecordConfig
from common.messages import Event, HapticCommand, HumanState, RobotState
from common.runtime.client import Subscription, declare_publisher
from common.runtime.session import open_session
from services.hmi_gateway.config import CodecConfig, HmiGatewayConfig, UdpConfig
from services.hmi_gateway.node import HmiGatewayNode
from services.pilot.config import PilotCodecConfig, PilotConfig, PilotRunConfig, PilotUdpConfig
from services.pilot.node import PilotNode

pytestmark = pytest.mark.alone


class RobotSide(threading.Thread):
    """Answers HumanState(k) with RobotState(k) (CoM x moving at 0.1 m/s) and
    HapticCommand(k) (a lateral force that follows the pilot's lateral velocity)."""

    def __init__(self, session, keys) -> None:
        super().__init__(daemon=True)
        self.sub = Subscription(session, keys.human_state, HumanState, capacity=8192)
        self.hap = declare_publisher(session, keys.haptic)
        # Like the sim: the pilot watches the robot through the recording copy.
        every = RecordConfig().every
        self.rob = declare_publisher(
            session, keys.robot_state, record_key=keys.rec(keys.robot_state), record_every=every
        )
        self.stop = threading.Event()
        self.humans: list[HumanState] = []

    def run(self) -> None:
        while not self.stop.is_set():
            for h in self.sub.drain():
                self.humans.append(h)
                com = np.array([0.1 * h.tick * 1e-3, 0.0, 0.55])
                self.rob.put(RobotState(tick=h.tick, com_pos=com))
                f = np.array([0.0, -200.0 * h.com_vel[1]])
                self.hap.put(HapticCommand(tick=h.tick, force=f))
            time.sleep(0.0002)


def _stack(make_cfg, mode: str, codec: str = "tele-v1", checksum: str = "clean",
           scenario: str = "velocity-tracking", seed: int = 0, feedback: bool = True):  # fmt: skip
    gcfg = make_cfg(
        HmiGatewayConfig,
        udp=UdpConfig(bind_host="127.0.0.1", bind_port=0),
        codec=CodecConfig(name=codec, checksum=checksum),
    )
    gcfg = dataclasses.replace(gcfg, timing=dataclasses.replace(gcfg.timing, mode=mode))
    session = open_session(gcfg.zenoh)
    gateway = HmiGatewayNode(gcfg, session=session)
    pcfg = make_cfg(
        PilotConfig,
        seed=seed,
        udp=PilotUdpConfig(gateway_port=gateway.address[1]),
        codec=PilotCodecConfig(name=codec, checksum=checksum),
        pilot=PilotRunConfig(scenario=scenario, robot_feedback=feedback),
    )
    pcfg = dataclasses.replace(pcfg, timing=dataclasses.replace(pcfg.timing, mode=mode))
    pilot = PilotNode(pcfg, session=session)
    robot = RobotSide(session, gateway.keys)
    return session, gateway, pilot, robot


def _run(make_cfg, mode: str, until, timeout_s: float, linger_s: float = 0.0, **kw):
    """The pilot through the gateway until ``until(pilot)`` (or the timeout), then
    ``linger_s`` more; (the robot side's HumanStates, the events, pilot, gateway)."""
    session, gateway, pilot, robot = _stack(make_cfg, mode, **kw)
    events = Subscription(session, gateway.keys.events, Event)
    robot.start()
    gateway.start()
    time.sleep(0.2)
    pilot.start()
    deadline = time.monotonic() + timeout_s
    while not until(pilot) and time.monotonic() < deadline and pilot._loop_thread.is_alive():
        time.sleep(0.01)
    time.sleep(linger_s)
    pilot.stop()
    pilot.join()
    gateway.stop()
    gateway.join()
    robot.stop.set()
    robot.join(2)
    evs = events.drain()
    session.close()
    return robot.humans, evs, pilot, gateway


def _run_lockstep(make_cfg, ticks: int, **kw):
    out = _run(make_cfg, "lockstep", lambda p: p.tick >= ticks, 60.0, **kw)
    assert out[2].tick >= ticks, f"lockstep stalled at tick {out[2].tick}"
    return out


def test_lockstep_pilot_through_the_gateway_is_contiguous(make_cfg) -> None:
    humans, events, pilot, gateway = _run_lockstep(make_cfg, 600)
    ticks = [h.tick for h in humans]
    assert ticks[: pilot.tick] == list(range(pilot.tick))
    assert gateway.core.counters["packets_rejected"] == 0
    start = [e for e in events if e.kind == "scenario" and e.payload["state"] == "start"]
    assert len(start) == 1 and start[0].payload["target_x"] == 0.0  # robot x at tick 0
    assert start[0].payload["scenario"] == "velocity-tracking"
    assert pilot.counters.get("resent", 0) == 0


def test_lockstep_run_repeats_exactly_for_a_seed(make_cfg) -> None:
    a, _, _pa, _ = _run_lockstep(make_cfg, 400, seed=5)
    b, _, _pb, _ = _run_lockstep(make_cfg, 400, seed=5)
    c, _, _, _ = _run_lockstep(make_cfg, 400, seed=6)
    n = 400
    key = [(h.tick, h.com_pos.tobytes(), h.com_vel.tobytes(), h.foot_pos.tobytes()) for h in a[:n]]
    assert key == [
        (h.tick, h.com_pos.tobytes(), h.com_vel.tobytes(), h.foot_pos.tobytes()) for h in b[:n]
    ]
    assert [h.com_pos.tobytes() for h in c[:n]] != [h.com_pos.tobytes() for h in a[:n]]


@pytest.mark.parametrize("checksum", ["clean", "legacy"])
def test_lockstep_over_tello_hmi(make_cfg, checksum: str) -> None:
    humans, _events, pilot, gateway = _run_lockstep(
        make_cfg, 300, codec="tello-hmi", checksum=checksum
    )
    assert [h.tick for h in humans][:300] == list(range(300))
    assert gateway.core.counters["packets_rejected"] == 0
    assert pilot.replies >= 300


def test_realtime_pilot_sends_at_1khz_and_reads_replies(make_cfg) -> None:
    session, gateway, pilot, robot = _stack(make_cfg, "realtime")
    robot.start()
    gateway.start()
    time.sleep(0.2)
    pilot.start()
    time.sleep(1.0)
    pilot.stop()
    pilot.join()
    gateway.stop()
    gateway.join()
    robot.stop.set()
    robot.join(2)
    session.close()
    n = len(robot.humans)
    assert 600 < n < 1300  # ~1 kHz for ~1 s on a shared machine
    assert pilot.replies > 0.9 * n
    assert gateway.core.counters["packets_rejected"] == 0


def test_scenario_done_then_keeps_standing_and_sending(make_cfg, tmp_path) -> None:
    short = tmp_path / "short.toml"
    short.write_text(
        'name = "short"\n[gait]\nstepping = false\n[[segments]]\nspeed = 0.1\nduration_s = 0.2\n'
    )
    humans, events, pilot, _ = _run_lockstep(make_cfg, 600, scenario=str(short))
    states = [e.payload["state"] for e in events if e.kind == "scenario"]
    assert states == ["start", "done"]
    done = next(e for e in events if e.kind == "scenario" and e.payload["state"] == "done")
    assert done.payload["target_x"] == pytest.approx(0.02)
    assert done.tick < 400 and len(humans) >= 600 and pilot.core.done


def test_realtime_scenario_end_is_published_on_a_missed_tick(
    make_cfg, tmp_path, monkeypatch
) -> None:
    """A loaded machine makes the realtime loop skip ticks; the scenario's events of a
    skipped tick still go out (the launcher ends a run on the "done" event)."""
    import common.runtime.ticks as ticks  # the runtime's realtime loop paces the pilot

    class LatePacer(ticks.Pacer):
        def wait(self) -> int:
            super().wait()
            return 6  # every period overran by six: 6 of 7 ticks are caught up, not paced

    monkeypatch.setattr(ticks, "Pacer", LatePacer)
    short = tmp_path / "short.toml"
    short.write_text(
        'name = "short"\n[gait]\nstepping = false\n[[segments]]\nspeed = 0.1\nduration_s = 0.2\n'
    )
    _, events, pilot, _ = _run(
        make_cfg, "realtime", lambda p: p.core.done, 10.0, linger_s=0.2, scenario=str(short)
    )
    got = [e.payload["state"] for e in events if e.kind == "scenario"]
    assert pilot.core.done and pilot.counters["late"] > 0
    assert got == ["start", "done"]
