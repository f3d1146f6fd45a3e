"""The gateway node over a real UDP socket and a real Zenoh router."""

from __future__ import annotations

import dataclasses
import socket
import threading
import time

import numpy as np
import pytest

from common import hmi_wire as w
from common.messages import Event, HapticCommand, HapticFlags, HumanState, RobotState
from common.runtime.client import Subscription, control, declare_publisher
from common.runtime.session import open_session
from services.hmi_gateway.config import HmiGatewayConfig, UdpConfig
from services.hmi_gateway.node import HmiGatewayNode
from tests.vectors import state_sample

pytestmark = pytest.mark.alone


@pytest.fixture
def gateway(make_cfg):
    nodes = []

    def start(mode: str = "realtime", **fields) -> tuple[HmiGatewayNode, object]:
        cfg = make_cfg(HmiGatewayConfig, udp=UdpConfig(bind_host="127.0.0.1", bind_port=0))
        cfg = dataclasses.replace(cfg, timing=dataclasses.replace(cfg.timing, mode=mode))
        for k, v in fields.items():
            cfg = dataclasses.replace(cfg, **{k: v})
        session = open_session(cfg.zenoh)
        node = HmiGatewayNode(cfg, session=session)
        node.start()
        nodes.append((node, session))
        time.sleep(0.3)  # let the peers meet
        return node, session

    yield start
    for node, session in nodes:
        node.stop()
        node.join()
        session.close()


class Crio:
    """A stand-in cRIO: a real UDP socket that sends tele-v1 state packets."""

    def __init__(self, gateway_addr: tuple, host: str = "127.0.0.1") -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.settimeout(0.5)
        self.addr = gateway_addr
        self.seq = 0

    def send(self) -> int:
        s = state_sample("tele-v1")
        self.seq += 1
        s.seq = self.seq
        s.time = self.seq * 0.001
        self.sock.sendto(w.encode_state_tele(s), self.addr)
        return self.seq

    def reply(self, timeout: float = 0.5) -> w.HapticReply | None:
        self.sock.settimeout(timeout)
        try:
            data, _ = self.sock.recvfrom(2048)
        except TimeoutError:
            return None
        return w.decode_haptic_tele(data)

    def run(self, seconds: float, each=None) -> list[tuple[float, w.HapticReply]]:
        """Send at ~1 kHz for ``seconds`` (realtime); return (send time, reply) pairs."""
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if each is not None:
                each()
            t = time.monotonic()
            self.send()
            r = self.reply(0.05)
            if r is not None:
                out.append((t, r))
            time.sleep(max(0.0, 0.001 - (time.monotonic() - t)))
        return out

    def close(self) -> None:
        self.sock.close()


def test_realtime_saturates_then_ramps_to_zero_when_the_command_goes_stale(gateway) -> None:
    node, session = gateway("realtime")
    haptic = declare_publisher(session, node.keys.haptic)
    robot = declare_publisher(
        session, node.keys.rec(node.keys.robot_state)
    )  # what the gateway watches
    humans = Subscription(session, node.keys.human_state, HumanState, capacity=8192)
    crio = Crio(node.address)

    def feed() -> None:
        haptic.put(HapticCommand(force=np.array([300.0, -500.0])))
        robot.put(RobotState())

    replies = crio.run(0.4, feed)
    assert len(replies) > 100
    forces = np.array([r.force for _t, r in replies])
    assert np.abs(forces[:, 0]).max() <= 120.0 and np.abs(forces[:, 1]).max() <= 80.0
    np.testing.assert_allclose(forces[-1], [120.0, -80.0])  # saturated
    # the inputs stop: replies keep coming, the force is zero within 50 + 100 ms
    t_stop = time.monotonic()
    after = crio.run(0.3)
    zero_at = [t - t_stop for t, r in after if not r.force.any()]
    assert zero_at and zero_at[0] <= 0.15 + 0.01
    assert after[-1][1].flags & HapticFlags.STALE and not after[-1][1].force.any()
    # one HumanState per valid packet, tick = seq
    time.sleep(0.1)
    got = humans.drain()
    assert len(got) == crio.seq
    assert [h.tick for h in got] == list(range(1, crio.seq + 1))
    crio.close()


def test_link_watchdog_lost_and_recovered(gateway) -> None:
    node, session = gateway("realtime")
    events = Subscription(session, node.keys.events, Event)
    crio = Crio(node.address)
    crio.run(0.15)
    assert node.state == "active"
    time.sleep(0.2)  # > 50 ms without a packet
    assert node.state == "degraded"
    crio.run(0.1)
    assert node.state == "active"
    time.sleep(0.15)  # and lost again once the packets stop for good
    kinds = [e.kind for e in events.drain() if e.source == "hmi_gateway"]
    assert kinds == ["hmi_lost", "hmi_recovered", "hmi_lost"]
    assert node.counters["hmi_lost"] == 2
    crio.close()


def test_estop_ramps_to_zero_and_clear_restores(gateway) -> None:
    node, session = gateway("realtime")
    haptic = declare_publisher(session, node.keys.haptic)
    robot = declare_publisher(
        session, node.keys.rec(node.keys.robot_state)
    )  # what the gateway watches
    crio = Crio(node.address)

    def feed() -> None:
        haptic.put(HapticCommand(force=np.array([50.0, 20.0])))
        robot.put(RobotState())

    crio.run(0.2, feed)
    assert control(session, node.keys, "hmi_gateway", "estop")["ok"]
    t0 = time.monotonic()
    during = crio.run(0.2, feed)
    late = [r for t, r in during if t - t0 > 0.11]
    assert late and all(not r.force.any() and r.flags & HapticFlags.ESTOP for r in late)
    assert control(session, node.keys, "hmi_gateway", "clear_estop")["ok"]
    again = crio.run(0.2, feed)
    np.testing.assert_allclose(again[-1][1].force, [50.0, 20.0])
    crio.close()


def test_fault_event_from_another_service_ramps_to_zero(gateway) -> None:
    node, session = gateway("realtime")
    haptic = declare_publisher(session, node.keys.haptic)
    robot = declare_publisher(
        session, node.keys.rec(node.keys.robot_state)
    )  # what the gateway watches
    ev = declare_publisher(session, node.keys.events, qos="event")
    crio = Crio(node.address)

    def feed() -> None:
        haptic.put(HapticCommand(force=np.array([-60.0, 0.0])))
        robot.put(RobotState())

    crio.run(0.2, feed)
    ev.put(Event(kind="fault", source="controller", payload={"reason": "qp"}))
    replies = crio.run(0.25, feed)
    assert not replies[-1][1].force.any() and replies[-1][1].flags & HapticFlags.FAULT
    crio.close()


def _fake_reference(session, keys, stop: threading.Event, force_of_tick) -> threading.Thread:
    """Answers HumanState(k) with HapticCommand(k) and RobotState(k), as the stack would."""
    sub = Subscription(session, keys.human_state, HumanState)
    hap = declare_publisher(session, keys.haptic)
    rob = declare_publisher(session, keys.rec(keys.robot_state))  # what the gateway watches

    def run() -> None:
        while not stop.is_set():
            for h in sub.drain():
                rob.put(RobotState(tick=h.tick))
                hap.put(HapticCommand(tick=h.tick, force=np.asarray(force_of_tick(h.tick))))
            time.sleep(0.0002)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def test_lockstep_replies_with_the_command_of_the_packets_tick(gateway) -> None:
    node, session = gateway("lockstep")
    stop = threading.Event()
    _fake_reference(session, node.keys, stop, lambda k: [1000.0 if k > 50 else 0.0, 0.5 * k])
    crio = Crio(node.address)
    forces = []
    for _ in range(200):
        k = crio.send()
        r = crio.reply(2.0)
        assert r is not None and r.seq == k
        forces.append(r.force.copy())
    stop.set()
    f = np.array(forces)
    # deterministic: slew 2 N per tick from tick 51, saturated at 120; y follows 0.5 k
    # until the 80 N limit
    np.testing.assert_allclose(f[49, 0], 0.0)
    np.testing.assert_allclose(f[60, 0], 2.0 * (61 - 50), atol=1e-4)
    np.testing.assert_allclose(f[150:, 0], 120.0)
    np.testing.assert_allclose(f[100, 1], 0.5 * 101, atol=1e-4)
    np.testing.assert_allclose(f[199, 1], 80.0)
    crio.close()


def test_lockstep_timeout_is_a_fault_and_the_force_ramps_to_zero(gateway, make_cfg) -> None:
    base = make_cfg(HmiGatewayConfig)
    node, session = gateway("lockstep", timing=dataclasses.replace(
        base.timing, mode="lockstep", lockstep_timeout_s=0.3))  # fmt: skip
    events = Subscription(session, node.keys.events, Event)
    stop = threading.Event()
    _fake_reference(session, node.keys, stop, lambda k: [40.0, 0.0])
    crio = Crio(node.address)
    for _ in range(100):
        crio.send()
        assert crio.reply(2.0) is not None
    stop.set()  # the reference dies
    time.sleep(0.05)
    crio.send()
    r = crio.reply(2.0)
    assert r is not None and r.flags & HapticFlags.FAULT
    forces = [r.force[0]]
    for _ in range(40):  # 40 more ticks: 40 ms of lockstep time at 2000 N/s
        crio.send()
        forces.append(crio.reply(1.0).force[0])
    assert forces[-1] == 0.0
    assert np.all(np.diff(forces) <= 0)
    time.sleep(0.1)
    assert "fault" in [e.kind for e in events.drain()]
    assert node.state == "faulted"
    crio.close()


def test_last_packet_before_exit_carries_zero_force(gateway) -> None:
    node, session = gateway("realtime")
    haptic = declare_publisher(session, node.keys.haptic)
    robot = declare_publisher(
        session, node.keys.rec(node.keys.robot_state)
    )  # what the gateway watches
    crio = Crio(node.address)

    def feed() -> None:
        haptic.put(HapticCommand(force=np.array([100.0, -70.0])))
        robot.put(RobotState())

    crio.run(0.2, feed)
    stopper = threading.Timer(0.05, node.stop)
    stopper.start()
    replies = crio.run(0.4, feed)
    # whatever came last (a ramp reply or the final unsolicited one) has zero force
    while (r := crio.reply(0.2)) is not None:
        replies.append((0.0, r))
    last = replies[-1][1]
    assert not last.force.any() and last.flags & HapticFlags.SHUTDOWN
    assert node.sent_zero_on_exit
    forces = np.array([r.force for _t, r in replies])
    assert np.abs(np.diff(forces[:, 0])).max() <= 2000.0 * 0.05  # no jump beyond the slew
    crio.close()
