"""The e-stop: one key, tele/{robot}/estop, that every service obeys. `telelocomotion estop`
(or `ctl SERVICE estop` on any one service) reaches every service over a real Zenoh
router; each goes to its safe state, reports it once (an `estop` Event of its own, the
`estopped` Health counter), and nothing bounces."""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import pytest

from common.config import TimingConfig
from common.keys import Keys
from common.messages import Event, HapticCommand
from common.runtime.client import Subscription, control
from common.runtime.session import open_session
from deploy.status import ESTOP_REPEATS, estop_main
from services.controller.config import ControllerConfig
from services.controller.node import ControllerNode
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.node import HmiGatewayNode
from services.sim.config import SimConfig
from services.sim.node import SimNode
from tests.stack import InProcessStack

pytestmark = pytest.mark.alone

KEYS = Keys("tello")


def _realtime(cfg):
    return dataclasses.replace(cfg, timing=dataclasses.replace(TimingConfig(), mode="realtime"))


def _wait(cond, timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def _estop_args(router: str) -> argparse.Namespace:
    return argparse.Namespace(router=router, robot="tello", reason="test")


def _by_source(events: list[Event], active: bool = True) -> dict[str, int]:
    seen = [e for e in events if e.kind == "estop" and e.payload.get("active") == active]
    return {s: sum(1 for e in seen if e.source == s) for s in {e.source for e in seen}}


@pytest.fixture
def three(make_cfg, zenoh_cfg):
    """sim, controller and gateway (realtime, no traffic), and an observer session."""
    gw_cfg = make_cfg(HmiGatewayConfig)
    gw_cfg = dataclasses.replace(gw_cfg, udp=dataclasses.replace(gw_cfg.udp, bind_port=0))
    nodes = [
        SimNode(_realtime(make_cfg(SimConfig))),
        ControllerNode(_realtime(make_cfg(ControllerConfig))),
        HmiGatewayNode(_realtime(gw_cfg)),
    ]
    watcher = open_session(zenoh_cfg)
    events = Subscription(watcher, KEYS.events, Event)
    orders = Subscription(watcher, KEYS.estop, Event)
    try:
        for n in nodes:
            n.start()
        time.sleep(0.5)
        yield nodes, watcher, events, orders
    finally:
        for n in nodes:
            n.stop()
        for n in nodes:
            assert n.join(5.0)
        events.undeclare()
        orders.undeclare()
        watcher.close()


def test_estop_command_stops_sim_controller_and_gateway(three, router_endpoint):
    (sim, controller, gateway), _, events, orders = three
    assert not sim.core.estopped and not controller.core.faulted and not gateway.core.estop
    assert estop_main(_estop_args(router_endpoint)) == 0
    assert _wait(lambda: sim.core.estopped and controller.core.faulted and gateway.core.estop)
    assert controller.core.fault_reason == "estop"
    time.sleep(0.5)  # would an e-stop bounce between the services?
    # the operator's repeats on the e-stop key, and nobody else's (a fresh session's first
    # put may miss a subscriber whose route it has not learnt yet: the repeats are for that)
    orders_seen = _by_source(orders.drain())
    assert set(orders_seen) == {"operator"} and orders_seen["operator"] >= ESTOP_REPEATS - 1
    # each service reports it once, on the events key
    assert _by_source(events.drain()) == {"sim": 1, "controller": 1, "hmi_gateway": 1}
    for n in (sim, controller, gateway):
        assert n.counters["estopped"] == 1
        assert ESTOP_REPEATS - 1 <= n.counters["estop_received"] <= ESTOP_REPEATS


def test_ctl_estop_on_one_service_stops_every_service_and_clearing_is_per_service(three):
    (sim, controller, gateway), watcher, events, orders = three
    reply = control(watcher, KEYS, "sim", "estop", reason="bench")
    assert reply == {"ok": True, "estop": True}
    assert _wait(lambda: sim.core.estopped and controller.core.faulted and gateway.core.estop)
    time.sleep(0.3)
    sent = orders.drain()
    assert [(e.source, e.payload["reason"]) for e in sent] == [("sim", "bench")]
    assert _by_source(events.drain()) == {"sim": 1, "controller": 1, "hmi_gateway": 1}
    # clearing one service leaves the others in their safe state
    assert control(watcher, KEYS, "sim", "clear_estop")["ok"]
    assert _wait(lambda: not sim.core.estopped)
    assert controller.core.faulted and gateway.core.estop
    health = control(watcher, KEYS, "hmi_gateway", "status")["health"]
    assert health["counters"]["estopped"] == 1
    # the controller stands again only on reset (which leaves its e-stop)
    assert control(watcher, KEYS, "controller", "clear_estop")["ok"]
    assert controller.core.faulted
    assert control(watcher, KEYS, "controller", "reset")["ok"]
    assert not controller.core.faulted
    # a second e-stop is obeyed again by those that left the first
    assert control(watcher, KEYS, "hmi_gateway", "estop")["ok"]
    assert _wait(lambda: sim.core.estopped and controller.core.faulted)
    time.sleep(0.3)
    cleared = _by_source(events.drain(), active=False)
    assert cleared == {"sim": 1, "controller": 1}, cleared


@pytest.mark.slow
def test_estop_in_a_running_stack_every_service_reports_and_the_haptic_force_ends(
    router_endpoint, tmp_path
) -> None:
    """The whole stack walking in lockstep (the pilot on real UDP): after the e-stop every
    service reports it, the force the gateway sends is zero within its ramp and stays
    there, and the sim keeps simulating."""
    stack = InProcessStack(
        router_endpoint,
        "step-in-place",
        out=tmp_path,
        overrides={"hmi_gateway": ["record.every=1"]},
    )
    sent = Subscription(stack.observer.session, KEYS.rec(KEYS.haptic_sent), HapticCommand,
                        capacity=1 << 16)  # fmt: skip
    gateway = stack.nodes["hmi_gateway"]
    ramp_ticks = round(gateway.gcfg.haptic.ramp_s / gateway.cfg.timing.dt)
    haptic = []
    stack.start()
    try:
        stack.run_until(1500, wall_timeout=120.0)
        haptic.extend(sent.drain())
        assert estop_main(_estop_args(router_endpoint)) == 0
        at = stack.sim.core.tick
        stack.run_until(at + 1000, wall_timeout=120.0)
        haptic.extend(sent.drain())
    finally:
        sent.undeclare()
        joined = stack.stop()
    assert all(joined.values()), joined
    reports = {e.source: e for e in stack.kinds("estop") if e.payload.get("active")}
    assert set(reports) == set(stack.nodes), reports  # every service, once
    assert all(e.payload["by"] == "operator" for e in reports.values())
    assert stack.sim.core.tick >= at + 999  # the sim went on
    assert stack.nodes["controller"].core.fault_reason == "estop"
    took = reports["hmi_gateway"].tick
    before = [h for h in haptic if h.tick < took]
    after = [h for h in haptic if h.tick > took + ramp_ticks]
    assert any(np.abs(h.force).max() > 0.5 for h in before), "no force to stop"
    assert len(after) > 500 and all(not h.force.any() for h in after)
    assert reports["reference"].tick >= 0 and stack.nodes["reference"].estopped
