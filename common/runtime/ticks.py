"""The tick loops of the runtime, one per mode, shared by every ticked node (DESIGN section 5).

A node declares its tick as a ``TickPlan``: one or more ``Stage``s, each naming the input
``Port``s it reads (edges of common/dataflow.py) and a function of the node that turns the
ports' messages into an ``Output``. The loop gathers the inputs of tick k, calls the stage,
and publishes what it returns through the node's outputs, stage after stage: a stage's
output is out before the next stage waits (the sim publishes RobotState(k) before it waits
for MotorCommand(k)).

- lockstep: a port gives the message of tick ``k - delay`` (the edge's delay), waited for;
  a port whose edge has no delay gives its newest message. A wait that times out calls
  the port's ``on_timeout(tick)``: it returns the value to use instead, or raises
  ``Retry`` (the tick again from its first stage, after control requests; optionally from
  another tick) or ``Stop``. A port keeps the message of the tick it gave last, so a
  retried tick does not wait again for what it already has.
- realtime: the tick starts on the node's clock: the Pacer (``clock=None``; a stage with
  ``paced=True`` waits for the period first, the periods missed go to the stage as
  ``missed``), or a blocking wait for a port's next message (``clock=port``, the controller
  answering each RobotState). A port gives its newest message not given before, or None.

Both loops answer control requests and obey the e-stop once per tick (Node.process_control).
A node that is not ticked (the gateway answers UDP packets, the recorder writes what comes)
runs ``serve``: the same control handling around the node's ``serve_once``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from common.runtime.inputs import LockstepTimeout
from common.runtime.pacing import Pacer

if TYPE_CHECKING:
    from common.runtime.node import Node


class Retry(Exception):
    """Raised by a port's ``on_timeout`` (or a stage): run the tick again; ``tick``: from
    that tick instead (the producer moved on)."""

    def __init__(self, tick: int | None = None) -> None:
        super().__init__(tick)
        self.tick = tick


class Stop(Exception):
    """Raised by a stage or a port's ``on_timeout``: the node's run is over."""


@dataclass
class Output:
    """What a stage of tick ``tick`` hands the runtime to publish.

    ``messages``: (output name, message) pairs, put on the node's output of that name in
    order; ``events``: (kind, payload) pairs, published as Events stamped ``tick``/``t``.
    """

    tick: int = -1
    t: float = 0.0
    messages: list[tuple[str, Any]] = field(default_factory=list)
    events: list[tuple[str, dict]] = field(default_factory=list)


class CallOutput:
    """An output that is not a publisher (the pilot's UDP link): ``put`` calls ``fn``."""

    def __init__(self, fn: Callable[[Any], None]) -> None:
        self.put = fn


class Port:
    """One input edge of a node's tick: its input, its lockstep delay, its timeout policy.

    ``want``: the tick of the message tick k reads in lockstep (default ``k - delay``);
    ``delay=None``: the newest message, never waited for.
    """

    def __init__(
        self,
        name: str,
        inp: Any,
        delay: int | None,
        on_timeout: Callable[[int], Any] | None = None,
        want: Callable[[int], int] | None = None,
        timeout: float | None = None,
    ) -> None:
        self.name = name
        self.timeout = timeout  # lockstep: the wait's limit (None: the input's own)
        self.inp = inp
        self.delay = delay
        self.on_timeout = on_timeout or _retry
        self._want = want
        self._tick = -(2**62)  # the tick of the cached message
        self._value: Any = None
        # lockstep, set by the node while its producer is lost: take the newest message of
        # the last ``window`` ticks if one is here, never wait (the node paces itself)
        self.window: int | None = None

    def want(self, k: int) -> int:
        if self._want is not None:
            return self._want(k)
        return k - (self.delay or 0)

    def lockstep(self, k: int) -> Any:
        """The message tick ``k`` reads (lockstep)."""
        if self.delay is None:
            return self.inp.latest
        return self.read(self.want(k))

    def read(self, want: int) -> Any:
        """The message of tick ``want``, waited for (None for want < 0); kept for a retry."""
        if want < 0:
            return None
        if want == self._tick:
            return self._value
        if self.window is not None:
            return self.inp.poll_for(want, self.window)
        try:
            value = self.inp.wait_for(want, self.timeout)
        except LockstepTimeout:
            if self.inp.stopping.is_set():
                raise Stop from None
            value = self.on_timeout(want)
        self._tick, self._value = want, value
        return value

    def newest(self) -> Any:
        return self.inp.poll()


def _retry(tick: int) -> Any:
    raise Retry


@dataclass
class Stage:
    """One step of a tick: ``run(k, *values)`` with the values of ``ports`` in order
    (``run(k, *values, missed=n)`` for a paced realtime stage); returns an Output or None."""

    run: Callable[..., Output | None]
    ports: Sequence[Port] = ()
    paced: bool = False  # realtime: wait for the period before this stage


@dataclass
class TickPlan:
    stages: Sequence[Stage]
    clock: Port | None = None  # realtime: None = the Pacer; a port = its next message
    clock_timeout_s: float = 0.1  # realtime, clock=port: a wait longer than this is "late"
    first_tick: int = 0
    # lockstep: before the first tick, wait for this port's first message while answering
    # control requests (an engage sent before the clocks start is taken at tick 0);
    # past ``await_first_s``, ``on_await_timeout()`` and the ticks begin without it
    await_first: Port | None = None
    await_first_s: float = 60.0
    on_await_timeout: Callable[[], None] | None = None
    # called before each tick (both modes), after ``node.tick`` is set: it may set it (a
    # node with its own clock), return False to skip the tick (paused: the loop waits a
    # period) or raise ``Stop`` (a tick budget reached)
    before_tick: Callable[[], bool] | None = None


def run_ticks(node: Node, plan: TickPlan) -> None:  # the generic loop of DESIGN section 5
    """The node's loop in its mode; returns when the node stops or a stage raises Stop."""
    try:
        if node.lockstep:
            _lockstep(node, plan)
        else:
            _realtime(node, plan)
    except Stop:
        return


def _lockstep(node: Node, plan: TickPlan) -> None:
    clock = time.perf_counter
    stopping = node.stopping
    before = plan.before_tick
    stages = plan.stages
    node.tick = plan.first_tick
    if plan.await_first is not None:
        _await_first(node, plan)
    while not stopping.is_set():
        node.process_control()
        if before is not None and not before():  # it may also set node.tick (its own clock)
            stopping.wait(0.005)
            continue
        busy = 0.0  # the stages' own time, not their waits: the node's tick time
        try:
            for stage in stages:
                k = node.tick
                values = [p.lockstep(k) for p in stage.ports]
                t0 = clock()
                out = stage.run(k, *values)
                busy += clock() - t0
                if out is not None:
                    node.publish(out)
        except Retry as again:
            if again.tick is not None:
                node.tick = again.tick
            continue
        node.record_tick(busy)
        node.tick += 1
    raise Stop


def _await_first(node: Node, plan: TickPlan) -> None:
    port = plan.await_first
    assert port is not None
    end = time.monotonic() + plan.await_first_s
    while not node.stopping.is_set():
        if port.inp.received or port.inp.ready():
            return
        node.process_control()
        if time.monotonic() > end:
            if plan.on_await_timeout is not None:
                plan.on_await_timeout()
            return
        node.stopping.wait(0.0005)
    raise Stop


def _realtime(node: Node, plan: TickPlan) -> None:
    clock = time.perf_counter
    stopping = node.stopping
    before = plan.before_tick
    stages = plan.stages
    source = plan.clock
    pacer = Pacer(node.cfg.timing.dt) if source is None else None
    node.tick = plan.first_tick
    head = None
    while not stopping.is_set():
        node.process_control()
        if before is not None and not before():
            if pacer is not None:
                pacer.wait()
            else:
                stopping.wait(0.005)
            continue
        if source is not None:
            head = source.inp.wait(plan.clock_timeout_s)
            if head is None:
                node.count("late")
                continue
            node.tick = head.tick
        busy = 0.0
        try:
            for stage in stages:
                if stage.paced and pacer is not None:
                    missed = pacer.wait()
                    node.counters["overruns"] = pacer.overruns
                    values = [p.newest() for p in stage.ports]
                    t0 = clock()
                    out = stage.run(node.tick, *values, missed=missed)
                else:
                    values = [head if p is source else p.newest() for p in stage.ports]
                    t0 = clock()
                    out = stage.run(node.tick, *values)
                busy += clock() - t0
                if out is not None:
                    node.publish(out)
        except Retry:
            continue
        node.record_tick(busy)
        node.tick += 1
    raise Stop


def serve(node: Node, serve_once: Callable[[], None]) -> None:
    """The loop of a node that is not ticked: control requests, then ``serve_once`` (which
    blocks at most a few ms waiting for its work), until the node stops."""
    stopping = node.stopping
    try:
        while not stopping.is_set():
            node.process_control()
            serve_once()
    except Stop:
        return
