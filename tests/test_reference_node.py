"""ReferenceNode over a real Zenoh router: lockstep ticks, realtime staleness, control."""

from __future__ import annotations

import time

import numpy as np
import pytest

from common import lip
from common.config import ServiceConfig
from common.messages import Event, HapticCommand, Phase, Reference, ReferenceFlags, RobotState
from common.runtime.client import alive_services, control
from common.runtime.node import Node
from services.reference.config import ReferenceConfig
from services.reference.node import ReferenceNode
from tests.conftest import walking_config, walking_core
from tests.test_reference_core import ScriptedPilot

pytestmark = [pytest.mark.alone, pytest.mark.timeout(120)]


class Driver(Node):
    """Plays the gateway (HumanState) and the sim (RobotState); listens to the outputs."""

    SERVICE = "driver"

    def __init__(self, cfg: ServiceConfig) -> None:
        super().__init__(self.SERVICE, cfg)
        self.human_pub = self.publisher(self.keys.human_state, qos="control")
        self.robot_pub = self.publisher(self.keys.robot_state, qos="control")
        self.refs = self.fifo_input(self.keys.reference, Reference, capacity=8192)
        self.haptics = self.fifo_input(self.keys.haptic, HapticCommand, capacity=8192)
        self.events = self.fifo_input(self.keys.events, Event)


def wait_until(pred, timeout: float = 10.0, period: float = 0.0003) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return pred()


def robot_state(tick: int, x: float) -> RobotState:
    feet = np.array([[x, 0.126, 0.0], [x, -0.126, 0.0]])
    return RobotState(tick=tick, com_pos=np.array([x, 0.0, 0.58]), foot_pos=feet)


def test_lockstep_publishes_every_tick_and_matches_the_core(make_cfg):
    cfg = walking_config(make_cfg(ReferenceConfig))
    node = ReferenceNode(cfg)
    drv = Driver(make_cfg(ServiceConfig))
    pilot = ScriptedPilot(x_h=0.1)
    n = 700
    try:
        node.start()
        assert wait_until(lambda: "reference" in alive_services(drv.session, drv.keys, 0.5))
        got: dict[int, Reference] = {}
        haptic: dict[int, HapticCommand] = {}

        def collect() -> None:
            for r in drv.refs.drain():
                got[r.tick] = r
            for h in drv.haptics.drain():
                haptic[h.tick] = h

        # tick 0 may race discovery: resend HumanState(0) until Reference(0) comes back
        def first() -> bool:
            drv.human_pub.put(pilot.state(0))
            time.sleep(0.02)
            collect()
            return 0 in got

        assert wait_until(first)
        for k in range(1, n):
            drv.robot_pub.put(robot_state(k - 1, 0.001 * (k - 1)))
            drv.human_pub.put(pilot.state(k))
            assert wait_until(lambda k=k: (collect(), k in got)[1], timeout=5.0), k
        assert wait_until(lambda: (collect(), len(haptic) >= n)[1], timeout=5.0)
        assert sorted(got) == list(range(n)) and sorted(haptic) == list(range(n))
        # deterministic: the same inputs through the core in-process give the same output
        core = walking_core()
        for k in range(n):
            robot = robot_state(k - 1, 0.001 * (k - 1)) if k > 0 else None
            out = core.step(pilot.state(k), robot, k, k * 0.001)
            assert out.reference == got[k].replace(seq=out.reference.seq), k
        events = [e.kind for e in drv.events.drain()]
        assert "step_start" in events and "touchdown" in events
    finally:
        node.stop()
        node.join()
        drv.close()


def test_realtime_stale_pilot_raises_events_and_resumes(make_cfg):
    cfg = walking_config(make_cfg(ReferenceConfig))
    cfg.timing.mode = "realtime"
    node = ReferenceNode(cfg)
    drv = Driver(make_cfg(ServiceConfig))
    pilot = ScriptedPilot()
    try:
        node.start()
        assert wait_until(lambda: "reference" in alive_services(drv.session, drv.keys, 0.5))

        def feed(seconds: float, start: int) -> int:
            k = start
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                drv.human_pub.put(pilot.state(k))
                k += 1
                time.sleep(0.001)
            return k

        k = feed(0.4, 0)
        drv.events.drain()
        time.sleep(0.3)  # no pilot data: stale after 50 ms
        kinds = [e.kind for e in drv.events.drain()]
        assert "pilot_stale" in kinds
        refs = drv.refs.drain()
        assert refs and refs[-1].flags & ReferenceFlags.PILOT_STALE
        assert drv.haptics.drain()[-1].flags != 0
        feed(0.3, k)
        assert wait_until(lambda: "pilot_resumed" in [e.kind for e in drv.events.drain()], 3.0)
        refs = drv.refs.drain()
        assert refs and not refs[-1].flags & ReferenceFlags.PILOT_STALE
        h = control(drv.session, drv.keys, "reference", "status")
        assert h["ok"] and h["health"]["tick_p50_us"] > 0
        info = control(drv.session, drv.keys, "reference", "info")
        assert info["ok"] and info["tick"] > 500 and info["step_index"] >= 1
        assert control(drv.session, drv.keys, "reference", "standstill", on=True)["ok"]
        assert not control(drv.session, drv.keys, "reference", "bogus")["ok"]
    finally:
        node.stop()
        node.join()
        drv.close()


def test_lockstep_pilot_lost_goes_on_with_the_robot_and_recovers(make_cfg):
    cfg = walking_config(make_cfg(ReferenceConfig))
    cfg.timing.lockstep_timeout_s = 0.3
    node = ReferenceNode(cfg)
    drv = Driver(make_cfg(ServiceConfig))
    pilot = ScriptedPilot(x_h=0.05)
    got: dict[int, Reference] = {}
    try:
        node.start()
        assert wait_until(lambda: "reference" in alive_services(drv.session, drv.keys, 0.5))

        def collect() -> None:
            for r in drv.refs.drain():
                got[r.tick] = r

        def first() -> bool:
            drv.human_pub.put(pilot.state(0))
            time.sleep(0.02)
            collect()
            return 0 in got

        assert wait_until(first)
        k = 1
        for k in range(1, 400):  # both inputs, in step
            drv.robot_pub.put(robot_state(k - 1, 0.0))
            drv.human_pub.put(pilot.state(k))
            assert wait_until(lambda k=k: (collect(), k in got)[1], timeout=5.0), k
        for k in range(400, 2400):  # the pilot is gone: robot states only
            drv.robot_pub.put(robot_state(k - 1, 0.0))
            assert wait_until(lambda k=k: (collect(), k in got)[1], timeout=5.0), k
        assert got[2399].flags & ReferenceFlags.PILOT_STALE
        assert got[2399].flags & ReferenceFlags.STANDSTILL
        kinds = [e.kind for e in drv.events.drain()]
        assert "fault" in kinds and "pilot_stale" in kinds
        for k in range(2400, 2500):  # the pilot is back, in step with the robot side
            drv.human_pub.put(pilot.state(k))
            time.sleep(0.002)
            drv.robot_pub.put(robot_state(k - 1, 0.0))
            assert wait_until(lambda k=k: (collect(), k in got)[1], timeout=5.0), k
        assert not got[2499].flags & ReferenceFlags.PILOT_STALE
        assert "pilot_resumed" in [e.kind for e in drv.events.drain()]
        assert node.counters.get("pilot_lost") == 1 and node.counters.get("pilot_recovered") == 1
    finally:
        node.stop()
        node.join()
        drv.close()


def test_realtime_engagement_over_control_events_and_health(make_cfg):
    """Standby until `ctl reference engage`; then coupled with the pilot standing; the state
    is in the reply, an Event and Health; `disengage` goes back (DESIGN 5, engagement)."""
    from common.messages import Health
    from tests.test_reference_engagement import PausingPilot

    cfg = make_cfg(ReferenceConfig)
    cfg.timing.mode = "realtime"
    node = ReferenceNode(cfg)
    drv = Driver(make_cfg(ServiceConfig))
    health = drv.fifo_input(drv.keys.health("reference"), Health)
    pilot = PausingPilot()
    pilot.pauses = ((0.0, 100.0),)  # standing on the HMI
    try:
        node.start()
        assert wait_until(lambda: "reference" in alive_services(drv.session, drv.keys, 0.5))

        def feed(seconds: float) -> None:
            end = time.monotonic() + seconds
            k = 0
            while time.monotonic() < end:
                drv.human_pub.put(pilot.state(k))
                drv.robot_pub.put(robot_state(k, 0.0))
                k += 1
                time.sleep(0.001)

        feed(0.5)
        refs = drv.refs.drain()
        assert refs and all(r.flags & ReferenceFlags.STANDBY for r in refs)
        reply = control(drv.session, drv.keys, "reference", "engage", timeout=2.0)
        assert reply["ok"] and reply["engagement"] == "engaging"
        states: list[str] = []
        end = time.monotonic() + 20.0  # the pilot stands 0.2 s of reference ticks: coupled
        while "engaged" not in states and time.monotonic() < end:
            feed(0.2)
            states += [e.payload["state"] for e in drv.events.drain() if e.kind == "engage"]
        assert states[:2] == ["engaging", "engaged"], states
        feed(0.1)
        assert not drv.refs.drain()[-1].flags & ReferenceFlags.STANDBY
        assert wait_until(lambda: any(h.counters.get("engagement") == 2 for h in health.drain()))
        reply = control(drv.session, drv.keys, "reference", "disengage", timeout=2.0)
        assert reply["engagement"] == "disengaging"
        end = time.monotonic() + 20.0  # standing pilot, robot at rest: back to standby
        while node.core.engagement.state != "standby" and time.monotonic() < end:
            feed(0.2)
        info = control(drv.session, drv.keys, "reference", "info", timeout=2.0)
        assert info["engagement"] == "standby"
    finally:
        node.stop()
        node.join()
        drv.close()


def test_realtime_missed_periods_keep_the_pilots_step_times_on_the_wall_clock(make_cfg):
    """A loop that gets one period in three (its CPU elsewhere) still times the pilot's
    steps at their length: the missed periods are stepped too (a seen fall: the swing fit
    said T_SSP = 0.1 s for a 0.25 s swing when the loop lost half its periods)."""

    def measured_ssp(every: int) -> list[float]:
        cfg = walking_config(make_cfg(ReferenceConfig))
        cfg.timing.mode = "realtime"
        node = ReferenceNode(cfg)
        pilot = ScriptedPilot()
        ssp: list[float] = []  # the SSP measured at each of the pilot's touchdowns
        g = node.core.gait
        try:
            for k in range(every - 1, 2500, every):
                before = node.core.hwr.phase
                node._tick(k, None, pilot.state(k), missed=every - 1)
                if before == Phase.SSP and node.core.hwr.phase == Phase.DSP:
                    ssp.append(g.t_ssp_prior)
            assert node.counters.get("catch_up_ticks", 0) == (2500 // every) * (every - 1)
        finally:
            node.close()
        return sorted(ssp)

    every_tick, starved = measured_ssp(1), measured_ssp(3)
    core, pilot = walking_core(), ScriptedPilot()
    seen = lip.detected_gait(pilot.t_ssp, pilot.t_dsp, pilot.z_cl, core.swing_on_z,
                             core.gait.contact_z)[0]  # fmt: skip  # the thresholds' view
    assert len(every_tick) >= 6 and abs(len(starved) - len(every_tick)) <= 1
    assert abs(np.median(every_tick) - seen) < 0.003, (every_tick, seen)
    assert abs(np.median(starved) - seen) < 0.005, (starved, seen)
