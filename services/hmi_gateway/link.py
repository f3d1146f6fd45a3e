"""The gateway's UDP socket as an input of its tick: the cRIO's packets (``crio_sample``).

Each valid packet starts a tick of the gateway (common/runtime/ticks.py, a clock port):
``wait`` returns the next packet the node accepts (its Verdict), skipping and counting the
rest (malformed, foreign, duplicate: the node's ``accept`` decides), or None at the timeout.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

from common.runtime.pacing import Counters

MAX_DATAGRAM = 2048  # larger than any valid packet; a longer one is truncated -> "size"


class PacketInput:
    def __init__(
        self,
        sock: socket.socket,
        accept: Callable[[bytes, tuple], Any],
        counters: Counters,
        stopping: threading.Event,
    ) -> None:
        self.sock = sock
        self.key = "udp:{}:{}".format(*sock.getsockname()[:2])
        self.stopping = stopping
        self._accept = accept
        self._counters = counters
        self._buf = bytearray(MAX_DATAGRAM)
        self.received = 0
        self.latest: Any = None
        self.addr: tuple | None = None  # the sender of the last accepted packet
        self.wall = -math.inf  # monotonic time it arrived

    def wait(self, timeout: float) -> Any:
        """The next accepted packet's verdict, or None after ``timeout`` s without one.
        What is queued is always taken, however late the call (a stalled process)."""
        deadline = time.monotonic() + timeout
        sock, buf = self.sock, self._buf
        while not self.stopping.is_set():
            sock.settimeout(max(0.0, deadline - time.monotonic()))
            try:
                n, addr = sock.recvfrom_into(buf)
            except (TimeoutError, BlockingIOError):
                return None
            except OSError:
                self._counters.add("socket_errors")
                if time.monotonic() >= deadline:
                    return None
                continue
            v = self._accept(bytes(buf[:n]), addr)
            if v is not None:
                self.received += 1
                self.latest, self.addr, self.wall = v, addr, time.monotonic()
                return v
        return None

    def poll(self) -> Any:
        return self.wait(0.0)
