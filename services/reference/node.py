"""ReferenceNode: the reference core wired to Zenoh (DESIGN sections 3, 5 and 8).

lockstep: the loop is driven by HumanState ticks. At tick k it waits HumanState(k) and
RobotState(k - 1), steps the core and publishes Reference(k) and HapticCommand(k). If the
pilot's HumanState does not come within the lockstep timeout (a fault, reported by the
input), the node stops waiting for it: each tick then takes HumanState(k) only if it is
already there, the core sees the pilot go stale after ``standstill.stale_timeout_s`` of
simulated time and brings the robot to rest, and a HumanState of the current tick puts
it back in step. A missing RobotState is waited for (the robot side owns time).

realtime: paced at 1/dt; each tick takes the newest HumanState and RobotState (or none),
the core holds the last ones and declares the pilot stale after 100 ms without data. The
inputs are aged on this process's monotonic clock; the outputs are stamped on the robot's
time: the newest RobotState's tick plus the ticks elapsed since it arrived (tick -1
before the first RobotState). See docs/architecture.md, "Time".

Engagement (services/reference/engagement.py): the robot stands until `engage`; the
launcher's `run` sends it before the clocks start. In lockstep the wait for the first
HumanState answers control requests, so an engage sent then takes effect from tick 0.

ctl ops: engage {on, at_tick}, disengage {at_tick}, reset {tick}, standstill {on}, info
(``at_tick``: armed, taken at that tick). Events: engage, step_start, touchdown,
pilot_stale, pilot_resumed (from the core), fault (lockstep timeouts, from the inputs).
Health counters: ``engagement`` (0 standby, 1 engaging,
2 engaged, 3 disengaging).

On the e-stop (tele/{robot}/estop) the HapticCommand asks no force (flag ESTOP) until
ctl clear_estop; the Reference goes on (the controller holds its safe damping).
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from common.dataflow import delay
from common.messages import HapticFlags, HumanState, RobotState
from common.runtime.inputs import LockstepTimeout
from common.runtime.node import Node
from common.runtime.pacing import Pacer

from .config import ReferenceConfig
from .core import ReferenceCore, ReferenceOutput
from .engagement import STATE_CODE

# Lockstep delays of this node's inputs (ticks), declared once in common/dataflow.py
HUMAN_DELAY = delay("human_state")
ROBOT_DELAY = delay("robot_state_to_reference")

log = logging.getLogger(__name__)


class ReferenceNode(Node):
    SERVICE = "reference"

    def __init__(self, cfg: ReferenceConfig, session: Any = None, bus=None) -> None:
        self.core = ReferenceCore(cfg)  # bad config fails before any Zenoh
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: ReferenceConfig = cfg
        self.ref_pub = self.publisher(self.keys.reference, qos="control")
        self.haptic_pub = self.publisher(self.keys.haptic, qos="control")
        if self.lockstep:
            self.human_in = self.lockstep_input(self.keys.human_state, HumanState)
            self.robot_in = self.lockstep_input(self.keys.robot_state, RobotState)
            # Read without blocking while the pilot is lost (a ring of one, decoded on poll).
            self.human_probe = self.latest_input(self.keys.human_state, HumanState)
        else:
            self.human_in = self.latest_input(self.keys.human_state, HumanState)
            self.robot_in = self.latest_input(self.keys.robot_state, RobotState)
        self.tick = 0
        self.pilot_lost = False  # lockstep: stopped waiting for the pilot
        self.last_output: ReferenceOutput | None = None
        self._pending_engage: tuple[int, bool] | None = None  # (at tick, on)
        self.stamp = -1  # the tick of the last outputs (realtime: on the robot's time)
        self._core_failing = False

    # -- loop -------------------------------------------------------------------------
    def _publish(self, out: ReferenceOutput) -> None:
        if out.reference is not None:  # None: standby before the robot's state is known
            self.ref_pub.put(out.reference)
        if self.estopped:  # no force asked of the pilot (the gateway zeroes it too)
            flags = out.haptic.flags | HapticFlags.ESTOP
            out.haptic = out.haptic.replace(force=np.zeros(2), flags=flags)
        self.haptic_pub.put(out.haptic)
        stamp = out.haptic
        for kind, payload in out.events:
            self.event(kind, tick=stamp.tick, t=stamp.t, **payload)
            if kind == "pilot_stale":
                self.set_state("degraded")
            elif kind == "pilot_resumed" and self.state == "degraded":
                self.set_state("active")
        self.last_output = out

    def on_estop(self, event) -> int:
        return self.stamp

    def _human_lockstep(self, tick: int) -> HumanState | None:
        if self.pilot_lost:
            msg = self.human_probe.poll()
            if msg is None or msg.tick != tick:
                return None
            self.pilot_lost = False  # back in step: wait for the pilot again from k + 1
            self.count("pilot_recovered")
            return msg
        if self.human_in.received == 0:
            return self._first_human(tick)
        try:
            return self.human_in.wait_for(tick)  # timing.lockstep_timeout_s
        except LockstepTimeout:
            if self.stopping.is_set():
                raise
            self.pilot_lost = True
            self.count("pilot_lost")
            return None

    def _step(self, human, robot, tick: int, t: float) -> ReferenceOutput:
        """The core's tick; a bug in it (it should not raise) holds the last Reference with
        zero haptic force and one fault event per episode, instead of killing the loop."""
        try:
            out = self.core.step(human, robot, tick, t)
        except Exception as exc:
            self.count("core_errors")
            if not self._core_failing:
                log.exception("reference core raised at tick %d", tick)
                self.fault("reference core error", error=f"{type(exc).__name__}: {exc}")
            self._core_failing = True
            return self.core._hold_last(tick, tick * self.cfg.timing.dt, False)
        self._core_failing = False
        return out

    def _engage(self, on: bool) -> str:
        before = self.core.engagement.state
        state = self.core.engage(on)
        if state != before:
            self.event("engage", tick=self.stamp, t=self.stamp * self.cfg.timing.dt,
                       state=state, requested=on)  # fmt: skip
        return state

    def _take_pending(self, tick: int) -> None:
        pending = self._pending_engage
        if pending is not None and tick >= pending[0]:
            self._pending_engage = None
            self._engage(pending[1])

    def _first_human(self, tick: int) -> HumanState | None:
        """Lockstep start: wait for the pilot's first HumanState while answering control
        requests (an engage sent before the clocks start must not wait for tick 0)."""
        end = time.monotonic() + self.cfg.lockstep.startup_timeout_s
        while not self.stopping.is_set():
            msg = self.human_in.poll_for(tick)
            if msg is not None:
                return msg
            self.process_control()
            if time.monotonic() > end:
                self.pilot_lost = True
                self.count("pilot_lost")
                self.fault("lockstep_timeout", key=self.human_in.key, tick=tick)
                return None
            self.stopping.wait(0.0005)
        raise LockstepTimeout(self.human_in.key, tick, 0.0)

    def loop_lockstep(self) -> None:
        clock = time.perf_counter
        dt = self.cfg.timing.dt
        while not self.stopping.is_set():
            self.process_control()
            tick = self.tick
            lost = self.pilot_lost
            human = None if lost else self._human_lockstep(tick - HUMAN_DELAY)
            while True:
                try:
                    robot = self.robot_in.wait_for(tick - ROBOT_DELAY)
                    break
                except LockstepTimeout:
                    if self.stopping.is_set():
                        return
                    self.process_control()  # already a fault; keep waiting for the robot
            if lost:  # after the robot's state: a returning pilot has had time to send
                human = self._human_lockstep(tick - HUMAN_DELAY)
            self.stamp = tick
            self._take_pending(tick)
            t0 = clock()
            out = self._step(human, robot, tick, tick * dt)
            self.record_tick(clock() - t0)
            self._publish(out)
            self.tick = tick + 1

    def loop_realtime(self) -> None:
        clock = time.perf_counter
        dt = self.cfg.timing.dt
        pacer = Pacer(dt)
        start = time.monotonic()
        robot_tick, robot_at = 0, None  # the newest RobotState's tick, when it arrived
        while not self.stopping.is_set():
            self.process_control()
            pacer.wait()
            t0 = clock()
            now = time.monotonic()
            human = self.human_in.poll()
            robot = self.robot_in.poll()
            if robot is not None:
                robot_tick, robot_at = robot.tick, now
            # stamped on the robot's time (the sim's tick), aged on this clock
            # -1 (no tick, DESIGN 4) until the robot's time is known
            tick = -1 if robot_at is None else robot_tick + int((now - robot_at) / dt)
            self.stamp = tick
            self._take_pending(tick)
            out = self._step(human, robot, tick, now - start)
            self.record_tick(clock() - t0)
            self._publish(out)
            self.tick += 1
            self.counters["overruns"] = pacer.overruns

    # -- control ------------------------------------------------------------------------
    def handle_control(self, op: str, args: dict) -> dict:
        core = self.core
        if op in ("engage", "disengage"):
            on = op == "engage" and bool(args.get("on", True))
            at_tick = args.get("at_tick")
            if at_tick is not None and int(at_tick) > self.stamp:
                # armed: taken at that tick (lockstep: the same tick every run)
                self._pending_engage = (int(at_tick), on)
                return {"engagement": core.engagement.state, "at_tick": int(at_tick)}
            return {"engagement": self._engage(on)}
        if op == "reset":
            core.reset()
            core.engagement.reset()  # a reset reference stands until engaged again
            core.standby.target = None
            self.tick = int(args.get("tick", 0))
            self.pilot_lost = False
            self.event("reset", tick=self.tick)
            return {"tick": self.tick}
        if op == "standstill":
            on = bool(args.get("on", True))
            core.request_standstill(on)
            self.event("info", tick=self.tick, standstill=on)
            return {"standstill": on}
        if op == "info":
            hwr = core.hwr
            return {
                "tick": self.tick,
                "phase": hwr.phase,
                "step_index": hwr.step_index,
                "hwr_world_x": hwr.world_x,
                "t_ssp": core.gait.t_ssp,
                "t_dsp": core.gait.t_dsp,
                "z_cl": core.gait.z_cl,
                "stale": core.stale,
                "autonomous": core.autonomous,
                "pilot_lost": self.pilot_lost,
                "engagement": core.engagement.state,
            }
        raise ValueError(
            f"unknown op {op!r}; allowed: engage, disengage, reset, standstill, info, status"
        )

    def health_message(self):
        self.counters["engagement"] = STATE_CODE[self.core.engagement.state]
        return super().health_message()
