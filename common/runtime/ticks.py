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

    @property
    def value(self) -> Any:
        """Lockstep: the message this port gave last (of the tick it read last)."""
        return self._value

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
    (``run(k, *values, missed=n)`` for a paced realtime stage); returns an Output or None.
    ``outputs``: the edges it produces (common/dataflow.py; the one-thread order is checked
    against them)."""

    run: Callable[..., Output | None]
    ports: Sequence[Port] = ()
    paced: bool = False  # realtime: wait for the period before this stage
    outputs: Sequence[str] = ()


@dataclass
class TickPlan:
    stages: Sequence[Stage]
    # None: lockstep counts ticks, realtime follows the Pacer. A port: each of its messages
    # starts a tick (k = its tick): realtime only, or in both modes with ``clock_modes``
    clock: Port | None = None
    clock_modes: tuple[str, ...] = ("realtime",)
    clock_timeout_s: float = 0.1  # a wait on the clock longer than this calls ``on_idle``
    on_idle: Callable[[], None] | None = None  # default: count "late"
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


class Ticker:
    """A node's tick, run by the loop of its mode or, stage by stage, by a placement that
    runs several nodes on one thread (common/runtime/one_thread.py)."""

    def __init__(self, node: Node, plan: TickPlan) -> None:
        self.node = node
        self.plan = plan
        self.stages = tuple(plan.stages)
        self.lockstep = node.lockstep
        mode = "lockstep" if node.lockstep else "realtime"
        self.clock = plan.clock if mode in plan.clock_modes else None
        self.pacer = (
            Pacer(node.cfg.timing.dt) if (self.clock is None and not node.lockstep) else None
        )
        self.head: Any = None  # the clock port's message of this tick
        self.busy = 0.0  # the stages' own time this tick, not their waits: the tick time
        node.tick = plan.first_tick

    def start(self) -> None:
        if self.lockstep and self.plan.await_first is not None:
            _await_first(self.node, self.plan)

    def begin(self) -> bool:
        """Control requests, the node's before_tick, the clock; False: no tick now (it has
        waited: a period, or the clock's timeout)."""
        node, plan = self.node, self.plan
        node.process_control()
        before = plan.before_tick
        if before is not None and not before():
            if self.pacer is not None:
                self.pacer.wait()
            else:
                node.stopping.wait(0.005)
            return False
        if self.clock is not None:
            head = self.clock.inp.wait(plan.clock_timeout_s)
            if head is None:
                if plan.on_idle is not None:
                    plan.on_idle()
                else:
                    node.count("late")
                return False
            self.head = head
            node.tick = head.tick
        self.busy = 0.0
        return True

    def stage(self, i: int) -> None:
        """Gather stage ``i``'s inputs, run it, publish its Output (raises Retry, Stop)."""
        node, stage = self.node, self.stages[i]
        k = node.tick
        missed = 0
        if self.lockstep:
            values = [self.head if p is self.clock else p.lockstep(k) for p in stage.ports]
        else:
            if stage.paced and self.pacer is not None:
                missed = self.pacer.wait()
                node.counters["overruns"] = self.pacer.overruns
            values = [self.head if p is self.clock else p.newest() for p in stage.ports]
        t0 = time.perf_counter()
        out = stage.run(k, *values, missed=missed) if stage.paced else stage.run(k, *values)
        self.busy += time.perf_counter() - t0
        if out is not None:
            node.publish(out)

    def retry(self, again: Retry) -> None:
        if again.tick is not None:
            self.node.tick = again.tick

    def end(self) -> None:
        self.node.record_tick(self.busy)
        self.node.tick += 1

    def run(self) -> None:
        """The node's loop: tick after tick until it stops."""
        self.start()
        stopping = self.node.stopping
        n = len(self.stages)
        while not stopping.is_set():
            if not self.begin():
                continue
            try:
                for i in range(n):
                    self.stage(i)
            except Retry as again:
                self.retry(again)
                continue
            self.end()


def run_ticks(node: Node, plan: TickPlan) -> None:  # the generic loop of DESIGN section 5
    """The node's loop in its mode; returns when the node stops or a stage raises Stop."""
    try:
        Ticker(node, plan).run()
    except Stop:
        return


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
