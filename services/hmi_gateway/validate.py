"""Inbound validation: one datagram in, one HumanState or one rejection reason out.

Checks, in order (the first failure is the reason counted): source address, size,
magic/version/kind (tele-v1), checksum, finite values, value ranges, then sequence order
(duplicate, reordered). A valid packet becomes exactly one HumanState; the only state
kept besides the sequence is the contact hysteresis of each foot (no filtering, no lag).
"""

from __future__ import annotations

import itertools
import math
import sys
from dataclasses import dataclass

import numpy as np

from common.hmi_wire import Codec, HmiSample, WireError
from common.messages import HumanState
from services.hmi_gateway.config import HmiGatewayConfig

# Every reason a datagram is rejected, as counted in Health ("rejected_<reason>").
REJECT_REASONS = (
    "source",
    "size",
    "magic",
    "version",
    "kind",
    "checksum",
    "nonfinite",
    "range",
    "duplicate",
    "reordered",
)

_U32 = 1 << 32
_LARGEST = sys.float_info.max


def _read_only(pair: tuple[bool, bool]) -> np.ndarray:
    arr = np.array(pair)
    arr.flags.writeable = False
    return arr


# The four (left, right) contact pairs as arrays, one of them shared by every HumanState.
_CONTACT = {pair: _read_only(pair) for pair in itertools.product((False, True), repeat=2)}


@dataclass(slots=True)
class Verdict:
    """What became of one datagram: ``human`` if accepted, else ``reason``."""

    human: HumanState | None = None
    reason: str | None = None
    tick: int = -1
    gap: int = 0  # packets missing before this one (seq jumped by gap + 1)
    resync: bool = False  # accepted although older: the sender restarted after a link loss


def seq_delta(new: int, last: int) -> int:
    """Signed distance new - last in u32 serial-number arithmetic (RFC 1982)."""
    d = (new - last) % _U32
    return d - _U32 if d >= _U32 // 2 else d


class InboundValidator:
    """Pure: no sockets, no clock. ``now`` is passed in and only stamped on HumanState."""

    def __init__(self, cfg: HmiGatewayConfig) -> None:
        self.codec = Codec(cfg.codec.name, cfg.codec.checksum)
        self.dt = cfg.timing.dt
        self._swing_on = cfg.human.swing_on_z
        self._contact_z = cfg.human.contact_z
        r = cfg.ranges
        self._limits = np.concatenate(
            [
                np.asarray(r.com_pos),
                np.asarray(r.com_vel),
                np.asarray(r.cop),
                np.asarray(r.torso_rpy),
                np.tile(r.foot_pos, 2),
                np.tile(r.foot_vel, 2),
                np.asarray(r.wrench),
            ]
        )
        self._foot_z_min = r.foot_z_min
        self._rot_max = r.rotation
        self._arms_max = r.arms
        self._dsp_max = r.dsp_trigger
        self._time_max = r.time_max
        self._fast_limits = self._packet_limits(cfg)
        self._fast_time_max = min(r.time_max, _LARGEST)
        self._abs = np.empty(self._fast_limits.size)
        self._allow_hosts: set[str] = set()
        self._allow_pairs: set[tuple[str, int]] = set()
        for item in cfg.udp.allow:
            host, sep, port = item.rpartition(":")
            if sep and port.isdigit():
                self._allow_pairs.add((host, int(port)))
            else:
                self._allow_hosts.add(item)
        self.last_key: int | None = None  # seq (tele-v1) or tick (tello-hmi) last accepted
        self.contact = [True, True]  # hysteresis state, LEFT, RIGHT
        self._out_seq = 0
        self._buf = np.empty(27)

    def _packet_limits(self, cfg: HmiGatewayConfig) -> np.ndarray:
        """The bound on |value| of every float of a packet, in the packet's own order.

        Every value check of ``_check_values`` is |x| > limit on some of these floats
        (a non-finite value fails every <=), so ``all(|values| <= limits)``, with the
        time in [0, time_max] and both feet above foot_z_min, is exactly "every check
        passes": a good packet needs one comparison, any other is checked one by one,
        which names the reason. A negative range would make that inexact: then no packet
        takes the fast path.
        """
        r = cfg.ranges
        if self.codec.name == "tele-v1":
            limits = self._limits  # the TELE_STATE_FIELDS order
        else:  # tello-hmi: t, (x, dx, px), (y, dy, py), R, rpy, feet, foot vel, arms, trigger
            (cx, cy), (vx, vy), (px, py) = r.com_pos, r.com_vel, r.cop
            limits = np.concatenate(
                [
                    [r.time_max, cx, vx, px, cy, vy, py],
                    np.full(9, r.rotation),
                    np.asarray(r.torso_rpy),
                    np.tile(r.foot_pos, 2),  # right, left: the same range per axis
                    np.tile(r.foot_vel, 2),
                    np.full(8, r.arms),
                    [r.dsp_trigger],
                ]
            )
        limits = np.minimum(limits, _LARGEST)  # an infinite range: inf must still fail
        ranges = np.concatenate([self._limits, [r.rotation, r.arms, r.dsp_trigger]])
        if not (ranges >= 0.0).all():
            limits = np.full(limits.size, -1.0)
        return limits

    def source_allowed(self, addr: tuple) -> bool:
        host, port = addr[0], addr[1]
        return host in self._allow_hosts or (host, port) in self._allow_pairs

    def reset_sequence(self) -> None:
        self.last_key = None

    def check(self, data: bytes, addr: tuple, now: float, allow_resync: bool = False) -> Verdict:
        if not self.source_allowed(addr):
            return Verdict(reason="source")
        try:
            s = self.codec.decode_state(data)
        except WireError as exc:
            return Verdict(reason=exc.reason)
        reason = self._check_values(s)
        if reason is not None:
            return Verdict(reason=reason)
        key = s.seq if s.seq is not None else round(s.time / self.dt)
        gap = 0
        resync = False
        if self.last_key is not None:
            d = seq_delta(key, self.last_key) if s.seq is not None else key - self.last_key
            if d == 0:
                return Verdict(reason="duplicate", tick=key)
            if d < 0:
                if not allow_resync:
                    return Verdict(reason="reordered", tick=key)
                resync = True
            else:
                gap = d - 1
        self.last_key = key
        return Verdict(human=self._human_state(s, key, now), tick=key, gap=gap, resync=resync)

    def _check_values(self, s: HmiSample) -> str | None:
        assert s.values is not None
        if (
            (np.abs(s.values, out=self._abs) <= self._fast_limits).all()
            and 0.0 <= s.time <= self._fast_time_max
            and s.foot_pos[0, 2] >= self._foot_z_min
            and s.foot_pos[1, 2] >= self._foot_z_min
        ):
            return None  # the common case: every check below passes (_packet_limits)
        if not np.isfinite(s.values).all() or not math.isfinite(s.time):
            return "nonfinite"
        if not 0.0 <= s.time <= self._time_max:
            return "range"
        b = self._buf
        b[0:2] = s.com_pos
        b[2:4] = s.com_vel
        b[4:6] = s.cop
        b[6:9] = s.torso_rpy
        b[9:15] = s.foot_pos.ravel()
        b[15:21] = s.foot_vel.ravel()
        b[21:27] = s.wrench
        if (np.abs(b) > self._limits).any():
            return "range"
        if (s.foot_pos[:, 2] < self._foot_z_min).any():
            return "range"
        if s.rotation is not None and (np.abs(s.rotation) > self._rot_max).any():
            return "range"
        if s.arms is not None and (np.abs(s.arms) > self._arms_max).any():
            return "range"
        if abs(s.dsp_trigger) > self._dsp_max:
            return "range"
        return None

    def _contact(self, s: HmiSample) -> tuple[bool, bool]:
        if s.contact is not None:
            self.contact[0], self.contact[1] = s.contact
            return s.contact
        # Hysteresis of DESIGN section 7: swing above 7 mm, contact again below 4 mm.
        for side in (0, 1):
            z = s.foot_pos[side, 2]
            if z > self._swing_on:
                self.contact[side] = False
            elif z < self._contact_z:
                self.contact[side] = True
        return self.contact[0], self.contact[1]

    def _human_state(self, s: HmiSample, tick: int, now: float) -> HumanState:
        self._out_seq += 1
        return HumanState(
            seq=self._out_seq,
            tick=tick,
            t=now,
            com_pos=s.com_pos,
            com_vel=s.com_vel,
            cop=s.cop,
            torso_rpy=s.torso_rpy,
            foot_pos=s.foot_pos,
            foot_vel=s.foot_vel,
            wrench=s.wrench,
            contact=_CONTACT[self._contact(s)],
            source_seq=int(s.seq) if s.seq is not None else tick,
            crio_time=float(s.time),
        )
