"""The gateway's pure core: datagram -> HumanState, HapticCommand -> safe reply bytes.

No sockets, no Zenoh, no clock: the node passes ``now`` in. Tests drive this directly
(property tests) and through the node over real UDP (fuzz).
"""

from __future__ import annotations

import math

import numpy as np

from common.hmi_wire import HapticReply
from common.messages import HapticCommand, HapticFlags, HumanState
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.safety import HapticSafetyFilter, SafetyOutput
from services.hmi_gateway.validate import REJECT_REASONS, InboundValidator, Verdict


class GatewayCore:
    def __init__(self, cfg: HmiGatewayConfig) -> None:
        self.cfg = cfg
        self.validator = InboundValidator(cfg)
        self.codec = self.validator.codec
        self.filter = HapticSafetyFilter(cfg.haptic)
        self.counters: dict[str, int] = {f"rejected_{r}": 0 for r in REJECT_REASONS}
        self.counters.update(packets_accepted=0, packets_rejected=0, gaps=0, resyncs=0)
        self.estop = False
        self.fault = False
        self.shutdown = False
        self.command: HapticCommand | None = None
        self.command_time = -math.inf
        self.robot_time = -math.inf
        self.last_output: SafetyOutput | None = None
        self.last_reply: bytes | None = None
        self.last_tick = -1
        self._reply = HapticReply(limits=np.asarray(cfg.haptic.max_force, dtype=float))

    # -- inbound ------------------------------------------------------------------------
    def on_datagram(
        self, data: bytes, addr: tuple, now: float, allow_resync: bool = False
    ) -> Verdict:
        v = self.validator.check(data, addr, now, allow_resync)
        if v.human is None:
            self.counters["packets_rejected"] += 1
            self.counters[f"rejected_{v.reason}"] += 1
        else:
            self.counters["packets_accepted"] += 1
            self.counters["gaps"] += v.gap
            self.counters["resyncs"] += int(v.resync)
            self.last_tick = v.tick
        return v

    # -- inputs of the safety filter ----------------------------------------------------
    def set_command(self, cmd: HapticCommand, at: float) -> None:
        self.command = cmd
        self.command_time = at

    def set_robot_time(self, at: float) -> None:
        self.robot_time = at

    # -- outbound -----------------------------------------------------------------------
    def filtered(self, now: float) -> SafetyOutput:
        cmd = self.command
        out = self.filter.step(
            now,
            None if cmd is None else cmd.force,
            self.command_time,
            self.robot_time,
            estop=self.estop,
            fault=self.fault,
            shutdown=self.shutdown,
            command_limits=None if cmd is None else cmd.limits,
            command_flags=0 if cmd is None else cmd.flags,
        )
        self.last_output = out
        return out

    def reply(self, now: float, answered: HumanState | None) -> bytes:
        """The reply datagram for the packet ``answered`` (None: unsolicited)."""
        out = self.filtered(now)
        return self.encode(out, answered)

    def encode(self, out: SafetyOutput, answered: HumanState | None) -> bytes:
        r = self._reply
        r.force = out.force
        r.limits = out.limits
        r.flags = out.flags
        if answered is not None:
            r.seq = answered.source_seq
            r.time = answered.crio_time
        data = self.codec.encode_haptic(r)
        self.last_reply = data
        return data

    def zero_reply(self) -> bytes:
        """The final datagram before exit: zero force, shutdown flag."""
        self.filter.out[:] = (0.0, 0.0)
        out = SafetyOutput(
            force=np.zeros(2),
            limits=np.asarray(self.cfg.haptic.max_force, dtype=float),
            flags=(self.last_output.flags if self.last_output else 0) | HapticFlags.SHUTDOWN,
            doubt=True,
        )
        return self.encode(out, None)
