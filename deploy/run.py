"""The whole stack running: ``run_stack`` starts the router and every service of
deploy/compose.yaml, each as its own process (or grouped by the placement), waits for
every liveliness token, starts the lockstep clocks, follows the run to the scenario's
end, and stops everything in order (also on Ctrl-C); ``standing_stack`` starts what
`up` starts, for tests and benchmarks.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import signal
import socket
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deploy import placement as placement_mod
from deploy import security
from deploy.compose import ServiceSpec
from deploy.plan import DEFAULT_PLACEMENT, compose_env, plan_stack
from deploy.run_folder import auto_wall_limit, keep_scenario, scenario_path, write_run_record
from deploy.stack import Stack, StartError, free_port, wait_for_liveliness, wait_tcp

CLOCK_SOURCES = ("sim", "pilot")


def live_view_spec(router: str, robot: str, port: int) -> ServiceSpec:
    """The live view's process: not a Node (no liveliness), stopped with the first wave."""
    argv = (sys.executable, "-m", "deploy.live_view", "--connect", router, "--robot", robot,
            "--port", str(port))  # fmt: skip
    return ServiceSpec(name="viewer", argv=argv)


@dataclass
class RunResult:
    ok: bool
    reason: str
    wall_time_s: float
    exit_codes: dict[str, int]
    events: list[dict[str, Any]]
    out: Path
    cpu_s: dict[str, float] = field(default_factory=dict)
    started: bool = True  # the clocks started (False: nothing ran, there is nothing to report)
    stop_s: dict[str, float] = field(default_factory=dict)  # SIGTERM to exit, per service


def run_stack(
    scenario: str,
    mode: str,
    out: Path,
    timeout: float = 0.0,
    start_timeout: float = 90.0,
    progress: bool = True,
    extra_env: Mapping[str, str] | None = None,
    death_grace_s: float = 7.0,  # > two lockstep timeouts: the fault chain settles
    sets: Sequence[str] = (),
    config_file: str | Path | None = None,
    command: Sequence[str] | None = None,
    header: str | None = None,
    engage_at_s: float | None = 0.0,
    placement: str = DEFAULT_PLACEMENT,
    certs: Path | None = None,
    view_port: int | None = None,
) -> RunResult:
    """Run one scenario with the whole distributed stack; returns what happened.

    ``certs`` (a folder made by `telelocomotion certs`): the secure profile, TLS with
    mutual authentication and the access-control list (docs/security.md).
    ``view_port``: also run the live view (deploy/live_view.py) serving Foxglove there.

    ``sets`` (``SERVICE.KEY=VALUE``) and ``config_file`` are per-service settings
    (deploy/settings.py); a bad one raises SettingsError before anything starts.
    ``header`` is printed once they are valid.

    The launcher watches the run at the stack's SCHED_FIFO level (the recorder's in
    compose.yaml): under the normal policy a stack that keeps both CPUs busy at SCHED_FIFO
    starves it, and it would see the scenario's end, and stop the run, late in sim time.
    """
    from common.config import ServiceConfig
    from common.messages import Event, Health, RobotState
    from common.process import rt_scheduling
    from common.runtime.client import LivelinessWatch, control
    from common.runtime.node import Node

    router_port = free_port()
    hmi_port = free_port(socket.SOCK_DGRAM)
    scheme = "tcp" if certs is None else "tls"
    router = f"{scheme}/127.0.0.1:{router_port}"
    env = compose_env(
        {
            "TL_ROUTER": router,
            **({} if certs is None else {"TL_PEER_LISTEN": "tls/127.0.0.1:0"}),
            "TL_ROUTER_LISTEN": router,
            "TL_HMI_PORT": str(hmi_port),
            "TL_HMI_BIND": "127.0.0.1",
            "TL_OUT": str(out),
            "TL_SCENARIO": scenario,
            "TL_MODE": mode,
            "TL_WAIT_FOR_START": "true",
            **(extra_env or {}),
        }
    )
    plan = plan_stack(env, {"pilot"}, sets, config_file, placement, certs)  # SettingsError
    scenario_file = scenario_path(scenario)  # ConfigError: nothing written either
    specs = plan.specs
    out.mkdir(parents=True, exist_ok=True)
    write_run_record(out, plan, mode, command, scenario=scenario, kind="run",
                     engage_at_s=engage_at_s, secure=certs is not None)  # fmt: skip
    keep_scenario(scenario_file, out)
    if header:
        print(header, flush=True)
    scheduling = rt_scheduling(plan.configs["recorder"].timing.rt_priority, "launcher")
    scheduling.__enter__()  # left in the finally below, after the stack has stopped
    stack = Stack(env, out / "logs")
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    t_start = time.monotonic()
    events: list[dict[str, Any]] = []
    reason = "done"
    ok = False
    started = False
    node: Node | None = None
    try:
        router_spec = next(s for s in specs if s.name == "router")
        stack.start(router_spec)
        if not wait_tcp("127.0.0.1", router_port, 15.0):
            raise RuntimeError(f"router did not listen on {router}:\n{stack.log_tail('router')}")
        cfg = ServiceConfig(robot=plan.robot, zenoh=security.operator_zenoh([router], certs))
        node = Node("launcher", cfg)
        watch = LivelinessWatch(node.session, node.keys)
        ev_in = node.fifo_input(node.keys.events, Event, capacity=65536)
        state_in = node.latest_input(node.keys.rec(node.keys.robot_state), RobotState)
        health_in = node.fifo_input(node.keys.health("*"), Health, capacity=4096)
        services = [s for s in specs if s.name != "router"]
        if view_port is not None:
            services.append(live_view_spec(router, plan.robot, view_port))
        for spec in services:
            stack.start(spec)
        wait_for_liveliness(stack, watch, plan.services, start_timeout, stop)
        time.sleep(1.0)  # peer-to-peer links form after liveliness (gossip): let them settle
        # The operator's engage, sent before the clocks start: the reference couples the
        # pilot at its first safe moment (in lockstep that is the same tick every run).
        if engage_at_s is not None:
            at = {"at_tick": round(engage_at_s / cfg.timing.dt)} if engage_at_s > 0 else {}
            reply = control(node.session, node.keys, "reference", "engage", timeout=5.0, **at)
            if not reply.get("ok"):
                raise RuntimeError(f"reference did not take the engage: {reply}")
        for name in CLOCK_SOURCES:
            reply = control(node.session, node.keys, name, "start", timeout=5.0)
            if not reply.get("ok"):
                raise RuntimeError(f"{name} did not start: {reply}")
        node.set_state("active")
        started = True
        t_run = time.monotonic()
        health: dict[str, Any] = {}
        state: RobotState | None = None
        x0: float | None = None
        last_print = 0.0
        done_at: float | None = None
        limit = timeout if timeout > 0 else auto_wall_limit(scenario_file)
        while True:
            if stop.is_set():
                reason = "interrupted"
                break
            dead = stack.dead()
            if dead:
                reason = f"{placement_mod.describe(stack.procs[dead[0]].spec)} exited unexpectedly"
                print(f"\n{reason}:\n{stack.log_tail(dead[0])}", file=sys.stderr)
                # Let the others react (fault events, the sim damping, the haptic force
                # ramping to zero) and the recorder keep it, then stop them.
                end_grace = time.monotonic() + death_grace_s
                while time.monotonic() < end_grace and not stop.is_set():
                    for ev in ev_in.drain():
                        events.append(_event_dict(ev))
                    time.sleep(0.05)
                break
            for ev in ev_in.drain():
                events.append(_event_dict(ev))
                if ev.kind == "scenario" and ev.payload.get("state") == "done":
                    done_at = time.monotonic()
                if ev.kind == "fall" and done_at is None:
                    done_at = time.monotonic()
            for h in health_in.drain():
                health[h.service] = h
            got = state_in.poll()
            if got is not None:
                state = got
                if x0 is None:
                    x0 = float(state.com_pos[0])
            now = time.monotonic()
            if progress and now - last_print > (0.5 if sys.stdout.isatty() else 5.0):
                last_print = now
                _print_progress(state, x0, now - t_run, health, cfg.timing.dt)
            if done_at is not None and now - done_at > 0.3:
                reason = "fell" if any(e["kind"] == "fall" for e in events) else "done"
                ok = reason == "done"
                break
            if now - t_run > limit:
                reason = f"wall-clock limit {limit:.0f} s reached"
                break
            time.sleep(0.02)
    except RuntimeError as exc:
        reason = str(exc)
        print(f"launcher: {reason}", file=sys.stderr)
    finally:
        if progress:
            print()
        cpu = stack.cpu_seconds()
        if node is not None:
            # Keep listening while the services stop: their last events matter.
            codes = stack.stop()
            with contextlib.suppress(Exception):
                for ev in ev_in.drain():
                    events.append(_event_dict(ev))
            node.close()
        else:
            codes = stack.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        scheduling.__exit__(None, None, None)
    wall = time.monotonic() - t_start
    (out / "events.json").write_text(json.dumps(events, indent=1))
    bad_exit = {n: c for n, c in codes.items() if c != 0}
    if bad_exit and ok:
        ok = False
        reason = f"non-zero exit codes: {bad_exit}"
    return RunResult(ok, reason, wall, codes, events, out, cpu, started, stack.stop_times())


def _event_dict(ev: Any) -> dict[str, Any]:
    return {"tick": ev.tick, "t": ev.t, "kind": ev.kind, "source": ev.source, "payload": ev.payload}


def _print_progress(state: Any, x0: float | None, wall: float, health: dict, dt: float) -> None:
    if state is None:
        line = f"  wall {wall:6.1f} s  waiting for the robot"
    else:
        sim_t = state.tick * dt
        dist = float(state.com_pos[0]) - (x0 or 0.0)
        line = (
            f"  sim {sim_t:6.1f} s  x {dist:+6.2f} m  vx {state.com_vel[0]:+5.2f} m/s  "
            f"rtf {sim_t / max(wall, 1e-6):4.2f}"
        )
    print(progress_line(line, health), end="\r" if sys.stdout.isatty() else "\n", flush=True)


def progress_line(line: str, health: dict) -> str:
    """The line and the services' states, cut to the terminal's width (80 columns when
    it is not a terminal), one column spare so that a carriage return never wraps."""
    tty = sys.stdout.isatty()
    width = shutil.get_terminal_size((80, 24)).columns if tty else 80
    states = [f"{name}:{h.state}" for name, h in sorted(health.items())]
    odd = [s for s in states if not s.endswith(":active")]
    tail = "all active" if states and not odd else " ".join(odd)
    text = f"{line}  {tail}"[: width - 1]
    return text.ljust(width - 1) if tty else text  # a tty's line overwrites the last one


@contextlib.contextmanager
def standing_stack(
    out: Path,
    mode: str = "realtime",
    pilot: bool = False,
    sets: Sequence[str] = (),
    start_timeout: float = 90.0,
    placement: str = DEFAULT_PLACEMENT,
) -> Any:
    """What `up` starts (a router on a free port, every service of compose.yaml, no start
    gate), for tests and benchmarks: yields the router endpoint once every liveliness
    token is there; stops the stack in order on exit."""
    from common.config import ZenohConfig
    from common.keys import Keys
    from common.runtime.client import LivelinessWatch
    from common.runtime.session import open_session

    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    env = compose_env({"TL_ROUTER": router, "TL_ROUTER_LISTEN": router, "TL_OUT": str(out),
                       "TL_HMI_PORT": str(free_port(socket.SOCK_DGRAM)), "TL_MODE": mode,
                       "TL_WAIT_FOR_START": "false"})  # fmt: skip
    plan = plan_stack(env, {"pilot"} if pilot else set(), sets, placement=placement)
    stack = Stack(env, out / "logs")
    try:
        stack.start(next(s for s in plan.specs if s.name == "router"))
        if not wait_tcp("127.0.0.1", port, 15.0):
            raise StartError(f"router did not listen on {router}:\n{stack.log_tail('router')}")
        with open_session(ZenohConfig(connect=[router])) as session:
            watch = LivelinessWatch(session, Keys(plan.robot))
            for spec in plan.specs:
                if spec.name != "router":
                    stack.start(spec)
            try:
                wait_for_liveliness(stack, watch, plan.services, start_timeout)
            finally:
                watch.undeclare()
        yield router
    finally:
        stack.stop()
