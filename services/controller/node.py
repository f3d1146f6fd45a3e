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

from common.dataflow import delay
from common.messages import Reference, RobotState
from common.runtime.inputs import LockstepTimeout
from common.runtime.node import Node
from services.controller.config import ControllerConfig
from services.controller.core import ControllerCore

# Lockstep delays of this node's inputs (ticks), declared once in common/dataflow.py
STATE_DELAY = delay("robot_state")
REFERENCE_DELAY = delay("reference")


class ControllerNode(Node):
    SERVICE = "controller"

    def __init__(self, cfg: ControllerConfig, session: Any = None, bus=None) -> None:
        self.core = ControllerCore(cfg)  # model and QP built before any Zenoh
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: ControllerConfig = cfg
        self.cmd_pub = self.publisher(self.keys.motor_command, qos="control")
        # ControllerStatus at 1 kHz only while someone subscribes; its recording copy always.
        self.status_pub = self.publisher(
            self.keys.controller_status, qos="bulk", only_when_matched=True
        )
        if self.lockstep:
            self.state_in = self.lockstep_input(self.keys.robot_state, RobotState)
        else:
            self.state_in = self.latest_input(self.keys.robot_state, RobotState)
        if self.lockstep and cfg.node.reference_input == "lockstep":
            self.ref_in = self.lockstep_input(self.keys.reference, Reference)
        else:
            self.ref_in = self.latest_input(self.keys.reference, Reference)
        self._ref: Reference | None = None
        self.last_tick = -1  # of the last command: the tick an e-stop is reported at

    # -- loop -------------------------------------------------------------------------
    def loop_lockstep(self) -> None:
        tick = 0
        while not self.stopping.is_set():
            self.process_control()
            try:
                state = self.state_in.wait_for(tick - STATE_DELAY)
            except LockstepTimeout:
                if self.stopping.is_set():
                    return
                latest = self.state_in.latest
                if latest is not None and latest.tick > tick:
                    self.count("resync")
                    tick = latest.tick  # the sim moved on (or restarted): follow it
                continue
            if state is None:
                continue
            ref = self._reference_lockstep(tick)
            self._control(state, ref, tick)
            tick += 1

    def _reference_lockstep(self, tick: int) -> Reference | None:
        want = tick - REFERENCE_DELAY
        if want < 0:
            return None
        if self.cfg.node.reference_input == "latest":
            return self.ref_in.latest
        try:
            ref = self.ref_in.wait_for(want, timeout=self.cfg.node.reference_timeout_s)
        except LockstepTimeout:
            if self.stopping.is_set():
                return self._ref
            self.count("reference_timeouts")
            return self._ref  # hold the last reference (zero-order hold)
        if ref is not None:
            self._ref = ref
        return ref

    def loop_realtime(self) -> None:
        timeout = self.cfg.node.state_timeout_s
        while not self.stopping.is_set():
            self.process_control()
            state = self.state_in.wait(timeout)
            if state is None:
                self.count("late")
                continue
            newest = self.ref_in.poll()
            if newest is not None:
                self._ref = newest
            elif self._ref is not None and self.ref_in.age() > self.cfg.timing.stale_s:
                self.count("stale_reference")
            self._control(state, self._ref, state.tick)

    def _control(self, state: RobotState, ref: Reference | None, tick: int) -> None:
        t0 = time.perf_counter()
        want_status = self.status_pub.wanted(tick)
        cmd, status, events = self.core.step(
            state, ref, tick, seq=self.cmd_pub.next_seq(), with_status=want_status
        )
        self.cmd_pub.put(cmd)
        self.last_tick = tick
        dt = time.perf_counter() - t0
        self.record_tick(dt)
        if want_status and status is not None:
            self.status_pub.put(
                status.replace(seq=self.status_pub.next_seq(), tick_compute_time=dt)
            )
        for kind, payload in events:
            self.event(kind, tick=tick, t=cmd.t, **payload)
        if self.core.faulted:
            if self.state != "faulted":
                self.set_state("faulted")
        elif self.state == "faulted":
            self.set_state("active")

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
