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

from typing import Any

from common.messages import MotorCommand
from common.runtime.node import Node
from common.runtime.pacing import Pacer
from common.runtime.ticks import Output, Retry, Stage, Stop, TickPlan
from services.sim.config import SimConfig
from services.sim.core import SimCore


class SimNode(Node):
    SERVICE = "sim"

    def __init__(self, cfg: SimConfig, session: Any = None, bus=None) -> None:
        self.core = SimCore(cfg)  # before the base: a bad keyframe fails before any Zenoh
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cfg: SimConfig = cfg
        self.state_pub = self.output("robot_state")
        self.cmd_port = self.port("motor_command", on_timeout=self._command_late)
        self._damped = 0  # ticks damped since the controller was lost (lockstep)
        self._damp_pacer: Pacer | None = None
        self.paused = cfg.sim.start_paused
        self.steps = 0  # physics steps taken by this node (sim.max_ticks counts these)
        self._last_cmd: MotorCommand | None = None

    # -- the tick -------------------------------------------------------------------------
    def tick_plan(self) -> TickPlan:
        # RobotState(k) goes out before the sim waits for (lockstep) or sleeps to the
        # period and takes (realtime) the MotorCommand that answers it
        return TickPlan(
            [
                Stage(self._publish_state, outputs=("robot_state",)),
                Stage(self._step, (self.cmd_port,), paced=True),
            ],
            before_tick=self._before_tick,
        )

    def _before_tick(self) -> bool:
        self._publish_events()
        if self.paused:
            return False
        if self.cfg.sim.max_ticks > 0 and self.steps >= self.cfg.sim.max_ticks and self._done():
            raise Stop
        self.tick = self.core.tick  # the sim owns the robot's time (a reset moves it)
        return True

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

    def _publish_state(self, tick: int) -> Output:
        return Output(tick, messages=[("robot_state", self.core.state())])

    def _command_late(self, tick: int) -> MotorCommand | None:
        """Lockstep: MotorCommand(k) did not come (a fault, already reported). Before the
        first command this is the stack starting: republish RobotState(k) and wait again.
        After it, a dead controller must leave a safe robot, not a frozen one: joint damping
        on the wall clock, taking a recent command as soon as one comes back."""
        if self.steps == 0:
            raise Retry
        self.set_state("degraded")
        self.cmd_port.window = 50  # a controller that returns answers the queued states
        self._damped = 0
        self._damp_pacer = Pacer(self.cfg.timing.dt)
        return None

    def _step(self, tick: int, cmd: MotorCommand | None, missed: int = 0) -> None:
        if self.lockstep:
            self._step_lockstep(tick, cmd)
        else:
            self._step_realtime(tick, cmd, missed)

    def _step_lockstep(self, tick: int, cmd: MotorCommand | None) -> None:
        core = self.core
        if self.cmd_port.window is not None:  # damping until commands return
            if cmd is None:
                if self._done():
                    raise Stop
                core.step(None)  # None = joint damping (the motor model's safe state)
                self.steps += 1
                self._damped += 1
                self.count("damped_ticks")
                self._damp_pacer.wait()
                return
            self.cmd_port.window = None
            self.event("recovered", tick=core.tick, t=core.tick * core.dt,
                       key=self.keys.motor_command, damped_ticks=self._damped)  # fmt: skip
            self.set_state("active")
        elif self.state == "faulted":
            self.set_state("active")
            self.event("recovered", tick=tick, key=self.keys.motor_command)
        core.step(cmd)
        self.steps += 1

    def _step_realtime(self, tick: int, newest: MotorCommand | None, missed: int) -> None:
        if newest is not None:
            self._last_cmd = newest
            if newest.state_tick < tick:
                self.count("late")
        cmd = self._last_cmd
        if cmd is None and self.steps == 0:
            # No controller yet: the robot is held where it starts (a gantry), time does
            # not run; started before its controller, damped, it would sink and fall.
            self.count("held_ticks")
            return
        if cmd is not None and self.cmd_port.inp.age() > self.cfg.sim.stale_command_s:
            cmd = None
        if cmd is None:
            self.count("stale_commands")
            if self.state == "active":
                self.set_state("degraded")
        elif self.state == "degraded":
            self.set_state("active")
        # The periods this process lost (the CPU was elsewhere) pass for the robot too,
        # under the command it holds: sim time stays on the wall clock the pilot keeps.
        for _ in range(1 + self.catch_up(missed, self.cfg.sim.max_catch_up_ticks)):
            self.core.step(cmd)
            self.steps += 1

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
