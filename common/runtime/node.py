"""The Node base of every service: a core wired to Zenoh.

Threads of a node:
- the *loop* thread runs ``Node.loop()`` (the service's 1 kHz work). It reads its inputs
  by blocking on Zenoh channel handlers (``recv()``), never through Python callbacks.
- the *service* thread publishes Health at ``timing.health_hz`` and wakes inputs whose
  wait has timed out (common/runtime/inputs.py).
- the main thread (``Node.main``) owns the signal handlers: SIGTERM/SIGINT set the stop
  event, which wakes every input, and the loop returns.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, TypeVar

import msgpack
import zenoh

from common.config import ServiceConfig
from common.dataflow import EDGES
from common.keys import Keys
from common.local_bus import LocalBus
from common.messages import Event, Health, to_jsonable
from common.runtime.client import plain
from common.runtime.inputs import FifoInput, Input, LatestInput, LockstepInput, LockstepTimeout, M
from common.runtime.pacing import Counters, TickStats
from common.runtime.publish import Publisher, QoS
from common.runtime.session import open_session
from common.runtime.ticks import Output, Port, TickPlan, run_ticks, serve

I = TypeVar("I", bound=Input)

log = logging.getLogger("telelocomotion.node")


class Node:
    """Base of every service node: a core wired to Zenoh.

    Subclasses declare their outputs and ports by edge name (common/dataflow.py) in
    ``__init__`` and return their tick from ``tick_plan()`` (common/runtime/ticks.py runs
    it), or, if not ticked, implement ``serve_once()``.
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
        self.state = "starting"
        self.stats = TickStats()
        self.exit_code = 0
        self._own_session = session is None
        self.session = open_session(cfg.zenoh) if session is None else session
        self._inputs: list[Input] = []
        self._publishers: list[Publisher] = []
        self.outputs: dict[str, Any] = {}  # by edge name: what ``publish`` puts an Output on
        self.tick = -1  # the tick the loop is at (set by the runtime's tick loop)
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

    def _declare(self, kind: type[I], key: str, cls: type, **extra: Any) -> I:
        """An input of this node: its counts go to the node's counters, the stop wakes it."""
        inp = kind(
            self.session, key, cls, counters=self.counters, stopping=self.stopping, bus=self.bus,
            **extra,
        )  # fmt: skip
        self._inputs.append(inp)
        return inp

    def latest_input(self, key: str, cls: type[M]) -> LatestInput[M]:
        return self._declare(LatestInput, key, cls)

    def fifo_input(self, key: str, cls: type[M], capacity: int = 1024) -> FifoInput[M]:
        return self._declare(FifoInput, key, cls, capacity=capacity)

    def lockstep_input(self, key: str, cls: type[M], capacity: int = 256) -> LockstepInput[M]:
        return self._declare(
            LockstepInput, key, cls, timeout=self.cfg.timing.lockstep_timeout_s,
            on_timeout=self._lockstep_fault, capacity=capacity,
        )  # fmt: skip

    def output(self, edge: str, only_when_matched: bool = False) -> Publisher:
        """The publisher of edge ``edge`` of common/dataflow.py (its key, QoS, recording)."""
        e = EDGES[edge]
        if e.producer != self.SERVICE:
            raise ValueError(f"edge {edge!r} is produced by {e.producer}, not {self.SERVICE}")
        pub = self.publisher(getattr(self.keys, e.key), qos=e.qos,  # type: ignore[arg-type]
                             record=e.recorded, only_when_matched=only_when_matched)  # fmt: skip
        self.outputs[edge] = pub
        return pub

    def port(
        self,
        edge: str,
        on_timeout: Callable[[int], Any] | None = None,
        want: Callable[[int], int] | None = None,
        delay: int | str | None = "edge",
        timeout: float | None = None,
    ) -> Port:
        """An input of edge ``edge`` for the tick loop: in lockstep the message of tick
        ``k - delay`` (a lockstep input), else the newest (a latest-value input).
        ``delay``: the edge's (default), or None to read the newest in lockstep too."""
        e = EDGES[edge]
        if self.SERVICE not in e.consumers:
            raise ValueError(f"edge {edge!r} is consumed by {e.consumers}, not {self.SERVICE}")
        d = e.delay if delay == "edge" else delay
        key = e.key_expr(self.keys, self.cfg.record.every)
        if self.lockstep and d is not None:
            inp: Input = self.lockstep_input(key, e.message)  # type: ignore[arg-type]
        else:
            inp = self.latest_input(key, e.message)  # type: ignore[arg-type]
        return Port(edge, inp, d, on_timeout, want, timeout)  # type: ignore[arg-type]

    def publish(self, out: Output) -> None:
        """Put an Output's messages on this node's outputs and its events on the bus."""
        outputs = self.outputs
        for name, msg in out.messages:
            outputs[name].put(msg)
        for kind, payload in out.events:
            self.event(kind, tick=out.tick, t=out.t, **payload)

    def _lockstep_fault(self, key: str, tick: int) -> None:
        self.fault("lockstep_timeout", key=key, tick=tick)

    # -- what subclasses use ------------------------------------------------------------
    @property
    def lockstep(self) -> bool:
        return self.cfg.timing.mode == "lockstep"

    def loop(self) -> None:
        """The service's main loop; returns soon after ``self.stopping`` is set.

        Holds at the start gate, then runs the node's tick plan in its mode
        (common/runtime/ticks.py), or, for a node without one, ``serve_once`` in a loop.
        """
        if not self.wait_for_start():  # the launcher's start gate (timing.wait_for_start)
            return
        self.set_state("active")
        plan = self.tick_plan()
        if plan is not None:
            run_ticks(self, plan)
        else:
            serve(self, self.serve_once)

    def tick_plan(self) -> TickPlan | None:
        """The node's tick (stages and ports); None: the node is served, not ticked."""
        return None

    def serve_once(self) -> None:
        """One round of a node that is not ticked; the base only idles."""
        self.stopping.wait(0.05)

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

    def catch_up(self, missed: int, cap: int) -> int:
        """How many of the ``missed`` periods a realtime stage steps on its return (at most
        ``cap``), counted as ``catch_up_ticks``; more missed than that is a ``stall``."""
        n = min(missed, max(0, cap))
        if missed > n:
            self.count("stalls")
        if n:
            self.count("catch_up_ticks", n)
        return n

    def record_tick(self, seconds: float) -> None:
        self.stats.add(seconds)

    def set_state(self, state: str) -> None:
        self.state = state

    def event(self, kind: str, tick: int = -1, t: float = 0.0, **payload: Any) -> None:
        msg = Event(
            tick=tick,
            t=t,
            kind=kind,
            source=self.name,
            payload=plain(payload),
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
        ev = Event(kind="estop", source=self.name,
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
                deadline = inp.wake_deadline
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


def _quiet(fn: Callable[[], Any]) -> None:
    try:
        fn()
    except Exception as exc:
        log.debug("teardown: %s", exc)
