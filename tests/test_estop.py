"""The pub/sub e-stop: `telelocomotion estop` reaches the sim, the controller and the
gateway over a real Zenoh router, each goes to its safe state, and nothing ping-pongs."""

from __future__ import annotations

import argparse
import dataclasses
import time

from common.config import TimingConfig
from common.messages import Event
from common.node import Subscription, open_session
from deploy.status import ESTOP_REPEATS, estop_main
from services.controller.config import ControllerConfig
from services.controller.node import ControllerNode
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.node import HmiGatewayNode
from services.sim.config import SimConfig
from services.sim.node import SimNode


def _realtime(cfg):
    return dataclasses.replace(cfg, timing=dataclasses.replace(TimingConfig(), mode="realtime"))


def _wait(cond, timeout: float = 3.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def test_estop_event_stops_sim_controller_and_gateway(make_cfg, zenoh_cfg, router_endpoint):
    gw_cfg = make_cfg(HmiGatewayConfig)
    gw_cfg = dataclasses.replace(gw_cfg, udp=dataclasses.replace(gw_cfg.udp, bind_port=0))
    nodes = [
        SimNode(_realtime(make_cfg(SimConfig))),
        ControllerNode(_realtime(make_cfg(ControllerConfig))),
        HmiGatewayNode(_realtime(gw_cfg)),
    ]
    sim, controller, gateway = nodes
    watcher = open_session(zenoh_cfg)
    events = Subscription(watcher, sim.keys.events, Event)
    try:
        for n in nodes:
            n.start()
        time.sleep(0.5)
        assert not sim.core.estopped and not controller.core.faulted and not gateway.core.estop
        args = argparse.Namespace(router=router_endpoint, robot="tello", reason="test")
        assert estop_main(args) == 0
        assert _wait(lambda: sim.core.estopped and controller.core.faulted and gateway.core.estop)
        assert controller.core.fault_reason == "estop"
        time.sleep(0.5)  # would an e-stop bounce between the services?
        seen = [e for e in events.drain() if e.kind == "estop"]
        by_source = {s: sum(1 for e in seen if e.source == s) for s in {e.source for e in seen}}
        # the operator's repeats, then each service's own e-stop event once
        assert by_source == {"operator": ESTOP_REPEATS, "sim": 1, "controller": 1}, by_source
        assert sim.counters["estop_events"] >= 1
    finally:
        for n in nodes:
            n.stop()
        for n in nodes:
            assert n.join(5.0)
        events.undeclare()
        watcher.close()
