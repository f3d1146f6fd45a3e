"""Datagrams between two nodes on one thread (the one-thread placement, deploy/closed_loop.py).

The pilot and the gateway talk UDP in every other placement. On one thread a loopback UDP
datagram costs ~0.1 ms of system calls per hop, as much as the gateway's and the pilot's
own work, and nothing is gained: no other process, no network. This pair has the part of
a UDP socket the two nodes use: ``sendto`` queues the bytes at the other end, stamped
with this end's address; a receive takes what is queued or, if nothing is, raises
TimeoutError at once (one thread never waits for a datagram: its order has made it).
"""

from __future__ import annotations

from collections import deque
from typing import Any


class InProcessSocket:
    def __init__(self, address: tuple[str, int]) -> None:
        self.address = address
        self.peer: InProcessSocket | None = None
        self._queue: deque[tuple[bytes, tuple[str, int]]] = deque()

    def getsockname(self) -> tuple[str, int]:
        return self.address

    def sendto(self, data: bytes, addr: Any) -> int:
        if self.peer is None or tuple(addr) != self.peer.address:
            return len(data)  # nobody there: lost, as UDP would lose it
        self.peer._queue.append((bytes(data), self.address))
        return len(data)

    def recvfrom_into(self, buf: bytearray) -> tuple[int, tuple[str, int]]:
        if not self._queue:
            raise TimeoutError("no datagram queued")
        data, addr = self._queue.popleft()
        n = min(len(data), len(buf))
        buf[:n] = data[:n]
        return n, addr

    def settimeout(self, timeout: float | None) -> None:
        """Nothing to wait for on one thread."""

    def setblocking(self, flag: bool) -> None:
        """Nothing to wait for on one thread."""

    def close(self) -> None:
        self._queue.clear()


def socket_pair(a: tuple[str, int], b: tuple[str, int]) -> tuple[InProcessSocket, InProcessSocket]:
    """Two connected ends, at addresses ``a`` and ``b``."""
    end_a, end_b = InProcessSocket(a), InProcessSocket(b)
    end_a.peer, end_b.peer = end_b, end_a
    return end_a, end_b
