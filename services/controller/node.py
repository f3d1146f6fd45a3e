"""ControllerNode: the controller core wired to Zenoh (DESIGN sections 3, 5 and 8).

In: RobotState (lockstep: the state of tick k), Reference (lockstep: Reference(k-1), or the
newest one with ``node.reference_input = "latest"``; realtime: the newest, zero-order hold).
Out: MotorCommand(k) answering RobotState(k) (control QoS), ControllerStatus (bulk),
Events (step_start, touchdown, fall, fault).

ctl ops: reset (clear a fault, stand again), info (and the base's estop, clear_estop).
On the e-stop (tele/{robot}/estop, docs/architecture.md "E-stop") it faults to its safe
damping command; only ctl reset makes it stand again (clear_estop alone does not).
"""

from __future__ import annotations

import time
from typing import Any

from common.messages import Reference, RobotState
from common.runtime.node import Node
from common.runtime.ticks import Output, Retry, Stage, TickPlan
from services.controller.config import ControllerConfig
from services.controller.core import ControllerCore


class ControllerNode(Node):
    SERVICE = "controller"

    def __init__(self, cfg: ControllerConfig, session: Any = None, bus=None) -> None:
        self.core = ControllerCore(cfg)  # model and QP built before any Zenoh
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: ControllerConfig = cfg
        self.cmd_pub = self.output("motor_command")
        # ControllerStatus at 1 kHz only while someone subscribes; its recording copy always.
        self.status_pub = self.output("controller_status", only_when_matched=True)
        self.state_port = self.port("robot_state", on_timeout=self._state_late)
        latest = cfg.node.reference_input == "latest"
        self.ref_port = self.port(
            "reference", on_timeout=self._reference_late, delay=None if latest else "edge",
            timeout=cfg.node.reference_timeout_s,
        )  # fmt: skip
        self._ref: Reference | None = None
        self.last_tick = -1  # of the last command: the tick an e-stop is reported at

    # -- the tick -------------------------------------------------------------------------
    def tick_plan(self) -> TickPlan:
        # realtime: each RobotState is a tick; the newest Reference is held between them
        return TickPlan(
            [
                Stage(
                    self._control,
                    (self.state_port, self.ref_port),
                    outputs=("motor_command", "controller_status"),
                )
            ],
            clock=self.state_port,
            clock_timeout_s=self.cfg.node.state_timeout_s,
        )

    def _state_late(self, tick: int) -> None:
        latest = self.state_port.inp.latest
        if latest is not None and latest.tick > tick:
            self.count("resync")
            raise Retry(latest.tick)  # the sim moved on (or restarted): follow it
        raise Retry

    def _reference_late(self, tick: int) -> Reference | None:
        self.count("reference_timeouts")
        return None  # the last reference is held (zero-order hold)

    def _stale_reference(self) -> bool:
        return self.ref_port.inp.age() > self.cfg.timing.stale_s

    def _control(self, tick: int, state: RobotState | None, ref: Reference | None) -> Output | None:
        if state is None:
            raise Retry
        if ref is not None:
            self._ref = ref
        elif not self.lockstep and self._ref is not None and self._stale_reference():
            self.count("stale_reference")
        want_status = self.status_pub.wanted(tick)
        t0 = time.perf_counter()
        cmd, status, events = self.core.step(state, self._ref, tick, with_status=want_status)
        self.last_tick = tick
        dt = time.perf_counter() - t0
        out = Output(tick, cmd.t, [("motor_command", cmd)], events or [])
        if want_status and status is not None:
            status = status.replace(tick_compute_time=dt)
            out.messages.append(("controller_status", status))
        if self.core.faulted:
            if self.state != "faulted":
                self.set_state("faulted")
        elif self.state == "faulted":
            self.set_state("active")
        return out

    # -- control ------------------------------------------------------------------------
    def on_estop(self, event) -> int:
        if not self.core.faulted:  # already in the safe state otherwise
            self.core.fault("estop")
            self.set_state("faulted")
        return self.last_tick

    def handle_control(self, op: str, args: dict) -> dict:
        core = self.core
        if op == "reset":
            core.reset()
            self.clear_estop(by="reset")  # standing again is leaving the e-stop
            self.set_state("active")
            self.event("reset", source_op="reset")
        elif op != "info":
            raise ValueError(
                f"unknown op {op!r}; allowed: reset, info, status, estop, clear_estop, start"
            )
        return {
            "state": core.sm.state,
            "faulted": core.faulted,
            "fault_reason": core.fault_reason,
            "ticks": core.n_ticks,
            "qp_solved": core.n_qp_solved,
            "qp_failed": core.n_qp_failed,
            "solver": self.cfg.qp.solver,
        }
