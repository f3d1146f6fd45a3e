"""SimNode: the simulator core wired to Zenoh (DESIGN sections 3 and 5).

lockstep: publish RobotState(k), wait MotorCommand(k), step to k + 1. A missing command past
the lockstep timeout is a fault (reported by the input); the sim then republishes RobotState(k)
and keeps waiting, so a restarted controller can pick the run up again.

realtime: paced at 1/dt by the wall clock. Each tick publishes RobotState(k), sleeps to the
period, takes the newest command and steps; periods the process missed are stepped too,
under the held command (``sim.max_catch_up_ticks``), so sim time keeps the wall clock.
Until the first MotorCommand the robot is held at its start (no physics step, RobotState(0)
republished each period), whatever order the processes come up in. The last command is
held for
``sim.stale_command_s`` (20 ms); older than that the motors go to joint damping. A command
that answers a state older than the last one published is counted ``late``.

ctl ops: reset {keyframe}, pause, resume, push {force, duration, torque}, info (and the base's
estop, clear_estop). Events: fall, push, reset, fault (physics warnings), info (max_ticks).
On the e-stop (tele/{robot}/estop) the sim keeps simulating, its joints damped and motor
commands ignored until ctl clear_estop: the robot settles, the clock keeps running.
"""

from __future__ import annotations

import time
from typing import Any

from common.dataflow import delay
from common.messages import MotorCommand
from common.runtime.inputs import LockstepTimeout
from common.runtime.node import Node
from common.runtime.pacing import Pacer
from services.sim.config import SimConfig
from services.sim.core import SimCore

# Lockstep delays of this node's inputs (ticks), declared once in common/dataflow.py
COMMAND_DELAY = delay("motor_command")


class SimNode(Node):
    SERVICE = "sim"

    def __init__(self, cfg: SimConfig, session: Any = None, bus=None) -> None:
        self.core = SimCore(cfg)  # before the base: a bad keyframe fails before any Zenoh
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: SimConfig = cfg
        self.state_pub = self.publisher(self.keys.robot_state, qos="control")
        if self.lockstep:
            self.cmd_in = self.lockstep_input(self.keys.motor_command, MotorCommand)
        else:
            self.cmd_in = self.latest_input(self.keys.motor_command, MotorCommand)
        self.paused = cfg.sim.start_paused
        self.steps = 0  # physics steps taken by this node (sim.max_ticks counts these)
        self._last_cmd: MotorCommand | None = None

    # -- loop -------------------------------------------------------------------------
    def _done(self) -> bool:
        n = self.cfg.sim.max_ticks
        if n > 0 and self.steps >= n:
            self.event(
                "info",
                tick=self.core.tick,
                t=self.core.tick * self.core.dt,
                reason="max_ticks",
                ticks=self.steps,
            )
            return True
        return False

    def _publish_state(self) -> None:
        st = self.core.state()
        self.state_pub.put(st.replace(seq=self.state_pub.next_seq()))

    def loop_lockstep(self) -> None:
        # The 1 kHz path: attributes bound once, and the cheap tests (events queued, tick
        # budget reached) made here before calling out.
        clock = time.perf_counter
        core, cmd_in, stopping = self.core, self.cmd_in, self.stopping
        max_ticks = self.cfg.sim.max_ticks
        while not stopping.is_set():
            self.process_control()
            if core.events:
                self._publish_events()
            if self.paused:
                stopping.wait(0.005)
                continue
            if max_ticks > 0 and self.steps >= max_ticks and self._done():
                return
            tick = core.tick
            self._publish_state()
            try:
                cmd = cmd_in.wait_for(tick - COMMAND_DELAY)
            except LockstepTimeout:
                if self.stopping.is_set():
                    return
                # Already a fault (Event + Health). Before the first command this is the
                # stack starting: republish and wait. After it, a dead controller must
                # leave a safe robot, not a frozen one: damp on the wall clock until
                # commands return.
                if self.steps > 0:
                    self._damp_until_commanded()
                continue
            if self.state == "faulted":
                self.set_state("active")
                self.event("recovered", tick=tick, key=self.keys.motor_command)
            t0 = clock()
            core.step(cmd)
            self.steps += 1
            self.record_tick(clock() - t0)

    def _damp_until_commanded(self) -> None:
        """Lockstep fallback: joint damping paced at 1 kHz, until MotorCommand(k) arrives."""
        pacer = Pacer(self.cfg.timing.dt)
        self.set_state("degraded")
        damped = 0
        while not self.stopping.is_set():
            self.process_control()
            self._publish_events()
            # A controller that comes back answers the states it finds queued, a few ticks
            # behind the damping clock: take a recent one and lockstep catches up from it.
            cmd = self.cmd_in.poll_for(self.core.tick - COMMAND_DELAY, window=50)
            if cmd is not None:
                self.event("recovered", tick=self.core.tick, t=self.core.tick * self.core.dt,
                           key=self.keys.motor_command, damped_ticks=damped)  # fmt: skip
                self.set_state("active")
                self.core.step(cmd)
                self.steps += 1
                return
            if self._done():
                self.stopping.set()
                return
            if not self.paused:
                self.core.step(None)  # None = joint damping (the motor model's safe state)
                self.steps += 1
                damped += 1
                self.count("damped_ticks")
                self._publish_state()
            pacer.wait()

    def loop_realtime(self) -> None:
        clock = time.perf_counter
        pacer = Pacer(self.cfg.timing.dt)
        stale_s = self.cfg.sim.stale_command_s
        max_catch_up = max(0, self.cfg.sim.max_catch_up_ticks)
        while not self.stopping.is_set():
            self.process_control()
            self._publish_events()
            if self.paused:
                pacer.wait()
                continue
            if self._done():
                return
            tick = self.core.tick
            self._publish_state()
            missed = pacer.wait()
            t0 = clock()
            newest = self.cmd_in.poll()
            if newest is not None:
                self._last_cmd = newest
                if newest.state_tick < tick:
                    self.count("late")
            cmd = self._last_cmd
            if cmd is None and self.steps == 0:
                # No controller yet: the robot is held where it starts (a gantry), time does
                # not run; started before its controller, damped, it would sink and fall.
                self.count("held_ticks")
                continue
            if cmd is not None and self.cmd_in.age() > stale_s:
                cmd = None
            if cmd is None:
                self.count("stale_commands")
                if self.state == "active":
                    self.set_state("degraded")
            elif self.state == "degraded":
                self.set_state("active")
            # The periods this process lost (the CPU was elsewhere) pass for the robot too,
            # under the command it holds: sim time stays on the wall clock the pilot keeps.
            catch_up = min(missed, max_catch_up)
            if missed > max_catch_up:
                self.count("stalls")
            if catch_up:
                self.count("catch_up_ticks", catch_up)
            for _ in range(1 + catch_up):
                self.core.step(cmd)
                self.steps += 1
            self.record_tick(clock() - t0)
            self.counters["overruns"] = pacer.overruns

    def _publish_events(self) -> None:
        if not self.core.events:
            return
        for ev in self.core.pop_events():
            if ev.kind == "estop":
                continue  # the node base reports the e-stop and its clearing
            self.event(ev.kind, tick=ev.tick, t=ev.tick * self.core.dt, **ev.payload)

    # -- control ------------------------------------------------------------------------
    def on_estop(self, event) -> int:
        self.core.estop()  # joint damping until ctl clear_estop
        return self.core.tick

    def on_clear_estop(self) -> None:
        self.core.clear_estop()

    def handle_control(self, op: str, args: dict) -> dict:
        core = self.core
        if op == "reset":
            core.reset(args.get("keyframe"))
        elif op == "pause":
            self.paused = True
        elif op == "resume":
            self.paused = False
        elif op == "push":
            return {
                "tick": core.tick,
                **core.push(args.get("force"), args.get("duration"), args.get("torque")),
            }
        elif op == "info":
            pass
        else:
            raise ValueError(
                f"unknown op {op!r}; allowed: status, info, reset, pause, resume, push, estop, "
                "clear_estop, start"
            )
        self._publish_events()
        return {
            "tick": core.tick,
            "paused": self.paused,
            "estop": core.estopped,
            "fallen": core.fallen,
            "fall_reason": core.fall_reason,
        }

    def health_message(self):
        self.counters.update(self.core.counters)
        return super().health_message()
