"""The virtual pilot node: plays the cRIO over real UDP, reads RobotState as its eyes.

Lockstep: the pilot is the clock of the human side. It sends the packet of tick k only
after it has the reply to tick k-1, and uses RobotState(k-2) as what it sees. Realtime:
it sends at 1 kHz by the wall clock (Pacer) and uses the latest reply and RobotState.
"""

from __future__ import annotations

import dataclasses
import socket
from typing import Any

from common.dataflow import delay
from common.hmi_wire import Codec, HapticReply, HmiSample
from common.messages import RobotState
from common.runtime.node import Node
from common.runtime.ticks import Output, Port, Stage, TickPlan
from services.pilot.config import PilotConfig
from services.pilot.core import PilotCore, PilotOutput, lean_mapping
from services.pilot.human import HumanParams
from services.pilot.link import CrioLink
from services.pilot.resolve import resolve
from services.pilot.scenario import load_scenario

# Lockstep delays of this node's inputs (ticks), declared once in common/dataflow.py
VIEW_DELAY = delay("robot_view")


def human_params(cfg: PilotConfig) -> HumanParams:
    """The body the config describes (a scenario's [body] comes in through make_core)."""
    b = dataclasses.asdict(cfg.body)
    return HumanParams(
        mass=cfg.human.mass,
        lip_height=cfg.human.lip_height,
        g=cfg.g,
        foot_width=cfg.human.foot_width,
        **b,
    )


def make_core(cfg: PilotConfig) -> PilotCore:
    # the scenario's gait and [body] under the config's (services/pilot/resolve.py)
    scenario, hp = resolve(cfg, load_scenario(cfg.pilot.scenario))
    mapping = lean_mapping(
        scenario,
        hp,
        cfg.robot_model.lip_height,
        cfg.human.swing_on_z,
        cfg.human.contact_z,
        cfg.pilot.lean_mapping,
    )
    return PilotCore(
        scenario, hp, mapping, cfg.timing.dt, cfg.seed, start_wait_s=cfg.pilot.start_wait_s
    )


class PilotNode(Node):
    SERVICE = "pilot"

    def __init__(self, cfg: PilotConfig, session=None, bus=None, sock: Any = None) -> None:
        self.core = make_core(cfg)  # before the session: a bad scenario fails fast
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.pcfg = cfg
        self.codec = Codec(cfg.codec.name, cfg.codec.checksum)
        self.gateway = (cfg.udp.gateway_host, cfg.udp.gateway_port)
        # ``sock``: a placement's own (common/runtime/datagrams.py); else a UDP socket
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((cfg.udp.bind_host, cfg.udp.bind_port))
        self.sock = sock
        self.address = self.sock.getsockname()
        # the cRIO sample goes out on UDP (output crio_sample); its reply is an input
        self.link = CrioLink(self.sock, self.gateway, self.codec, self.counters, self.stopping,
                             cfg.timing.lockstep_timeout_s, cfg.udp.resend_s)  # fmt: skip
        self.outputs["crio_sample"] = self.link
        self.reply_port = Port(
            "haptic_reply", self.link, delay("haptic_reply"), on_timeout=self._reply_late
        )
        self.feedback = cfg.pilot.robot_feedback
        # The recording copy spares the sim a 1 kHz link (the gateway watches it too): the
        # pilot sees the newest copy at or before k - delay (held between copies).
        every = max(1, cfg.record.every)
        self.robot_port = (
            self.port("robot_view", on_timeout=self._robot_late,
                      want=lambda k: (k - VIEW_DELAY) - (k - VIEW_DELAY) % every)
            if self.feedback else None
        )  # fmt: skip
        self._view: RobotState | None = None  # realtime: the newest RobotState seen
        self.force = self.link.force  # what the pilot feels (the newest reply's force)
        self.tick = 0
        self._recoveries = 0
        self._reply_lost = False
        self.last_sample: HmiSample | None = None  # the cRIO sample of the last tick

    @property
    def replies(self) -> int:
        return self.link.received

    def _reply_late(self, tick: int) -> None:
        # Like a cRIO, keep sending: the pilot goes on without haptic feedback until
        # replies return (reported once per outage).
        self.force[:] = 0.0
        self.count("no_haptic_reply")
        if not self._reply_lost:
            self._reply_lost = True
            self.fault("no_haptic_reply", tick=tick)
        return None

    # -- one tick -----------------------------------------------------------------------
    def _step(self, tick: int, robot: RobotState | None) -> bytes:
        self.last_sample = self._advance(tick, robot).sample
        return self.codec.encode_state(self.last_sample)

    def _advance(self, tick: int, robot: RobotState | None) -> PilotOutput:
        """One tick of the body and the scenario, its events published (a tick the loop
        missed too: the scenario's end must never be lost, the launcher waits for it)."""
        rx = float(robot.com_pos[0]) if robot is not None else None
        rv = float(robot.com_vel[0]) if robot is not None else None
        out = self.core.step(tick, self.force, rx, rv)
        if self.core.body.recoveries != self._recoveries:
            self._recoveries = self.core.body.recoveries
            self.count("pilot_lost_balance")
            self.event("info", tick=tick, t=tick * self.cfg.timing.dt, pilot="lost balance")
        for ev in out.events:
            self.event("scenario", tick=tick, t=tick * self.cfg.timing.dt,
                       scenario=self.core.scenario.name, **ev.payload())  # fmt: skip
        return out

    def _robot_late(self, tick: int) -> None:
        # A person keeps stepping when the robot's picture freezes: no visual feedback
        # this tick (the node base has reported the fault).
        self.count("robot_timeouts")
        return None

    def tick_plan(self) -> TickPlan:
        # the reply to packet k - 1, then what the pilot sees (lockstep: both waited for)
        ports = (self.reply_port,) + ((self.robot_port,) if self.robot_port is not None else ())
        stage = Stage(self._tick, ports, paced=True, outputs=("crio_sample",))
        return TickPlan([stage], first_tick=self.tick)

    def _tick(
        self, tick: int, reply: HapticReply | None, robot: RobotState | None = None,
        missed: int = 0,
    ) -> Output:  # fmt: skip
        if self.lockstep:
            if reply is not None and self._reply_lost:
                self._reply_lost = False
                self.event("recovered", tick=tick, t=tick * self.cfg.timing.dt,
                           key="haptic reply")  # fmt: skip
        else:
            self._view = robot = robot if robot is not None else self._view
            if missed:
                self.count("late", missed)
                for j in range(missed):  # keep the body on the wall clock
                    self._advance(tick + j, robot)
                tick += missed
                self.tick = tick
        packet = self._step(tick, robot)
        return Output(tick, messages=[("crio_sample", (tick, packet))])

    def on_estop(self, event) -> int:
        # The pilot stands for a person: the e-stop does not stop them. The scenario goes
        # on (in lockstep it is a clock, and the run still ends on its own); what the
        # pilot feels is the gateway's haptic force ramping to zero.
        return self.tick

    def handle_control(self, op: str, args: dict) -> dict:
        if op == "scenario_state":
            return {"tick": self.tick, "done": self.core.done}
        raise ValueError(f"unknown op {op!r}; allowed: scenario_state, status")

    def on_stop(self) -> None:
        self.sock.close()
