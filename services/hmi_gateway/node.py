"""The gateway node: the UDP server wired to Zenoh (DESIGN sections 5 and 6).

Per valid packet: publish one HumanState (tick = packet seq for tele-v1, round(t/dt) for
tello-hmi), then reply with the filtered HapticCommand. Lockstep: wait for the
HapticCommand of that tick (timeout = fault). Realtime: reply at once with the latest.
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import time
from typing import Any

from common.dataflow import delay
from common.messages import Event, HapticCommand, HumanState
from common.runtime.node import Node
from common.runtime.ticks import CallOutput, Output, Port, Stage, TickPlan
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.core import GatewayCore
from services.hmi_gateway.link import MAX_DATAGRAM, PacketInput
from services.hmi_gateway.validate import Verdict

log = logging.getLogger("telelocomotion.hmi_gateway")


class HmiGatewayNode(Node):
    SERVICE = "hmi_gateway"

    def __init__(self, cfg: HmiGatewayConfig, session=None, bus=None, sock: Any = None) -> None:
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.gcfg = cfg
        self.core = GatewayCore(cfg)
        self.human_pub = self.output("human_state")
        self.haptic_port = self.port("haptic", on_timeout=self._haptic_late)
        # Staleness of the robot only needs ~ms resolution: its 100 Hz recording copy does,
        # and spares the sim one more 1 kHz link.
        every = cfg.record.every
        self.robot_port = self.port("robot_watch")
        # The force actually sent (after the safety filter), for the recording only.
        self._sent_every = every
        self.sent_pub = (
            self.publisher(self.keys.rec(self.keys.haptic_sent), qos="bulk", record=False)
            if every
            else None
        )
        if self.sent_pub is not None:
            self.outputs["haptic_sent"] = self.sent_pub
        self.outputs["haptic_reply"] = CallOutput(self._send_reply)
        self.events_in = self.fifo_input(self.keys.events, Event)
        # ``sock``: a placement's own (common/runtime/datagrams.py); else the UDP port
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((cfg.udp.bind_host, cfg.udp.bind_port))
        self.sock = sock
        self.sock.settimeout(cfg.udp.recv_timeout_s)
        self.address = self.sock.getsockname()  # (host, port) actually bound
        # the cRIO's packets: the clock of this node's ticks (the ``crio_sample`` edge)
        self.packets = Port(
            "crio_sample", PacketInput(self.sock, self._accept, self.counters, self.stopping),
            delay("crio_sample"),
        )  # fmt: skip
        self._human: HumanState | None = None
        log.info(
            "UDP %s:%d, accepting %s, codec %s (checksum %s)",
            *self.address[:2], ", ".join(cfg.udp.allow), cfg.codec.name, cfg.codec.checksum,
        )  # fmt: skip
        self.peer: tuple | None = None  # the cRIO's address (last valid packet)
        self.link_ok = False  # no packet yet: the watchdog starts at the first one
        self._ever_linked = False
        self._last_valid = -math.inf  # monotonic time of the last valid packet
        self._last_reply_wall = -math.inf
        self._robot_seen_tick = -1
        self.sent_zero_on_exit = False
        self._buf = bytearray(MAX_DATAGRAM)  # the shutdown's last answers

    # -- control --------------------------------------------------------------------
    def on_estop(self, event) -> int:
        self.core.estop = True  # the safety filter ramps the force to zero within ramp_s
        return self.core.last_tick

    def on_clear_estop(self) -> None:
        self.core.estop = False

    def handle_control(self, op: str, args: dict) -> dict:
        if op in ("clear_fault", "reset"):
            self.core.fault = False  # an e-stop stays: only clear_estop lifts it
            self.set_state("active" if self.link_ok else "ready")
            return {"fault": False}
        if op == "counters":
            return {"counters": dict(self.core.counters)}
        raise ValueError(
            f"unknown op {op!r}; allowed: estop, clear_estop, clear_fault, reset, counters, "
            "status, start"
        )

    def _drain_events(self) -> None:
        for ev in self.events_in.drain():
            if ev.source == self.name:
                continue  # our own events come back to us; they are not orders
            if ev.kind == "fault":  # the e-stop has its own key (the node base)
                self.core.fault = True

    # -- time bases -------------------------------------------------------------------
    def _now(self, tick: int) -> float:
        return tick * self.cfg.timing.dt if self.lockstep else time.monotonic()

    def _update_robot(self) -> None:
        msg = self.robot_port.newest()
        if self.lockstep:
            if msg is not None:
                self._robot_seen_tick = max(self._robot_seen_tick, msg.tick)
            # Before the first RobotState, count from tick 0 (deterministic grace).
            self.core.set_robot_time(max(self._robot_seen_tick, 0) * self.cfg.timing.dt)
        elif msg is not None:
            self.core.set_robot_time(self.robot_port.inp.latest_time)

    def _counters_to_health(self) -> None:
        for k, v in self.core.counters.items():
            self.counters[k] = v
        self.counters["haptic_nonfinite"] = self.core.filter.nonfinite

    # -- watchdog --------------------------------------------------------------------
    def _watchdog(self, wall: float) -> None:
        if not self.link_ok:
            return
        if self.lockstep:
            lost = wall - self._last_reply_wall > self.cfg.timing.lockstep_timeout_s
        else:
            lost = wall - self._last_valid > self.gcfg.link.timeout_s
        if lost:
            self.link_ok = False
            self.count("hmi_lost")
            self.set_state("degraded")
            self.event("hmi_lost", tick=self.core.last_tick, since_s=wall - self._last_valid)

    # -- the tick: one per valid packet of the cRIO -------------------------------------
    def tick_plan(self) -> TickPlan:
        # In both modes a packet is a tick (k: its tick): HumanState(k) goes out, then the
        # reply takes HapticCommand(k) (lockstep: waited for; realtime: the newest).
        return TickPlan(
            [Stage(self._uplink, (self.packets,), outputs=("human_state",)),
             Stage(self._downlink, (self.haptic_port,),
                   outputs=("haptic_reply", "haptic_sent"))],
            clock=self.packets, clock_modes=("lockstep", "realtime"),
            clock_timeout_s=self.gcfg.udp.recv_timeout_s, on_idle=self._idle,
            before_tick=self._before_tick,
        )  # fmt: skip

    def _before_tick(self) -> bool:
        self._drain_events()
        self._watchdog(time.monotonic())  # after the last packet's reply went out
        return True

    def _idle(self) -> None:
        self._watchdog(time.monotonic())
        self._counters_to_health()

    def _accept(self, data: bytes, addr: tuple) -> Verdict | None:
        """A datagram of the cRIO: its verdict if it is a tick, else None (counted)."""
        wall = time.monotonic()
        v = self.core.on_datagram(data, addr, wall, allow_resync=not self.link_ok)
        if v.human is not None:
            return v
        # A retransmission of the packet we answered last gets the same answer again
        # (the pilot resends when a reply is lost); it is still counted as duplicate.
        if (
            v.reason == "duplicate"
            and addr == self.peer
            and v.tick == self.core.last_tick
            and self.core.last_reply is not None
        ):
            self.count("retransmits")
            sock_send(self.sock, self.core.last_reply, addr)
        return None

    def _uplink(self, tick: int, v: Verdict) -> Output:
        self.peer = self.packets.inp.addr
        self._last_valid = self.packets.inp.wall
        if not self.link_ok:
            self.link_ok = True
            if self._ever_linked:
                self.event("hmi_recovered", tick=tick)
            self._ever_linked = True
            if self.state != "faulted":
                self.set_state("active")
        self._human = v.human
        return Output(tick, messages=[("human_state", v.human)])

    def _haptic_late(self, tick: int) -> None:
        self.core.fault = True  # the node base already raised the Event
        return None

    def _downlink(self, tick: int, cmd: HapticCommand | None) -> Output:
        core = self.core
        if self.lockstep:
            if cmd is not None and not core.fault and not core.shutdown:
                core.set_command(cmd, cmd.tick * self.cfg.timing.dt)
        elif cmd is not None:
            core.set_command(cmd, self.haptic_port.inp.latest_time)
        self._update_robot()
        reply = core.reply(self._now(tick), self._human)
        msgs: list[tuple[str, Any]] = [("haptic_reply", reply)]
        out = core.last_output
        if self.sent_pub is not None and out is not None and tick % self._sent_every == 0:
            sent = HapticCommand(
                tick=tick,
                t=self._now(tick),
                force=out.force,
                limits=out.limits,
                flags=out.flags,
            )
            msgs.append(("haptic_sent", sent))
        if self.stats.count % 64 == 0:  # Health reads node counters; copy ours in
            self._counters_to_health()
        # lockstep: while faulted (or shutting down) the reply does not wait for the
        # reference (a HapticCommand already here is taken, and ignored)
        self.haptic_port.window = 0 if (core.fault or core.shutdown) else None
        return Output(tick, messages=msgs)

    def _send_reply(self, reply: bytes) -> None:
        sock_send(self.sock, reply, self.peer)
        self._last_reply_wall = time.monotonic()

    def _shutdown(self) -> None:
        """Ramp to zero while still answering, then send one zero-force packet."""
        core = self.core
        core.shutdown = True
        end = time.monotonic() + self.gcfg.link.shutdown_serve_s
        self.sock.settimeout(0.002)
        while time.monotonic() < end and self.peer is not None:
            try:
                n, addr = self.sock.recvfrom_into(self._buf)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                break
            v = core.on_datagram(bytes(self._buf[:n]), addr, time.monotonic())
            if v.human is not None:
                self.human_pub.put(v.human)
                sock_send(self.sock, core.reply(self._now(v.tick), v.human), addr)
            if core.last_output is not None and not core.last_output.force.any():
                break
        if self.peer is not None:
            sock_send(self.sock, core.zero_reply(), self.peer)
            self.sent_zero_on_exit = True
        self._counters_to_health()

    def on_stop(self) -> None:
        self._shutdown()
        self.sock.close()


def sock_send(sock: socket.socket, data: bytes, addr: tuple) -> None:
    with contextlib.suppress(OSError):  # the pilot may be gone; the next packet will tell
        sock.sendto(data, addr)
