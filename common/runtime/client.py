"""What tools outside a Node use: control requests, liveliness, plain subscriptions.

The launcher, the ``telelocomotion`` CLI, the recorder, benches and tests use these; a
service node uses the Node base instead.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, Generic

import msgpack
import numpy as np
import zenoh

from common.keys import Keys
from common.messages import DecodeError
from common.runtime.inputs import M
from common.runtime.publish import Publisher, QoS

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
    payload = msgpack.packb({"op": op, "args": plain(args)}, use_bin_type=True)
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
            # A message that does not decode is left out (the producer's Health counts it).
            with contextlib.suppress(DecodeError):
                out.append(self.cls.from_bytes(payload))  # type: ignore[union-attr]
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


def plain(value: Any) -> Any:
    """Payload values as msgpack-able plain data (numpy scalars/arrays become lists/floats)."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
