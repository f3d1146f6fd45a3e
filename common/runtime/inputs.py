"""The inputs a node's loop reads, each through a Zenoh channel handler (DESIGN section 5).

A blocked ``recv()`` has no timeout in zenoh-python: the node's service thread wakes an
input whose wait has passed its deadline by putting an empty, session-local sample on its
key (``wake``); an empty payload is never a valid message, so the input takes it as a
wake-up. Inputs count what they reject or drop in the Counters they are given (the
node's Health counters) and hold no reference to their node.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from common.local_bus import LocalBus
from common.messages import DecodeError, Message
from common.runtime.pacing import Counters

M = TypeVar("M", bound=Message)

_WAKE = b""  # payload of a session-local wake-up sample; never a valid message


class LockstepTimeout(RuntimeError):
    """A lockstep input did not arrive in time (a fault, already reported as an Event)."""

    def __init__(self, key: str, tick: int, timeout: float) -> None:
        super().__init__(f"no message of tick {tick} on {key} within {timeout:.3f} s")
        self.key = key
        self.tick = tick


class Input(Generic[M]):
    """A subscription read by the loop thread through a Zenoh channel handler."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        cls: type[M],
        handler: Any,
        *,
        counters: Counters,
        stopping: threading.Event,
        bus: LocalBus | None = None,
        local_capacity: int = 1,
    ) -> None:
        self.key = key
        self.cls = cls
        self._session = session
        self._counters = counters
        self._stopping = stopping
        self._sub = session.declare_subscriber(key, handler)
        self._deadline = 0.0  # monotonic time at which the service thread wakes us
        self.latest: M | None = None
        self.latest_time = -math.inf  # monotonic time of receipt of `latest`
        self.received = 0
        self.rejected = 0
        # Messages from nodes of this process (a placement's LocalBus), already decoded;
        # a full queue drops its oldest, as the ring of a latest-value input does.
        self._local: deque[M] = deque(maxlen=local_capacity)
        self._bus = bus
        if self._bus is not None:
            self._bus.register(self)

    @property
    def stopping(self) -> threading.Event:
        """The node's stop event (set: a wait returns at once)."""
        return self._stopping

    @property
    def wake_deadline(self) -> float:
        """When the service thread must wake a blocked wait (0: none in progress)."""
        return self._deadline

    # -- the local bus -------------------------------------------------------------
    def deliver(self, msg: Any) -> None:
        """Called by a publisher of this process (any thread): queue, wake a blocked loop."""
        if type(msg) is not self.cls:  # another type on a matching key: through the codec
            try:
                msg = self.cls.from_bytes(msg.to_bytes())
            except DecodeError:
                self.rejected += 1
                self._counters.add("rejected")
                return
        local = self._local
        if len(local) == local.maxlen and local.maxlen > 1:
            self._counters.add("dropped")
        local.append(msg)
        if self._deadline:  # the loop is blocked in recv(): only a sample returns it
            self.wake()

    def _take_local(self) -> M:
        msg = self._local.popleft()
        self.received += 1
        self.latest = msg
        self.latest_time = time.monotonic()
        return msg

    # -- decoding ------------------------------------------------------------------
    def _decode(self, sample: Any) -> M | None:
        payload = sample.payload.to_bytes()
        if not payload:
            return None  # a wake-up
        try:
            msg = self.cls.from_bytes(payload)
        except DecodeError:
            self.rejected += 1
            self._counters.add("rejected")
            return None
        self.received += 1
        self.latest = msg
        self.latest_time = time.monotonic()
        return msg

    def _try(self) -> M | None:
        """Decode everything queued, returning the newest valid message."""
        newest = None
        while self._local:
            newest = self._take_local()
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                return newest
            msg = self._decode(sample)
            if msg is not None:
                newest = msg

    def _recv_blocking(self, deadline: float) -> tuple[M | None, bool]:
        """Block until a sample or a wake-up; returns (message or None, woke_up)."""
        self._deadline = deadline
        try:
            if self._local:  # after the deadline is set: a later deliver() wakes recv()
                return self._take_local(), False
            sample = self._sub.recv()
        finally:
            self._deadline = 0.0
        msg = self._decode(sample)
        return msg, msg is None

    def wake(self) -> None:
        """Unblock a loop waiting on this input (called by the service thread or stop())."""
        # A closing session raises: then nothing is waiting any more.
        with contextlib.suppress(Exception):
            self._session.put(self.key, _WAKE, allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def age(self, now: float | None = None) -> float:
        """Seconds since the last valid message (inf if none)."""
        return (time.monotonic() if now is None else now) - self.latest_time

    def undeclare(self) -> None:
        if self._bus is not None:
            self._bus.unregister(self)
        self._sub.undeclare()


class LatestInput(Input[M]):
    """Latest-value input (a ring of one), for control inputs in realtime mode."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        cls: type[M],
        *,
        counters: Counters,
        stopping: threading.Event,
        bus: LocalBus | None = None,
    ) -> None:
        super().__init__(
            session,
            key,
            cls,
            zenoh.handlers.RingChannel(1),
            counters=counters,
            stopping=stopping,
            bus=bus,
        )

    def poll(self) -> M | None:
        """The newest message not returned before, or None."""
        return self._try()

    def wait(self, timeout: float) -> M | None:
        """Block up to ``timeout`` seconds for a new message."""
        msg = self.poll()
        if msg is not None:
            return msg
        deadline = time.monotonic() + timeout
        while not self._stopping.is_set():
            if timeout < 0.02:  # below the service thread's resolution: sleep-poll
                time.sleep(min(5e-5, max(0.0, deadline - time.monotonic())))
                msg = self.poll()
            else:
                msg, _ = self._recv_blocking(deadline)
            if msg is not None:
                return msg
            if time.monotonic() >= deadline:
                return None
        return None


class FifoInput(Input[M]):
    """A queue of messages (events): drain() returns every message since the last call."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        cls: type[M],
        *,
        counters: Counters,
        stopping: threading.Event,
        bus: LocalBus | None = None,
        capacity: int = 1024,
    ) -> None:
        super().__init__(
            session,
            key,
            cls,
            zenoh.handlers.FifoChannel(capacity),
            counters=counters,
            stopping=stopping,
            bus=bus,
            local_capacity=capacity,
        )

    def drain(self) -> list[M]:
        out = []
        while self._local:
            out.append(self._take_local())
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                return out
            msg = self._decode(sample)
            if msg is not None:
                out.append(msg)


class LockstepInput(Input[M]):
    """Delivers the message of an exact tick, in tick order (DESIGN section 5)."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        cls: type[M],
        *,
        counters: Counters,
        stopping: threading.Event,
        timeout: float,
        on_timeout: Callable[[str, int], None],
        bus: LocalBus | None = None,
        capacity: int = 256,
        max_ahead: int = 64,
    ) -> None:
        super().__init__(
            session,
            key,
            cls,
            zenoh.handlers.FifoChannel(capacity),
            counters=counters,
            stopping=stopping,
            bus=bus,
            local_capacity=capacity,
        )
        self._ahead: dict[int, M] = {}
        self._max_ahead = max_ahead
        self.timeout = timeout  # timing.lockstep_timeout_s
        # Called with (key, tick) when a wait times out: the node reports the fault.
        self._on_timeout = on_timeout

    def _file(self, msg: M, tick: int) -> M | None:
        if msg.tick == tick:
            return msg
        if msg.tick < tick:
            self._counters.add("stale")  # older than wanted: already answered
        elif len(self._ahead) < self._max_ahead:
            self._ahead[msg.tick] = msg
        else:
            self._counters.add("dropped")
        return None

    def poll_for(self, tick: int, window: int = 0) -> M | None:
        """The newest message of a tick in [tick - window, tick] already here, else None.

        Never blocks and never faults (for a node that is not in lockstep right now).
        """
        if tick < 0:
            return None
        found: M | None = None
        for t in sorted(self._ahead):
            if tick - window <= t <= tick:
                found = self._ahead.pop(t)
        while self._local or (sample := self._sub.try_recv()) is not None:
            got = self._take_local() if self._local else self._decode(sample)
            if got is None:
                continue
            if tick - window <= got.tick <= tick:
                if found is None or got.tick >= found.tick:
                    found = got
            else:
                self._file(got, tick)
        return found

    def ready(self) -> bool:
        """Whether a message is here (taken in, kept for ``wait_for``); never blocks."""
        if self._ahead:
            return True
        while self._local or (sample := self._sub.try_recv()) is not None:
            got = self._take_local() if self._local else self._decode(sample)
            if got is not None:
                self._ahead[got.tick] = got
                return True
        return False

    def wait_for(self, tick: int, timeout: float | None = None) -> M | None:
        """The message of ``tick`` (None for tick < 0). Raises LockstepTimeout."""
        if tick < 0:
            return None
        if self._ahead:
            msg = self._ahead.pop(tick, None)
            for old in [t for t in self._ahead if t < tick]:
                del self._ahead[old]
                self._counters.add("stale")
            if msg is not None:
                return msg
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        # Fast path: whatever is already queued.
        while self._local:
            msg = self._take_local()
            if self._file(msg, tick) is not None:
                return msg
        while (sample := self._sub.try_recv()) is not None:
            msg = self._decode(sample)
            if msg is not None and self._file(msg, tick) is not None:
                return msg
        while True:
            if self._stopping.is_set():
                raise LockstepTimeout(self.key, tick, 0.0)
            msg, woke = self._recv_blocking(deadline)
            if msg is not None and self._file(msg, tick) is not None:
                return msg
            if woke and time.monotonic() >= deadline:
                self._counters.add("lockstep_timeouts")
                self._on_timeout(self.key, tick)
                raise LockstepTimeout(self.key, tick, timeout)
