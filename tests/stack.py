"""Every service in one process, each with its own Zenoh session through a test router.

The pilot talks to the gateway over a real UDP socket on loopback. Used by the
integration tests (tests/test_integration.py) and handy from a REPL.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from common.config import ZenohConfig, load
from common.messages import Event, RobotState
from common.runtime.client import LivelinessWatch, Subscription
from common.runtime.node import Node


def _cfg(cls: type, endpoint: str, mode: str, overrides: Sequence[str]) -> Any:
    cfg = load(cls, overrides=[f'timing.mode="{mode}"', *overrides], env={})
    return dataclasses.replace(cfg, zenoh=ZenohConfig(connect=[endpoint]))


class InProcessStack:
    """recorder (optional), sim, controller, reference, hmi_gateway, pilot, in one process."""

    def __init__(
        self,
        endpoint: str,
        scenario: str = "step-in-place",
        mode: str = "lockstep",
        out: Path | None = None,
        overrides: dict[str, Sequence[str]] | None = None,
    ) -> None:
        from services.controller.config import ControllerConfig
        from services.controller.node import ControllerNode
        from services.hmi_gateway.config import HmiGatewayConfig
        from services.hmi_gateway.node import HmiGatewayNode
        from services.pilot.config import PilotConfig
        from services.pilot.node import PilotNode
        from services.recorder.config import RecorderConfig
        from services.recorder.node import RecorderNode
        from services.reference.config import ReferenceConfig
        from services.reference.node import ReferenceNode
        from services.sim.config import SimConfig
        from services.sim.node import SimNode

        ov = overrides or {}
        self.nodes: dict[str, Node] = {}
        if out is not None:
            self.nodes["recorder"] = RecorderNode(
                _cfg(
                    RecorderConfig,
                    endpoint,
                    mode,
                    [f'recorder.path="{out / "session.mcap"}"', *ov.get("recorder", ())],
                )
            )
        self.nodes["sim"] = SimNode(_cfg(SimConfig, endpoint, mode, ov.get("sim", ())))
        self.nodes["controller"] = ControllerNode(
            _cfg(ControllerConfig, endpoint, mode, ov.get("controller", ()))
        )
        self.nodes["reference"] = ReferenceNode(
            # the operator's engage from the start, as `telelocomotion run` sends it
            _cfg(ReferenceConfig, endpoint, mode, ["engage.auto=true", *ov.get("reference", ())])
        )
        gateway = HmiGatewayNode(
            _cfg(
                HmiGatewayConfig,
                endpoint,
                mode,
                ['udp.bind_host="127.0.0.1"', "udp.bind_port=0", *ov.get("hmi_gateway", ())],
            )
        )
        assert gateway.address[1] > 0, "the gateway did not bind a UDP port"
        self.nodes["hmi_gateway"] = gateway
        self.nodes["pilot"] = PilotNode(
            _cfg(
                PilotConfig,
                endpoint,
                mode,
                [
                    f'pilot.scenario="{scenario}"',
                    f"udp.gateway_port={gateway.address[1]}",
                    *ov.get("pilot", ()),
                ],
            )
        )
        self.observer = Node("observer", _cfg(RecorderConfig, endpoint, mode, ()))
        self.events = Subscription(self.observer.session, self.observer.keys.events, Event)
        self.states = Subscription(
            self.observer.session, self.observer.keys.robot_state, RobotState, capacity=1 << 16
        )
        self.event_log: list[Event] = []
        self.state_log: list[RobotState] = []

    @property
    def sim(self) -> Any:
        return self.nodes["sim"]

    def start(self, timeout: float = 20.0) -> None:
        watch = LivelinessWatch(self.observer.session, self.observer.keys)
        end = time.monotonic() + timeout
        while not set(self.nodes) <= watch.update():
            if time.monotonic() > end:
                raise TimeoutError(f"not alive: {set(self.nodes) - watch.alive}")
            time.sleep(0.02)
        watch.undeclare()
        time.sleep(0.5)  # peer links settle (see docs/architecture.md, start gate)
        for node in self.nodes.values():
            node.start()
        for node in self.nodes.values():
            node.started.set()

    def poll(self) -> None:
        self.event_log.extend(self.events.drain())
        self.state_log.extend(self.states.drain())

    def run_until(
        self,
        ticks: int,
        wall_timeout: float,
        stop_if: Callable[[InProcessStack], bool] = lambda s: False,
    ) -> None:
        end = time.monotonic() + wall_timeout
        while self.sim.core.tick < ticks:
            self.poll()
            if stop_if(self) or time.monotonic() > end:
                break
            for name, node in self.nodes.items():
                if node._loop_thread is not None and not node._loop_thread.is_alive():
                    raise RuntimeError(f"{name} loop ended (exit code {node.exit_code})")
            time.sleep(0.05)
        self.poll()

    def stop(self) -> dict[str, bool]:
        order = ["pilot", "hmi_gateway", "reference", "controller", "sim", "recorder"]
        for name in order:
            if name in self.nodes:
                self.nodes[name].stop()
        joined = {name: self.nodes[name].join(5.0) for name in order if name in self.nodes}
        self.poll()
        self.observer.close()
        return joined

    def kinds(self, kind: str, source: str | None = None) -> list[Event]:
        return [
            e for e in self.event_log if e.kind == kind and (source is None or e.source == source)
        ]
