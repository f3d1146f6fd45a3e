"""ReferenceNode: the reference core wired to Zenoh (DESIGN sections 3, 5 and 8).

lockstep: the loop is driven by HumanState ticks. At tick k it waits HumanState(k) and
RobotState(k - 1), steps the core and publishes Reference(k) and HapticCommand(k). If the
pilot's HumanState does not come within the lockstep timeout (a fault, reported by the
input), the node stops waiting for it: each tick then takes HumanState(k) only if it is
already there, the core sees the pilot go stale after ``standstill.stale_timeout_s`` of
simulated time and brings the robot to rest, and a HumanState of the current tick puts
it back in step. A missing RobotState is waited for (the robot side owns time).

realtime: paced at 1/dt; each tick takes the newest HumanState and RobotState (or none),
the core holds the last ones and declares the pilot stale after 100 ms without data.
Periods the loop missed pass in its next tick (``realtime.max_catch_up_ticks``; the core's
``ticks``), so the pilot's phase times stay on the wall clock. The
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

from common.messages import HapticFlags, HumanState, RobotState
from common.runtime.node import Node
from common.runtime.ticks import Output, Retry, Stage, TickPlan

from .config import ReferenceConfig
from .core import ReferenceCore, ReferenceOutput
from .engagement import STATE_CODE

log = logging.getLogger(__name__)


class ReferenceNode(Node):
    SERVICE = "reference"

    def __init__(self, cfg: ReferenceConfig, session: Any = None, bus=None) -> None:
        self.core = ReferenceCore(cfg)  # bad config fails before any Zenoh
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: ReferenceConfig = cfg
        self.output("reference")
        self.output("haptic")
        self.human_port = self.port("human_state", on_timeout=self._human_late)
        self.robot_port = self.port("robot_state_to_reference", on_timeout=self._robot_late)
        self.tick = 0
        self.pilot_lost = False  # lockstep: stopped waiting for the pilot
        self.last_output: ReferenceOutput | None = None
        self._pending_engage: tuple[int, bool] | None = None  # (at tick, on)
        self.stamp = -1  # the tick of the last outputs (realtime: on the robot's time)
        self._core_failing = False
        self._robot_tick, self._robot_at = 0, None  # realtime: the newest RobotState's
        self._t_start = time.monotonic()  # tick and when it arrived; the core's clock

    # -- the tick -------------------------------------------------------------------------
    def tick_plan(self) -> TickPlan:
        # The robot's state before the pilot's: while the pilot is lost, a returning pilot
        # has had the robot's time to send (both are waited for otherwise: same values).
        stage = Stage(self._tick, (self.robot_port, self.human_port), paced=True,
                      outputs=("reference", "haptic"))  # fmt: skip
        self._t_start = time.monotonic()  # realtime: the origin of the core's clock
        return TickPlan(
            [stage],
            first_tick=self.tick,
            await_first=self.human_port if self.lockstep else None,
            await_first_s=self.cfg.lockstep.startup_timeout_s,
            on_await_timeout=self._pilot_absent,
        )

    def _human_late(self, tick: int) -> None:
        self._lose_pilot()
        return None

    def _robot_late(self, tick: int) -> None:
        raise Retry  # already a fault; the robot side owns time: keep waiting for it

    def _lose_pilot(self) -> None:
        # stop waiting for the pilot: take HumanState(k) only if it is already here
        self.pilot_lost = True
        self.human_port.window = 0
        self.count("pilot_lost")

    def _pilot_absent(self) -> None:
        self._lose_pilot()
        self.fault("lockstep_timeout", key=self.human_port.inp.key, tick=self.tick)

    def _tick(
        self, tick: int, robot: RobotState | None, human: HumanState | None, missed: int = 0
    ) -> Output:
        dt = self.cfg.timing.dt
        ticks = 1
        if self.lockstep:
            if self.pilot_lost and human is not None:
                self.pilot_lost = False  # back in step: wait for the pilot again from k + 1
                self.human_port.window = None
                self.count("pilot_recovered")
            t = tick * dt
        else:
            now = time.monotonic()
            if robot is not None:
                self._robot_tick, self._robot_at = robot.tick, now
            # stamped on the robot's time (the sim's tick), aged on this clock
            # -1 (no tick, DESIGN 4) until the robot's time is known
            at = self._robot_at
            tick = -1 if at is None else self._robot_tick + int((now - at) / dt)
            t = now - self._t_start
            # the periods this loop missed pass in this tick (the phase clocks keep the
            # wall clock: a loop that lost half its periods timed the pilot's 0.25 s
            # swings at 0.1 s, and the robot fell in place)
            ticks += self.catch_up(missed, self.cfg.realtime.max_catch_up_ticks)
        self.stamp = tick
        self._take_pending(tick)
        return self._output(self._step(human, robot, tick, t, ticks))

    def _output(self, out: ReferenceOutput) -> Output:
        msgs: list[tuple[str, Any]] = []
        if out.reference is not None:  # None: standby before the robot's state is known
            msgs.append(("reference", out.reference))
        if self.estopped:  # no force asked of the pilot (the gateway zeroes it too)
            flags = out.haptic.flags | HapticFlags.ESTOP
            out.haptic = out.haptic.replace(force=np.zeros(2), flags=flags)
        msgs.append(("haptic", out.haptic))
        for kind, _ in out.events:
            if kind == "pilot_stale":
                self.set_state("degraded")
            elif kind == "pilot_resumed" and self.state == "degraded":
                self.set_state("active")
        self.last_output = out
        return Output(out.haptic.tick, out.haptic.t, msgs, out.events)

    def on_estop(self, event) -> int:
        return self.stamp

    def _step(self, human, robot, tick: int, t: float, ticks: int = 1) -> ReferenceOutput:
        """The core's tick; a bug in it (it should not raise) holds the last Reference with
        zero haptic force and one fault event per episode, instead of killing the loop."""
        try:
            out = self.core.step(human, robot, tick, t, ticks)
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
