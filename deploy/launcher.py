"""The process launcher: `telelocomotion run | up | down`.

It starts the router and every service of deploy/compose.yaml as its own process,
waits for every liveliness token, starts the lockstep clocks, follows the run,
stops everything in order (also on Ctrl-C), and writes the run folder.

Per-service settings (``--set SERVICE.KEY=VALUE``, ``--config FILE.toml``; see
deploy/settings.py) are validated with the one config loader before anything starts,
and every run folder records what each service ran with: ``config/<service>.toml`` and
``run.json`` (git commit, seeds, command line, mode).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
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
from deploy import settings as settings_mod
from deploy.certs import CertsError, make_certs
from deploy.compose import ServiceSpec, load_compose
from deploy.run_folder import (
    RUNS,
    RunFromError,
    auto_wall_limit,
    from_run,
    git_commit,
    keep_scenario,
    new_run_folder,
    point_latest,
    scenario_path,
    write_run_record,
)
from deploy.settings import SettingsError
from deploy.stack import (
    STOP_WAVES,
    Stack,
    StartError,
    free_port,
    wait_for_liveliness,
    wait_tcp,
)

STACK_FILE = RUNS / ".stack.json"
CLOCK_SOURCES = ("sim", "pilot")
DEFAULT_PLACEMENT = "sides"  # docs/architecture.md, "Placements"
DEFAULT_SCENARIO = "velocity-tracking"


# ----------------------------------------------------------------------------------------
# Settings and the run record
# ----------------------------------------------------------------------------------------
def compose_env(launcher: Mapping[str, str], base: Mapping[str, str] | None = None) -> dict:
    """The variables compose.yaml is interpolated with: the caller's TL_* environment (as
    `docker compose` would see it), then the launcher's own (ports, paths, mode) on top."""
    base = os.environ if base is None else base
    return {**{k: v for k, v in base.items() if k.startswith("TL_")}, **launcher}


@dataclass
class Plan:
    """What a launch will run: the services' commands and the configs they will build."""

    specs: list[ServiceSpec]  # the processes to start (deploy/placement.py)
    configs: dict[str, Any]  # service -> the config it builds
    settings: list[tuple[str, str]]
    placement: str = "split"

    @property
    def services(self) -> set[str]:
        """Every service of the stack (each shows a liveliness token), whatever process."""
        return set(self.configs)

    @property
    def robot(self) -> str:
        return next(iter(self.configs.values())).robot if self.configs else "tello"


def plan_stack(
    env: Mapping[str, str],
    profiles: set[str],
    sets: Sequence[str] = (),
    config_file: str | Path | None = None,
    placement: str = "split",
    certs: Path | None = None,
) -> Plan:
    """compose.yaml with the settings applied, every service's config resolved by the one
    loader from the arguments and environment it will get, the services placed in
    processes. SettingsError before anything has started when a setting cannot be used.
    ``certs``: the secure profile, each process with its certificate (deploy/security.py)."""
    try:
        placement_mod.check(placement)
    except placement_mod.PlacementError as exc:
        raise SettingsError(str(exc)) from exc
    settings = settings_mod.collect(sets, config_file)
    specs = load_compose(env, profiles=profiles)
    overrides = settings_mod.per_service(settings, [s.name for s in specs])
    specs = settings_mod.apply(specs, overrides)
    if certs is not None:
        specs = security.with_identities(specs, certs)
    configs = settings_mod.resolve_all(specs)
    placed = placement_mod.place(specs, placement)
    if certs is not None:
        placed = security.with_identities(placed, certs)  # a group is its own identity
    return Plan(placed, configs, settings, placement)


def add_set_argument(p: argparse.ArgumentParser, help_text: str) -> None:
    """``--set SERVICE.KEY=VALUE`` (repeatable) into ``args.sets``."""
    p.add_argument(
        "--set", dest="sets", action="append", default=[], metavar="SERVICE.KEY=VALUE",
        help=help_text,
    )  # fmt: skip


def add_settings_arguments(p: argparse.ArgumentParser) -> None:
    add_set_argument(
        p,
        "a setting of one service (repeatable), e.g. hmi_gateway.codec.name=tello-hmi; "
        "all.KEY=VALUE for a table every service has (timing, record, ...)",
    )
    p.add_argument(
        "--config",
        dest="config_file",
        metavar="FILE.toml",
        help="settings file: one table per service, e.g. [hmi_gateway.codec] name = 'tello-hmi'",
    )
    p.add_argument(
        "--placement",
        default=None,  # None: DEFAULT_PLACEMENT, or what `run --from` recorded
        choices=sorted(placement_mod.PLACEMENTS),
        help="which services share a process (deploy/placement.py): split = one each, "
        f"sides = the robot side and the HMI side each in one (default {DEFAULT_PLACEMENT})",
    )


# ----------------------------------------------------------------------------------------
# run
# ----------------------------------------------------------------------------------------
def add_run_arguments(p: argparse.ArgumentParser) -> None:
    # None: the default, or (with --from) what the earlier run used; a flag given wins
    p.add_argument("--scenario", default=None, help="pilot scenario name or file")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default=None)
    p.add_argument(
        "--out", help="run folder (default: a new runs/<scenario>-<time>/, runs/latest links it)"
    )
    p.add_argument("--video", action="store_true", help="render a video after the run")
    p.add_argument(
        "--view", nargs="?", const=8765, type=int, default=None, metavar="PORT",
        help="serve the run live to Foxglove on ws://127.0.0.1:PORT (default 8765; "
        "deploy/live_view.py, its own process)",
    )  # fmt: skip
    p.add_argument("--timeout", type=float, default=0.0, help="wall-clock limit [s] (0: auto)")
    p.add_argument("--start-timeout", type=float, default=90.0, help="wait for liveliness [s]")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument(
        "--engage-at",
        type=float,
        default=0.0,
        metavar="S",
        help="the operator's engage at this sim time [s] (0: before the clocks start)",
    )
    p.add_argument(
        "--no-engage", action="store_true", help="never engage: the robot stands (operator's ctl)"
    )
    p.add_argument(
        "--from",
        dest="from_run",
        metavar="FOLDER",
        help="run again what the run folder FOLDER ran (its scenario file, mode, placement, "
        "engage time and settings; --scenario, --mode, --placement given override them, --set "
        "adds to them)",
    )
    add_secure_arguments(p)
    add_settings_arguments(p)


def add_secure_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--secure",
        action="store_true",
        help="TLS with mutual authentication and the access-control list (docs/security.md); "
        "certificates made in the run folder unless --certs",
    )
    p.add_argument(
        "--certs", metavar="DIR", help="with --secure: the certificates (`telelocomotion certs`)"
    )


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
    return RunResult(ok, reason, wall, codes, events, out, cpu, started)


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


def _run_certs(args: argparse.Namespace, out: Path) -> Path | None:
    """The certificates of a secure run: ``--certs DIR``, else new ones in the run folder."""
    if args.certs and not args.secure:
        raise CertsError("--certs needs --secure")
    if args.secure and getattr(args, "view", None) is not None:
        # the live view has no identity of its own in the access-control list yet
        raise CertsError("--view does not run with --secure yet (docs/security.md)")
    if not args.secure:
        return None
    if args.certs:
        certs = Path(args.certs).expanduser().resolve()
        if not (certs / "ca.pem").is_file():
            raise FileNotFoundError(f"--certs {certs}: no ca.pem (`telelocomotion certs`)")
        return certs
    return make_certs(out / "certs")


def run_main(args: argparse.Namespace) -> int:
    if args.from_run:
        try:
            again = from_run(Path(args.from_run))
        except RunFromError as exc:
            print(f"telelocomotion run --from: {exc}", file=sys.stderr)
            return 2
        commit = git_commit()
        if again["git_commit"] and commit and again["git_commit"] != commit:
            print(f"telelocomotion run --from: recorded at commit {again['git_commit'][:12]}, "
                  f"this is {commit[:12]}: defaults may differ", file=sys.stderr)  # fmt: skip
        args.scenario = args.scenario or again["scenario"]
        args.mode = args.mode or again["mode"]
        args.placement = args.placement or again["placement"]
        args.sets = [*again["sets"], *args.sets]
        args.no_engage = again["engage_at_s"] is None
        args.engage_at = again["engage_at_s"] or 0.0
        args.secure = args.secure or again["secure"]  # with new certificates, unless --certs
    args.scenario = args.scenario or DEFAULT_SCENARIO
    args.mode = args.mode or "lockstep"
    args.placement = args.placement or DEFAULT_PLACEMENT
    # --out is the caller's path (resolved against the caller's working directory: the
    # services run in the repository); without it each run gets a folder of its own
    out = Path(args.out).expanduser().resolve() if args.out else new_run_folder(args.scenario)
    try:
        certs = _run_certs(args, out)
    except (CertsError, FileNotFoundError) as exc:
        print(f"telelocomotion run: {exc}", file=sys.stderr)
        return 2
    try:
        result = run_stack(
            args.scenario,
            args.mode,
            out,
            timeout=args.timeout,
            start_timeout=args.start_timeout,
            progress=not args.quiet,
            sets=args.sets,
            config_file=args.config_file,
            header=f"telelocomotion run: scenario {args.scenario}, {args.mode}, writing {out}/",
            engage_at_s=None if args.no_engage else args.engage_at,
            placement=args.placement,
            certs=certs,
            view_port=args.view,
        )
    except SettingsError as exc:
        print(f"telelocomotion run: {exc}", file=sys.stderr)
        return 2
    if not result.started:  # nothing ran: no report (a report of nothing reads as a run)
        print(f"telelocomotion run: did not start ({result.reason.splitlines()[0]}); "
              f"logs in {out}/logs", file=sys.stderr)  # fmt: skip
        return 1
    print(
        f"run ended: {result.reason} (wall {result.wall_time_s:.1f} s); exit codes "
        + ", ".join(f"{k}={v}" for k, v in result.exit_codes.items())
    )
    from deploy.report import write_report

    metrics = write_report(
        out,
        scenario=args.scenario,
        mode=args.mode,
        wall_time_s=result.wall_time_s,
        exit_codes=result.exit_codes,
        reason=result.reason,
        cpu_s=result.cpu_s,
    )
    print(f"report: {out / 'report.md'}")
    if not args.out:
        point_latest(out)
    for key in ("distance_x_m", "final_x_m", "fell", "rtf", "sim_time_s"):
        if key in metrics:
            print(f"  {key}: {metrics[key]}")
    if args.video:
        from deploy.video import render_run

        render_run(out)
    if result.reason == "interrupted":  # Ctrl-C / SIGTERM: a clean stop is a success
        return 0 if all(c == 0 for c in result.exit_codes.values()) else 1
    return 0 if result.ok else 1


# ----------------------------------------------------------------------------------------
# up / down
# ----------------------------------------------------------------------------------------
def add_up_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="realtime")
    p.add_argument("--pilot", action="store_true", help="include the virtual pilot")
    p.add_argument("--scenario", default="step-in-place")
    p.add_argument("--out", default="runs/up")
    p.add_argument("--router", default="tcp/127.0.0.1:7447")
    p.add_argument(
        "--start-timeout",
        type=float,
        default=90.0,
        help="each service must show its liveliness token within this [s], or `up` fails",
    )
    add_secure_arguments(p)
    add_settings_arguments(p)


def up_main(args: argparse.Namespace) -> int:
    """Start the stack and leave it running; fail loudly (non-zero, the dead service's log
    tail, nothing left running) unless every service's liveliness token appears."""
    if STACK_FILE.exists():
        print(f"a stack is already up ({STACK_FILE}); `telelocomotion down` first", file=sys.stderr)
        return 1
    out = Path(args.out).expanduser().resolve()  # the caller's, not the services' cwd
    args.placement = args.placement or DEFAULT_PLACEMENT
    try:
        certs = _run_certs(args, out)
    except (CertsError, FileNotFoundError) as exc:
        print(f"telelocomotion up: {exc}", file=sys.stderr)
        return 2
    if certs is not None and args.router.startswith("tcp/"):
        args.router = "tls/" + args.router.removeprefix("tcp/")
    env = compose_env(
        {
            "TL_ROUTER": args.router,
            "TL_ROUTER_LISTEN": args.router,
            **({} if certs is None else {"TL_PEER_LISTEN": "tls/127.0.0.1:0"}),
            "TL_OUT": str(out),
            "TL_SCENARIO": args.scenario,
            "TL_MODE": args.mode,
            "TL_WAIT_FOR_START": "false",
        }
    )
    try:
        plan = plan_stack(
            env, {"pilot"} if args.pilot else set(), args.sets, args.config_file, args.placement,
            certs,
        )  # fmt: skip
    except SettingsError as exc:
        print(f"telelocomotion up: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    write_run_record(out, plan, args.mode, scenario=args.scenario, kind="up", pilot=args.pilot,
                     secure=certs is not None)  # fmt: skip
    stack = Stack(env, out / "logs", bound_to_launcher=False)
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    session = watch = None
    try:
        router_spec = next(s for s in plan.specs if s.name == "router")
        stack.start(router_spec)
        host, port = args.router.split("/", 1)[1].rsplit(":", 1)
        host = "127.0.0.1" if host in ("0.0.0.0", "[::]", "::") else host
        if not wait_tcp(host, int(port), 15.0):
            dead = stack.dead()
            raise StartError(
                f"router {'exited' if dead else 'did not listen'} on {args.router}; the end of "
                f"{stack.procs['router'].log_path}:\n{stack.log_tail('router')}"
            )
        from common.keys import Keys
        from common.runtime.client import LivelinessWatch
        from common.runtime.session import open_session

        scheme = args.router.split("/", 1)[0]
        session = open_session(security.operator_zenoh([f"{scheme}/{host}:{port}"], certs))
        watch = LivelinessWatch(session, Keys(plan.robot))
        services = [s for s in plan.specs if s.name != "router"]
        for spec in services:
            stack.start(spec)
        wanted = plan.services
        wait_for_liveliness(stack, watch, wanted, args.start_timeout, stop)
        # A service that fails right after declaring its token: give it a moment to show.
        settle = time.monotonic() + 1.0
        while time.monotonic() < settle:
            wait_for_liveliness(stack, watch, wanted, args.start_timeout, stop)
            time.sleep(0.1)
    except (StartError, OSError, ValueError) as exc:
        print(f"telelocomotion up: {exc}", file=sys.stderr)
        codes = stack.stop()
        print(
            "up: stopped what had started ("
            + ", ".join(f"{k}={v}" for k, v in codes.items())
            + f"); logs in {out}/logs",
            file=sys.stderr,
        )
        return 1
    finally:
        if watch is not None:
            with contextlib.suppress(Exception):
                watch.undeclare()
        if session is not None:
            with contextlib.suppress(Exception):
                session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    pids = {name: p.popen.pid for name, p in stack.procs.items()}
    STACK_FILE.parent.mkdir(parents=True, exist_ok=True)
    STACK_FILE.write_text(json.dumps({"pids": pids, "router": args.router}))
    status = "" if certs is None else f" --router {args.router} --certs {certs}"
    print(
        f"up: {', '.join(pids)} are alive (logs in {out}/logs); `telelocomotion status{status}`, "
        "`telelocomotion down`"
    )
    return 0


def add_down_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--grace", type=float, default=5.0)


def down_main(args: argparse.Namespace) -> int:
    if not STACK_FILE.exists():
        print("no stack is up", file=sys.stderr)
        return 1
    pids: dict[str, int] = json.loads(STACK_FILE.read_text())["pids"]
    order = [n for wave in STOP_WAVES for n in wave if n in pids]
    order += [n for n in pids if n not in order]
    for name in order:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pids[name], signal.SIGTERM)
        end = time.monotonic() + args.grace
        while time.monotonic() < end and _alive(pids[name]):
            time.sleep(0.05)
        if _alive(pids[name]):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pids[name], signal.SIGKILL)
    STACK_FILE.unlink()
    print(f"down: stopped {', '.join(order)}")
    return 0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with contextlib.suppress(ChildProcessError):
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            return False
    return True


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


def add_arguments(p: argparse.ArgumentParser) -> None:  # pragma: no cover - cli fallback
    add_run_arguments(p)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.launcher")
    add_run_arguments(parser)
    return run_main(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
