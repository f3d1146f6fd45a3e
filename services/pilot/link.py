"""The cRIO's UDP link as the pilot plays it: packets out, the gateway's replies in.

The replies are the ``haptic_reply`` edge of common/dataflow.py: the pilot at tick k feels
the reply to its packet of tick k - 1. As an input of the node's tick (a Port) this link
gives, in lockstep, the reply to an exact packet (waited for, the packet resent every
``resend_s``, LockstepTimeout past the timeout), in realtime the newest reply (or None).
"""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np

from common.hmi_wire import Codec, HapticReply, WireError
from common.runtime.inputs import LockstepTimeout
from common.runtime.pacing import Counters


class CrioLink:
    def __init__(
        self,
        sock: socket.socket,
        gateway: tuple[str, int],
        codec: Codec,
        counters: Counters,
        stopping: threading.Event,
        timeout: float,
        resend_s: float,
    ) -> None:
        self.sock = sock
        self.gateway = gateway
        self.codec = codec
        self.key = f"udp:{gateway[0]}:{gateway[1]}"
        self.stopping = stopping
        self._counters = counters
        self.timeout = timeout  # timing.lockstep_timeout_s
        self.resend_s = resend_s
        self.force = np.zeros(2)  # what the pilot feels: the newest valid reply's force
        self.received = 0  # valid replies
        self.latest: HapticReply | None = None
        self._sent: tuple[int, bytes] | None = None  # the last packet: (tick, bytes)
        self._buf = bytearray(2048)

    # -- out ---------------------------------------------------------------------------
    def put(self, out: tuple[int, bytes]) -> None:
        """Send the packet of a tick (the node's ``crio_sample`` output)."""
        self._sent = out
        try:
            self.sock.sendto(out[1], self.gateway)
        except OSError:
            self._counters.add("socket_errors")

    # -- in ----------------------------------------------------------------------------
    def _accept(self, data: bytes, addr: tuple, want_seq: int | None) -> bool:
        """Decode a reply; True if it answers ``want_seq`` (any reply if None)."""
        if addr[0] != self.gateway[0] or addr[1] != self.gateway[1]:
            self._counters.add("reply_foreign")
            return False
        try:
            r = self.codec.decode_haptic(data)
        except WireError as exc:
            self._counters.add(f"reply_{exc.reason}")
            return False
        self.latest = r
        fx, fy = r.force.tolist()
        if not (math.isfinite(fx) and math.isfinite(fy)):
            self._counters.add("reply_nonfinite")
            self.force[:] = 0.0
            return True
        self.force[:] = r.force
        self.received += 1
        return want_seq is None or self.codec.name != "tele-v1" or r.seq == want_seq

    def poll(self) -> HapticReply | None:
        """Realtime: take every reply waiting; the newest valid one, or None."""
        self.sock.setblocking(False)
        newest = None
        while True:
            try:
                n, addr = self.sock.recvfrom_into(self._buf)
            except (BlockingIOError, InterruptedError):
                return newest
            except OSError:
                self._counters.add("socket_errors")
                return newest
            if self._accept(bytes(self._buf[:n]), addr, None):
                newest = self.latest

    def wait_for(self, tick: int, timeout: float | None = None) -> HapticReply | None:
        """Lockstep: the reply to the packet of ``tick``, resending it; LockstepTimeout."""
        sent = self._sent
        if sent is None or sent[0] != tick:
            return None  # no packet of that tick went out: nothing to answer
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        next_resend = time.monotonic() + self.resend_s
        while not self.stopping.is_set():
            now = time.monotonic()
            self.sock.settimeout(max(1e-4, min(next_resend, deadline) - now))
            try:
                n, addr = self.sock.recvfrom_into(self._buf)
            except TimeoutError:  # what was queued is taken first, however late the call
                if time.monotonic() >= deadline:
                    raise LockstepTimeout(self.key, tick, timeout) from None
                if time.monotonic() >= next_resend:
                    self._counters.add("resent")
                    self.put(sent)
                    next_resend = time.monotonic() + self.resend_s
                continue
            except OSError:
                self._counters.add("socket_errors")
                if time.monotonic() >= deadline:
                    raise LockstepTimeout(self.key, tick, timeout) from None
                time.sleep(0.001)
                continue
            if self._accept(bytes(self._buf[:n]), addr, tick):
                return self.latest
        raise LockstepTimeout(self.key, tick, 0.0)
