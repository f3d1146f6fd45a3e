"""Zenoh runtime shared by every service: sessions, the Node base, lockstep inputs, pacing.

This is the only module of the services that imports ``zenoh``.

Threads of a node:
- the *loop* thread runs ``Node.loop()`` (the service's 1 kHz work). It reads its inputs
  by blocking on Zenoh channel handlers (``recv()``), never through Python callbacks.
- the *service* thread publishes Health at ``timing.health_hz`` and wakes inputs whose
  wait has timed out (a blocked ``recv()`` has no timeout in zenoh-python, so the
  service thread puts an empty, session-local sample on that key; the input treats an
  empty payload as a wake-up, and nothing leaves the process).
- the main thread (``Node.main``) owns the signal handlers: SIGTERM/SIGINT set the stop
  event, which wakes every input, and the loop returns.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import math
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar, Generic, Literal, TypeVar

import msgpack
import numpy as np
import zenoh

from common import config as config_mod
from common.config import ServiceConfig, ZenohConfig
from common.keys import Keys
from common.local_bus import LocalBus
from common.messages import DecodeError, Event, Health, Message, to_jsonable

log = logging.getLogger("telelocomotion.node")

M = TypeVar("M", bound=Message)
QoS = Literal["control", "event", "bulk", "estop"]

_WAKE = b""  # payload of a session-local wake-up sample; never a valid message


class LockstepTimeout(RuntimeError):
    """A lockstep input did not arrive in time (a fault, already reported as an Event)."""

    def __init__(self, key: str, tick: int, timeout: float) -> None:
        super().__init__(f"no message of tick {tick} on {key} within {timeout:.3f} s")
        self.key = key
        self.tick = tick


# ----------------------------------------------------------------------------------------
# Sessions
# ----------------------------------------------------------------------------------------
def zenoh_config(zc: ZenohConfig) -> zenoh.Config:
    """A zenoh.Config for the DESIGN section 3 topology: explicit endpoints, no multicast.

    ``zc.config_file`` is read first and these settings are written over it; ``zc.certs``
    adds this identity's TLS certificate (docs/security.md)."""
    conf = _base_config(zc.config_file)
    conf.insert_json5("mode", json.dumps(zc.mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(zc.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(zc.listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(zc.multicast_scouting))
    conf.insert_json5("scouting/gossip/enabled", json.dumps(zc.gossip))
    if zc.mode != "router":
        # Keep retrying the router while the stack comes up, but never forever.
        conf.insert_json5("connect/timeout_ms", json.dumps(int(zc.connect_timeout_s * 1000)))
        conf.insert_json5("connect/exit_on_failure", "true")
    if zc.lowlatency:
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")
    if zc.certs or zc.identity:
        for key, value in tls_settings(zc).items():
            conf.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    return conf


def _base_config(path: str) -> zenoh.Config:
    if not path:
        return zenoh.Config()
    if not os.path.isfile(path):
        raise config_mod.ConfigError(f"zenoh.config_file: no file {path}")
    try:
        return zenoh.Config.from_file(path)
    except zenoh.ZError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "invalid"
        raise config_mod.ConfigError(f"zenoh.config_file {path}: {first}") from None


def tls_settings(zc: ZenohConfig) -> dict[str, Any]:
    """transport/link/tls of a node with identity ``zc.identity`` (files of ``zc.certs``):
    its certificate on both sides of its links, the lab CA, the peer's certificate required.
    """
    if not zc.certs or not zc.identity:
        raise config_mod.ConfigError(
            "zenoh.certs and zenoh.identity go together (a folder made by "
            f"`telelocomotion certs` and one of its identities); got certs={zc.certs!r}, "
            f"identity={zc.identity!r}"
        )
    files = {
        "root_ca_certificate": os.path.join(zc.certs, "ca.pem"),
        "cert": os.path.join(zc.certs, f"{zc.identity}.pem"),
        "key": os.path.join(zc.certs, f"{zc.identity}.key"),
    }
    for path in files.values():
        if not os.path.isfile(path):
            raise config_mod.ConfigError(
                f"zenoh.certs: no file {path} (make it with `telelocomotion certs --out "
                f"{zc.certs}`)"
            )
    return {
        "root_ca_certificate": files["root_ca_certificate"],
        "listen_certificate": files["cert"],
        "listen_private_key": files["key"],
        "connect_certificate": files["cert"],
        "connect_private_key": files["key"],
        "enable_mtls": True,
    }


def open_session(zc: ZenohConfig) -> zenoh.Session:
    # The lowlatency transport with a one-thread runtime lost samples and hung a round
    # trip (seen here, zenoh 1.10.2): lowlatency keeps zenoh's default pools.
    use_runtime("" if zc.lowlatency else zc.runtime)
    return zenoh.open(zenoh_config(zc))


def use_runtime(runtime: str) -> None:
    """Configure zenoh's runtimes for this process, unless ZENOH_RUNTIME already does.

    Zenoh reads ZENOH_RUNTIME once, when its first session opens; later values are ignored.
    """
    current = os.environ.get("ZENOH_RUNTIME")
    if current == "":
        del os.environ["ZENOH_RUNTIME"]  # zenoh panics on an empty value
    if runtime and not current:
        os.environ["ZENOH_RUNTIME"] = runtime


def open_router(
    listen: Sequence[str] = ("tcp/127.0.0.1:7447",),
    lowlatency: bool | None = None,
    base: ZenohConfig | None = None,
) -> zenoh.Session:
    """A Zenoh router in this process (zenoh-python opens a session in router mode).

    ``lowlatency`` must match the peers' (default: the ZenohConfig default). ``base``: the
    rest of the router's ZenohConfig (its config file, certificate).
    """
    zc = dataclasses.replace(base or ZenohConfig(), mode="router", connect=[], listen=list(listen))
    if lowlatency is not None:
        zc.lowlatency = lowlatency
    return open_session(zc)


# QoS presets of DESIGN section 3.
_QOS: dict[str, dict[str, Any]] = {
    "control": {
        "priority": zenoh.Priority.REAL_TIME,
        "express": True,
        "congestion_control": zenoh.CongestionControl.DROP,
    },
    "event": {
        "reliability": zenoh.Reliability.RELIABLE,
        "congestion_control": zenoh.CongestionControl.BLOCK,
    },
    "bulk": {"priority": zenoh.Priority.DATA_LOW},
}
# The e-stop (tele/{robot}/estop): never dropped, ahead of every other traffic.
_QOS["estop"] = {
    "priority": zenoh.Priority.REAL_TIME,
    "express": True,
    "reliability": zenoh.Reliability.RELIABLE,
    "congestion_control": zenoh.CongestionControl.BLOCK,
}
# Recording copies in lockstep are data too (the pilot's and the gateway's view of the
# robot, and the report): blocking like the control traffic, at low priority.
_QOS["record_lockstep"] = {
    **_QOS["bulk"],
    "congestion_control": zenoh.CongestionControl.BLOCK,
}
# Lockstep cannot lose a message (a consumer would wait for it until its timeout), and it
# has at most a few messages in flight per edge, so its control traffic blocks instead of
# dropping: zenoh's DROP discards a sample when the transmit queue stays busy for ~1 ms,
# which happens on a loaded 2-core machine (seen as lost ticks in the first full runs).
_QOS["control_lockstep"] = {
    **_QOS["control"],
    "congestion_control": zenoh.CongestionControl.BLOCK,
    "reliability": zenoh.Reliability.RELIABLE,
}


# ----------------------------------------------------------------------------------------
# Publishers and inputs
# ----------------------------------------------------------------------------------------
class Publisher:
    """A declared publisher of messages with a per-publisher sequence counter.

    ``only_when_matched``: skip the encode and the put while no subscriber matches the key
    (Zenoh's matching status), for streams nobody may be listening to (ControllerStatus at
    1 kHz: the recorder takes the decimated copy). The recording copy is always sent.

    ``bus``: the process's LocalBus when a placement put several nodes in it: the message
    object goes to the inputs of this process, the encoded one to Zenoh for the others.
    """

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        qos: str,
        record_key: str | None = None,
        record_every: int = 0,
        record_qos: str = "bulk",
        only_when_matched: bool = False,
        bus: LocalBus | None = None,
    ) -> None:
        if qos not in _QOS:
            raise ValueError(f"qos {qos!r}: allowed values: control, event, bulk, estop")
        if record_every < 0:
            raise ValueError(f"record.every must be >= 0, got {record_every}")
        self.key = key
        self._bus = bus
        # With a bus, Zenoh carries a message to the other processes only.
        where = {} if bus is None else {"allowed_destination": zenoh.Locality.REMOTE}
        self._pub = session.declare_publisher(key, **_QOS[qos], **where)
        self._seq = 0
        self.sent = 0
        self._calls = 0  # puts asked for: numbers the recording copies of tick-less messages
        self.skipped = 0  # puts not made: nobody matched (only_when_matched)
        self._every = record_every
        self._rec_key = record_key
        self._rec = (
            session.declare_publisher(record_key, **_QOS[record_qos], **where)
            if record_key is not None and record_every > 0
            else None
        )
        self.matched = True
        self._matching = None
        if only_when_matched:
            # The callback only stores a bool; the loop reads it (no Zenoh call per tick).
            self._matching = self._pub.declare_matching_listener(self._on_matching)
            self.matched = self._pub.matching_status.matching

    def _on_matching(self, status: Any) -> None:
        self.matched = status.matching

    def next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _copy_due(self, tick: int) -> bool:
        """Whether the recording copy takes this message (by tick; tick-less: by count)."""
        return self._rec is not None and (tick if tick >= 0 else self._calls + 1) % self._every == 0

    def wanted(self, tick: int) -> bool:
        """Whether ``put`` of a message of ``tick`` would send anything."""
        return (
            self.matched
            or self._copy_due(tick)
            or (self._bus is not None and bool(self._bus.subscribers(self.key)))
        )

    def put(self, msg: Message) -> None:
        copy = self._copy_due(msg.tick)
        self._calls += 1
        local = 0
        if self._bus is not None:
            local = self._bus.deliver(self.key, msg)
            if copy:
                self._bus.deliver(self._rec_key, msg)  # type: ignore[arg-type]
        matched = self.matched
        if not matched:
            if local:
                self.sent += 1
            else:
                self.skipped += 1
            if not copy:
                return
        payload = msg.to_bytes()
        if matched:
            self._pub.put(payload)
            self.sent += 1
        if copy:
            self._rec.put(payload)

    def wait_matched(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a subscriber's route (a fresh session learns them
        in a few ms after it opens); True if one matched."""
        end = time.monotonic() + timeout
        while not self._pub.matching_status.matching:
            if time.monotonic() >= end:
                return False
            time.sleep(0.002)
        return True

    def put_bytes(self, payload: bytes) -> None:
        self._pub.put(payload)
        self.sent += 1

    def undeclare(self) -> None:
        if self._matching is not None:
            self._matching.undeclare()
        self._pub.undeclare()
        if self._rec is not None:
            self._rec.undeclare()


class Counters(dict):
    """Health counters (name -> int)."""

    def add(self, name: str, n: int = 1) -> None:
        self[name] = self.get(name, 0) + n


class _Input(Generic[M]):
    """A subscription read by the loop thread through a Zenoh channel handler."""

    def __init__(
        self,
        node: Node,
        key: str,
        cls: type[M],
        handler: Any,
        local_capacity: int = 1,
    ) -> None:
        self.key = key
        self.cls = cls
        self._node = node
        self._sub = node.session.declare_subscriber(key, handler)
        self._deadline = 0.0  # monotonic time at which the service thread wakes us
        self.latest: M | None = None
        self.latest_time = -math.inf  # monotonic time of receipt of `latest`
        self.received = 0
        self.rejected = 0
        # Messages from nodes of this process (a placement's LocalBus), already decoded;
        # a full queue drops its oldest, as the ring of a latest-value input does.
        self._local: deque[M] = deque(maxlen=local_capacity)
        self._bus = node.bus
        if self._bus is not None:
            self._bus.register(self)

    # -- the local bus -------------------------------------------------------------
    def deliver(self, msg: Any) -> None:
        """Called by a publisher of this process (any thread): queue, wake a blocked loop."""
        if type(msg) is not self.cls:  # another type on a matching key: through the codec
            try:
                msg = self.cls.from_bytes(msg.to_bytes())
            except DecodeError as exc:
                self.rejected += 1
                self._node.counters.add("rejected")
                self._node.last_reject = str(exc)
                return
        local = self._local
        if len(local) == local.maxlen and local.maxlen > 1:
            self._node.counters.add("dropped")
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
        except DecodeError as exc:
            self.rejected += 1
            self._node.counters.add("rejected")
            self._node.last_reject = str(exc)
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
            self._node.session.put(
                self.key, _WAKE, allowed_destination=zenoh.Locality.SESSION_LOCAL
            )

    def age(self, now: float | None = None) -> float:
        """Seconds since the last valid message (inf if none)."""
        return (time.monotonic() if now is None else now) - self.latest_time

    def undeclare(self) -> None:
        if self._bus is not None:
            self._bus.unregister(self)
        self._sub.undeclare()


class LatestInput(_Input[M]):
    """Latest-value input (a ring of one), for control inputs in realtime mode."""

    def __init__(self, node: Node, key: str, cls: type[M]) -> None:
        super().__init__(node, key, cls, zenoh.handlers.RingChannel(1))
        self._seen: M | None = None

    def poll(self) -> M | None:
        """The newest message not returned before, or None."""
        msg = self._try()
        if msg is None:
            return None
        self._seen = msg
        return msg

    def wait(self, timeout: float) -> M | None:
        """Block up to ``timeout`` seconds for a new message."""
        msg = self.poll()
        if msg is not None:
            return msg
        deadline = time.monotonic() + timeout
        while not self._node.stopping.is_set():
            if timeout < 0.02:  # below the service thread's resolution: sleep-poll
                time.sleep(min(5e-5, max(0.0, deadline - time.monotonic())))
                msg = self.poll()
            else:
                msg, _ = self._recv_blocking(deadline)
            if msg is not None:
                self._seen = msg
                return msg
            if time.monotonic() >= deadline:
                return None
        return None


class FifoInput(_Input[M]):
    """A queue of messages (events): drain() returns every message since the last call."""

    def __init__(self, node: Node, key: str, cls: type[M], capacity: int = 1024) -> None:
        super().__init__(node, key, cls, zenoh.handlers.FifoChannel(capacity), capacity)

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


class LockstepInput(_Input[M]):
    """Delivers the message of an exact tick, in tick order (DESIGN section 5)."""

    def __init__(
        self, node: Node, key: str, cls: type[M], capacity: int = 256, max_ahead: int = 64
    ) -> None:
        super().__init__(node, key, cls, zenoh.handlers.FifoChannel(capacity), capacity)
        self._ahead: dict[int, M] = {}
        self._max_ahead = max_ahead
        self.timeout = node.cfg.timing.lockstep_timeout_s

    def _file(self, msg: M, tick: int) -> M | None:
        if msg.tick == tick:
            return msg
        if msg.tick < tick:
            self._node.counters.add("stale")  # older than wanted: already answered
        elif len(self._ahead) < self._max_ahead:
            self._ahead[msg.tick] = msg
        else:
            self._node.counters.add("dropped")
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

    def wait_for(self, tick: int, timeout: float | None = None) -> M | None:
        """The message of ``tick`` (None for tick < 0). Raises LockstepTimeout."""
        if tick < 0:
            return None
        if self._ahead:
            msg = self._ahead.pop(tick, None)
            for old in [t for t in self._ahead if t < tick]:
                del self._ahead[old]
                self._node.counters.add("stale")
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
            if self._node.stopping.is_set():
                raise LockstepTimeout(self.key, tick, 0.0)
            msg, woke = self._recv_blocking(deadline)
            if msg is not None and self._file(msg, tick) is not None:
                return msg
            if woke and time.monotonic() >= deadline:
                self._node.counters.add("lockstep_timeouts")
                self._node.fault("lockstep_timeout", key=self.key, tick=tick)
                raise LockstepTimeout(self.key, tick, timeout)


# ----------------------------------------------------------------------------------------
# Pacing and statistics
# ----------------------------------------------------------------------------------------
class Pacer:
    """Wall-clock pacing for realtime mode; counts overruns instead of drifting."""

    def __init__(self, dt: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.dt = dt
        self._clock = clock
        self._next = clock() + dt
        self.overruns = 0
        self.ticks = 0

    def wait(self) -> int:
        """Sleep to the next period; returns the periods missed since the last call."""
        self.ticks += 1
        now = self._clock()
        missed = 0
        if now > self._next + self.dt:
            missed = int((now - self._next) / self.dt)
            self.overruns += missed
            self._next += missed * self.dt
        remaining = self._next - now
        if remaining > 0:
            time.sleep(remaining)
        self._next += self.dt
        return missed


class TickStats:
    """Tick compute times in a preallocated ring; percentiles computed off the loop."""

    def __init__(self, size: int = 2000) -> None:
        self._buf = np.zeros(size)
        self._i = 0
        self.count = 0

    def add(self, seconds: float) -> None:
        self._buf[self._i] = seconds
        self._i = (self._i + 1) % self._buf.size
        self.count += 1

    def percentiles_us(self) -> tuple[float, float]:
        n = min(self.count, self._buf.size)
        if n == 0:
            return 0.0, 0.0
        p50, p99 = np.percentile(self._buf[:n], [50, 99])
        return float(p50 * 1e6), float(p99 * 1e6)


# ----------------------------------------------------------------------------------------
# Node base
# ----------------------------------------------------------------------------------------
class Node:
    """Base of every service node: a core wired to Zenoh.

    Subclasses declare publishers and inputs in ``__init__`` and implement ``loop()``.
    """

    SERVICE: ClassVar[str] = "node"

    def __init__(
        self,
        name: str,
        cfg: ServiceConfig,
        session: zenoh.Session | None = None,
        bus: LocalBus | None = None,
    ) -> None:
        self.name = name
        self.bus = bus  # set by a placement that runs several nodes in one process
        self.cfg = cfg
        self.keys = Keys(cfg.robot)
        self.stopping = threading.Event()
        self.started = threading.Event()
        self.counters = Counters()
        self.last_reject = ""
        self.state = "starting"
        self.stats = TickStats()
        self.exit_code = 0
        self._own_session = session is None
        self.session = open_session(cfg.zenoh) if session is None else session
        self._inputs: list[_Input] = []
        self._publishers: list[Publisher] = []
        self._events = self.publisher(self.keys.events, qos="event", record=False)
        self._health = self.publisher(self.keys.health(name), qos="bulk", record=False)
        self._queryable = self.session.declare_queryable(
            self.keys.ctl(name), zenoh.handlers.FifoChannel(64)
        )
        self._token = self.session.liveliness().declare_token(self.keys.alive(name))
        # The e-stop every node obeys (docs/architecture.md, "E-stop"): an active
        # ``estop`` Event on tele/{robot}/estop, from the operator or any node's ctl estop.
        self.estopped = False
        self._estop_in = self.fifo_input(self.keys.estop, Event, capacity=256)
        self._estop_pub = self.publisher(self.keys.estop, qos="estop", record=False)
        self._loop_thread: threading.Thread | None = None
        self._service_thread = threading.Thread(
            target=self._service, name=f"{name}-service", daemon=True
        )
        self._closed = False
        self._ticks_at_health = 0
        self._t_health = time.monotonic()
        self._service_thread.start()

    # -- declarations -----------------------------------------------------------------
    def publisher(
        self, key: str, qos: QoS = "control", record: bool = True, only_when_matched: bool = False
    ) -> Publisher:
        """A publisher; ``record`` adds the decimated recording copy (1 kHz streams)."""
        if qos == "control" and self.lockstep:
            qos = "control_lockstep"  # type: ignore[assignment]
        every = self.cfg.record.every if record and qos != "event" else 0
        rec_qos = "record_lockstep" if self.lockstep else "bulk"
        rec_key = self.keys.rec(key) if every else None
        pub = Publisher(
            self.session, key, qos, rec_key, every, rec_qos, only_when_matched, self.bus
        )
        self._publishers.append(pub)
        return pub

    def latest_input(self, key: str, cls: type[M]) -> LatestInput[M]:
        inp = LatestInput(self, key, cls)
        self._inputs.append(inp)
        return inp

    def fifo_input(self, key: str, cls: type[M], capacity: int = 1024) -> FifoInput[M]:
        inp = FifoInput(self, key, cls, capacity)
        self._inputs.append(inp)
        return inp

    def lockstep_input(self, key: str, cls: type[M], capacity: int = 256) -> LockstepInput[M]:
        inp = LockstepInput(self, key, cls, capacity)
        self._inputs.append(inp)
        return inp

    # -- what subclasses use ------------------------------------------------------------
    @property
    def lockstep(self) -> bool:
        return self.cfg.timing.mode == "lockstep"

    def loop(self) -> None:
        """The service's main loop; returns soon after ``self.stopping`` is set.

        By default: hold at the start gate, then run ``loop_lockstep`` or ``loop_realtime``.
        """
        if not self.wait_for_start():  # the launcher's start gate (timing.wait_for_start)
            return
        self.set_state("active")
        if self.lockstep:
            self.loop_lockstep()
        else:
            self.loop_realtime()

    def loop_lockstep(self) -> None:
        """Lockstep work of the service; the base only answers control requests."""
        while not self.stopping.wait(0.05):
            self.process_control()

    def loop_realtime(self) -> None:
        """Realtime work of the service; the base only answers control requests."""
        self.loop_lockstep()

    def handle_control(self, op: str, args: dict) -> dict:
        """Answer a control request (``ctl`` queryable). Override; return a plain dict."""
        raise ValueError(f"unknown op {op!r}; allowed: status")

    def on_stop(self) -> None:
        """Called on the loop thread after ``loop()`` returns, before undeclaring."""

    def wait_for_start(self) -> bool:
        """Hold a clock source until `start` (when timing.wait_for_start); False if stopped."""
        if not self.cfg.timing.wait_for_start:
            self.started.set()
        while not self.started.is_set():
            if self.stopping.wait(0.005):
                return False
            self.process_control()
        return not self.stopping.is_set()

    def count(self, name: str, n: int = 1) -> None:
        self.counters.add(name, n)

    def record_tick(self, seconds: float) -> None:
        self.stats.add(seconds)

    def set_state(self, state: str) -> None:
        self.state = state

    def event(self, kind: str, tick: int = -1, t: float = 0.0, **payload: Any) -> None:
        msg = Event(
            seq=self._events.next_seq(),
            tick=tick,
            t=t,
            kind=kind,
            source=self.name,
            payload=_plain(payload),
        )
        self._events.put(msg)

    def fault(self, reason: str, **payload: Any) -> None:
        """Report a fault (Event + Health faulted); the loop decides on the safe action."""
        self.count("faults")
        self.set_state("faulted")
        self.event("fault", reason=reason, **payload)

    def on_estop(self, event: Event) -> int:
        """Go to (or stay in) the service's safe state; called from the loop for every
        active e-stop, so it must be idempotent. Returns the tick it took effect at, for
        the service's ``estop`` report (-1: the service has no tick)."""
        return -1

    def on_clear_estop(self) -> None:
        """Leave the e-stop's safe state (ctl clear_estop on this service)."""

    def _take_estop(self, ev: Event) -> None:
        self.count("estop_received")
        tick = self.on_estop(ev)  # every time: a service's own reset may have left it
        if not self.estopped:  # the report, once per e-stop
            self.estopped = True
            self.counters["estopped"] = 1
            reason = ev.payload.get("reason", "")
            self.event("estop", tick=tick, active=True, by=ev.source, reason=reason)

    def clear_estop(self, by: str = "ctl") -> None:
        """This service leaves the e-stop (ctl clear_estop; never a broadcast)."""
        self.on_clear_estop()
        if self.estopped:
            self.estopped = False
            self.counters["estopped"] = 0
            self.event("estop", active=False, by=by)

    def _send_estop(self, reason: str) -> Event:
        ev = Event(seq=self._estop_pub.next_seq(), kind="estop", source=self.name,
                   payload={"active": True, "reason": reason})  # fmt: skip
        self._estop_pub.put(ev)
        return ev

    def process_control(self) -> int:
        """Obey the e-stop, answer queued control requests; call from the loop.
        Returns how many requests."""
        for ev in self._estop_in.drain():
            if ev.kind == "estop" and ev.payload.get("active", True):
                self._take_estop(ev)  # active false is nobody's order: clearing is per service
        n = 0
        while (query := self._queryable.try_recv()) is not None:
            n += 1
            reply = self._answer(query)
            try:
                query.reply(query.key_expr, msgpack.packb(reply, use_bin_type=True))
            except Exception as exc:  # the querier may have gone; never kill the loop
                self.count("control_reply_failed")
                log.debug("control reply failed: %s", exc)
            query.drop()
        return n

    def _answer(self, query: Any) -> dict:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            req = msgpack.unpackb(raw, raw=False) if raw else {}
            if not isinstance(req, dict) or not isinstance(req.get("op"), str):
                raise ValueError("request must be a map with a string 'op'")
            args = req.get("args") or {}
            if not isinstance(args, dict):
                raise ValueError("'args' must be a map")
            if req["op"] == "status":
                return {"ok": True, "health": to_jsonable(self.health_message())}
            if req["op"] == "start":
                self.started.set()
                return {"ok": True, "started": True}
            if req["op"] == "estop":  # one service asked: every service stops
                self._take_estop(self._send_estop(str(args.get("reason", "ctl"))))
                return {"ok": True, "estop": True}
            if req["op"] == "clear_estop":
                self.clear_estop()
                return {"ok": True, "estop": False}
            result = self.handle_control(req["op"], args)
            return {"ok": True, **(result or {})}
        except Exception as exc:
            self.count("control_errors")
            return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}

    # -- health -------------------------------------------------------------------
    def health_message(self) -> Health:
        now = time.monotonic()
        dt = max(now - self._t_health, 1e-9)
        rate = (self.stats.count - self._ticks_at_health) / dt
        self._ticks_at_health = self.stats.count
        self._t_health = now
        p50, p99 = self.stats.percentiles_us()
        counters = dict(self.counters)
        prefix = len(self.keys.ns) + 1
        for inp in self._inputs:
            counters[f"received:{inp.key[prefix:]}"] = inp.received
        return Health(
            seq=self._health.next_seq(),
            t=now,
            service=self.name,
            state=self.state,
            loop_rate_hz=rate,
            tick_p50_us=p50,
            tick_p99_us=p99,
            counters=counters,
        )

    def _service(self) -> None:
        period = 1.0 / max(self.cfg.timing.health_hz, 0.1)
        next_health = time.monotonic()
        while not self.stopping.is_set():
            now = time.monotonic()
            for inp in self._inputs:
                deadline = inp._deadline
                if deadline and now >= deadline:
                    inp.wake()
            if now >= next_health:
                next_health = now + period
                try:
                    self._health.put(self.health_message())
                except Exception as exc:
                    log.debug("health publish failed: %s", exc)
            self.stopping.wait(min(0.01, period))

    # -- life cycle -----------------------------------------------------------------
    def run(self) -> None:
        """Run the loop on the calling thread, then tear down. Sets ``exit_code``."""
        try:
            if self.state == "starting":
                self.set_state("ready")
            self.loop()
        except LockstepTimeout as exc:
            if not self.stopping.is_set():
                log.error("%s: %s", self.name, exc)
                self.exit_code = 1
        except Exception:
            log.exception("%s: loop failed", self.name)
            self.exit_code = 1
            with contextlib.suppress(Exception):
                self.fault("exception")
        finally:
            self.set_state("stopping")
            try:
                self.on_stop()
            except Exception:
                log.exception("%s: on_stop failed", self.name)
            self.close()

    def start(self) -> threading.Thread:
        """Run the node on a thread of its own (in-process use and tests)."""
        self._loop_thread = threading.Thread(target=self.run, name=f"{self.name}-loop")
        self._loop_thread.start()
        return self._loop_thread

    def stop(self) -> None:
        """Ask the loop to finish (from any thread); wakes every blocked input."""
        if self.stopping.is_set():
            return
        self.stopping.set()
        for inp in self._inputs:
            inp.wake()

    def join(self, timeout: float | None = 5.0) -> bool:
        if self._loop_thread is not None:
            self._loop_thread.join(timeout)
            return not self._loop_thread.is_alive()
        return True

    def close(self) -> None:
        """Undeclare everything, then close the session if this node opened it."""
        if self._closed:
            return
        self._closed = True
        self.stopping.set()
        self._service_thread.join(2.0)
        with contextlib.suppress(Exception):
            self._health.put(self.health_message())
        for inp in self._inputs:
            _quiet(inp.undeclare)
        for pub in self._publishers:
            _quiet(pub.undeclare)
        _quiet(self._queryable.undeclare)
        _quiet(self._token.undeclare)
        if self._own_session:
            _quiet(self.session.close)

    # -- process entry point ------------------------------------------------------------
    @classmethod
    def main(cls, cfg_cls: type[ServiceConfig], argv: Sequence[str] | None = None) -> int:
        """``python -m services.<name>``: parse args, run until done or signalled."""
        from common.process import Member, run_process

        return run_process([Member(cls, cfg_cls, list(sys.argv[1:] if argv is None else argv))])


def service_argparser(service: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"python -m services.{service}")
    parser.add_argument("--config", help="TOML config file")
    parser.add_argument("--robot", help="robot id (key namespace tele/{robot})")
    parser.add_argument("--mode", choices=["lockstep", "realtime"], help="timing.mode")
    parser.add_argument("--connect", action="append", help="zenoh endpoint to connect to")
    parser.add_argument("--listen", action="append", help="zenoh endpoint to listen on")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="config override"
    )
    parser.add_argument("--log-level", default="info")
    parser.add_argument(
        "--print-config",
        action="store_true",
        help="print the resolved config (defaults <- file <- env <- overrides) as TOML, exit",
    )
    return parser


def load_service_config(
    cfg_cls: type[ServiceConfig],
    args: argparse.Namespace,
    env: Mapping[str, str] | None = None,
) -> Any:
    """The config a service process builds from its arguments (and ``env``, default
    os.environ); the launcher calls it too, to validate and record what each service gets."""
    overrides = list(args.set)
    if args.robot:
        overrides.append(f"robot={json.dumps(args.robot)}")
    if args.mode:
        overrides.append(f"timing.mode={json.dumps(args.mode)}")
    if args.connect:
        overrides.append(f"zenoh.connect={json.dumps(args.connect)}")
    if args.listen:
        overrides.append(f"zenoh.listen={json.dumps(args.listen)}")
    return config_mod.load(cfg_cls, args.config, overrides, env=env)


CTL_ATTEMPT_S = 0.3  # the first attempt; each later one is twice as long, within the deadline


def control(
    session: zenoh.Session, keys: Keys, service: str, op: str, timeout: float = 2.0, **args: Any
) -> dict:
    """Send a control request to a service's queryable; returns its reply (or an error map).

    A session just opened has no route to the queryable yet (the first query of a fresh
    session got no reply, across hosts and on a loaded machine), so this waits for one:
    a querier's matching status turns true once the session knows a queryable on the
    key. The request then goes out; one that gets no reply (lost, or a service busy past
    the attempt) is sent again, in attempts of 0.3, 0.6, 1.2 ... s, until ``timeout``.
    Every control op is safe to repeat except ``push``, which is sent once.
    """
    payload = msgpack.packb({"op": op, "args": _plain(args)}, use_bin_type=True)
    deadline = time.monotonic() + timeout
    key = keys.ctl(service)
    querier = session.declare_querier(key)
    try:
        while not querier.matching_status.matching:
            if time.monotonic() >= deadline:
                return {"ok": False, "error": f"no route to {key} within {timeout} s "
                        f"(is {service} running? `telelocomotion status`)"}  # fmt: skip
            time.sleep(0.002)
        attempt = CTL_ATTEMPT_S
        while True:
            left = deadline - time.monotonic()
            wait = max(0.01, min(attempt, left))
            for reply in session.get(key, payload=payload, timeout=wait):
                if reply.ok is not None:
                    try:
                        return msgpack.unpackb(reply.ok.payload.to_bytes(), raw=False)
                    except Exception as exc:
                        return {"ok": False, "error": f"bad reply: {exc}"}
                error = str(reply.err.payload.to_string())
                if error != "Timeout":  # zenoh's own reply to a query that timed out
                    return {"ok": False, "error": error}
            if deadline - time.monotonic() <= 0.01 or op == "push":
                return {"ok": False, "error": f"no reply from {service} within {timeout} s"}
            attempt *= 2
    finally:
        querier.undeclare()


def alive_services(
    session: zenoh.Session, keys: Keys, timeout: float = 1.0, service: str = "*"
) -> set[str]:
    """Services whose liveliness token is present now (``service``: that one only)."""
    out = set()
    for reply in session.liveliness().get(keys.alive(service), timeout=timeout):
        if reply.ok is not None:
            out.add(keys.service_of(str(reply.ok.key_expr)))
    return out


class LivelinessWatch:
    """Tracks which services are alive, from liveliness put/delete samples."""

    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self._keys = keys
        self._sub = session.liveliness().declare_subscriber(
            keys.alive("*"), zenoh.handlers.FifoChannel(256), history=True
        )
        self.alive: set[str] = set()

    def update(self) -> set[str]:
        while (sample := self._sub.try_recv()) is not None:
            name = self._keys.service_of(str(sample.key_expr))
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(name)
            else:
                self.alive.discard(name)
        return self.alive

    def undeclare(self) -> None:
        self._sub.undeclare()


class Subscription(Generic[M]):
    """A plain subscription for tools outside a Node (launcher, recorder, tests)."""

    def __init__(
        self, session: zenoh.Session, key: str, cls: type[M] | None = None, capacity: int = 4096
    ) -> None:
        self.cls = cls
        self._sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
        self.rejected = 0

    def drain_raw(self) -> list[tuple[str, bytes]]:
        out = []
        while (sample := self._sub.try_recv()) is not None:
            out.append((str(sample.key_expr), sample.payload.to_bytes()))
        return out

    def drain(self) -> list[M]:
        out = []
        for _key, payload in self.drain_raw():
            if not payload:
                continue
            try:
                out.append(self.cls.from_bytes(payload))  # type: ignore[union-attr]
            except DecodeError:
                self.rejected += 1
        return out

    def recv_raw(self) -> tuple[str, bytes]:
        sample = self._sub.recv()
        return str(sample.key_expr), sample.payload.to_bytes()

    def undeclare(self) -> None:
        self._sub.undeclare()


def declare_publisher(
    session: zenoh.Session,
    key: str,
    qos: QoS = "control",
    record_key: str | None = None,
    record_every: int = 0,
) -> Publisher:
    """A publisher for tools outside a Node (``record_key``: with a recording copy)."""
    return Publisher(session, key, qos, record_key, record_every)


def _plain(value: Any) -> Any:
    """Payload values as msgpack-able plain data (numpy scalars/arrays become lists/floats)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _quiet(fn: Callable[[], Any]) -> None:
    try:
        fn()
    except Exception as exc:
        log.debug("teardown: %s", exc)
