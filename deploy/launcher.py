"""The process launcher: `telelocomotion run | up | down`.

It starts the router and every service of deploy/compose.yaml as its own process,
waits for every liveliness token, starts the lockstep clocks, follows the run,
stops everything in order (also on Ctrl-C), and writes the run folder.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from deploy.compose import ServiceSpec, load_compose

ROOT = Path(__file__).resolve().parents[1]
STACK_FILE = ROOT / "runs" / ".stack.json"
CLOCK_SOURCES = ("sim", "pilot")
# Stop order: the human side and the controllers first, the recorder after them so it
# keeps the last events, the router last.
STOP_WAVES = (
    ("pilot", "hmi_gateway", "reference", "controller", "sim"),
    ("recorder",),
    ("router",),
)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_tcp(host: str, port: int, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with contextlib.suppress(OSError), socket.create_connection((host, port), timeout=0.2):
            return True
        time.sleep(0.05)
    return False


@dataclass
class Proc:
    spec: ServiceSpec
    popen: subprocess.Popen
    log_path: Path
    log: IO[bytes]
    returncode: int | None = None
    expected_exit: bool = False


@dataclass
class Stack:
    """Processes of one stack, each in its own session (Ctrl-C reaches only the launcher)."""

    env: Mapping[str, str]
    log_dir: Path
    procs: dict[str, Proc] = field(default_factory=dict)
    # The services stop (SIGTERM) when this process dies, even by SIGKILL; `up` leaves
    # its stack running on purpose and turns this off.
    bound_to_launcher: bool = True

    def start(self, spec: ServiceSpec) -> Proc:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{spec.name}.log"
        log = log_path.open("wb")
        env = {k: v for k, v in os.environ.items() if not k.startswith("TL_")}
        env.update(spec.environment)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
        env.setdefault("PYTHONUNBUFFERED", "1")
        if self.bound_to_launcher:
            from common.node import PARENT_PID_ENV

            env[PARENT_PID_ENV] = str(os.getpid())
        popen = subprocess.Popen(
            list(spec.argv),
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        proc = Proc(spec, popen, log_path, log)
        self.procs[spec.name] = proc
        return proc

    def dead(self) -> list[str]:
        """Services that exited when nobody asked them to."""
        out = []
        for name, p in self.procs.items():
            if p.returncode is None and p.popen.poll() is not None:
                p.returncode = p.popen.returncode
                if not p.expected_exit:
                    out.append(name)
        return out

    def cpu_seconds(self) -> dict[str, float]:
        """User + system CPU time of each running process so far (Linux /proc)."""
        out = {}
        tick = os.sysconf("SC_CLK_TCK")
        for name, p in self.procs.items():
            try:
                fields = Path(f"/proc/{p.popen.pid}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            out[name] = (int(fields[11]) + int(fields[12])) / tick
        return out

    def stop(self, grace: float = 5.0) -> dict[str, int]:
        """SIGTERM in waves; SIGKILL what is still there after ``grace``. Returns exit codes."""
        names = list(self.procs)
        waves = [[n for n in wave if n in self.procs] for wave in STOP_WAVES]
        waves.append([n for n in names if not any(n in w for w in STOP_WAVES)])
        for wave in waves:
            running = [self.procs[n] for n in wave if self.procs[n].popen.poll() is None]
            for p in running:
                p.expected_exit = True
                with contextlib.suppress(ProcessLookupError):
                    p.popen.send_signal(signal.SIGTERM)
            end = time.monotonic() + grace
            for p in running:
                try:
                    p.popen.wait(max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(p.popen.pid, signal.SIGKILL)
                    p.popen.wait(2.0)
        codes = {}
        for name, p in self.procs.items():
            p.returncode = p.popen.returncode
            codes[name] = p.returncode
            p.log.close()
        return codes

    def log_tail(self, name: str, lines: int = 15) -> str:
        p = self.procs[name]
        p.log.flush()
        text = p.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


# ----------------------------------------------------------------------------------------
# run
# ----------------------------------------------------------------------------------------
def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="velocity-tracking", help="pilot scenario name or file")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--out", help="run folder (default runs/<scenario>)")
    p.add_argument("--video", action="store_true", help="render a video after the run")
    p.add_argument("--timeout", type=float, default=0.0, help="wall-clock limit [s] (0: auto)")
    p.add_argument("--start-timeout", type=float, default=90.0, help="wait for liveliness [s]")
    p.add_argument("--quiet", action="store_true", help="no progress line")


@dataclass
class RunResult:
    ok: bool
    reason: str
    wall_time_s: float
    exit_codes: dict[str, int]
    events: list[dict[str, Any]]
    out: Path
    cpu_s: dict[str, float] = field(default_factory=dict)


def stack_priority(specs: Sequence[ServiceSpec]) -> int:
    """The recorder's ``timing.rt_priority`` in compose.yaml (0 if it sets none)."""
    for spec in specs:
        if spec.name == "recorder":
            for arg in spec.argv:
                if arg.startswith("timing.rt_priority="):
                    return int(arg.split("=", 1)[1])
    return 0


def run_stack(
    scenario: str,
    mode: str,
    out: Path,
    timeout: float = 0.0,
    start_timeout: float = 90.0,
    progress: bool = True,
    extra_env: Mapping[str, str] | None = None,
    death_grace_s: float = 7.0,  # > two lockstep timeouts: the fault chain settles
) -> RunResult:
    """Run one scenario with the whole distributed stack; returns what happened.

    The launcher watches the run at the stack's SCHED_FIFO level (the recorder's in
    compose.yaml): under the normal policy a stack that keeps both CPUs busy at SCHED_FIFO
    starves it, and it would see the scenario's end, and stop the run, late in sim time.
    """
    from common.config import ServiceConfig, ZenohConfig
    from common.messages import Event, Health, RobotState
    from common.node import LivelinessWatch, Node, control, rt_scheduling

    out.mkdir(parents=True, exist_ok=True)
    router_port = free_port()
    hmi_port = free_port(socket.SOCK_DGRAM)
    router = f"tcp/127.0.0.1:{router_port}"
    env = {
        "TL_ROUTER": router,
        "TL_ROUTER_LISTEN": router,
        "TL_HMI_PORT": str(hmi_port),
        "TL_HMI_BIND": "127.0.0.1",
        "TL_OUT": str(out),
        "TL_SCENARIO": scenario,
        "TL_MODE": mode,
        "TL_WAIT_FOR_START": "true",
        **(extra_env or {}),
    }
    specs = load_compose(env, profiles={"pilot"})
    scheduling = rt_scheduling(stack_priority(specs), "launcher")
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
    node: Node | None = None
    try:
        router_spec = next(s for s in specs if s.name == "router")
        stack.start(router_spec)
        if not wait_tcp("127.0.0.1", router_port, 15.0):
            raise RuntimeError(f"router did not listen on {router}:\n{stack.log_tail('router')}")
        cfg = ServiceConfig(zenoh=ZenohConfig(connect=[router]))
        node = Node("launcher", cfg)
        watch = LivelinessWatch(node.session, node.keys)
        ev_in = node.fifo_input(node.keys.events, Event, capacity=65536)
        state_in = node.latest_input(node.keys.rec(node.keys.robot_state), RobotState)
        health_in = node.fifo_input(node.keys.health("*"), Health, capacity=4096)
        services = [s for s in specs if s.name != "router"]
        for spec in services:
            stack.start(spec)
        wanted = {s.name for s in services}
        end = time.monotonic() + start_timeout
        while not wanted <= watch.update():
            dead = stack.dead()
            if dead:
                raise RuntimeError(f"{dead[0]} exited while starting:\n{stack.log_tail(dead[0])}")
            if time.monotonic() > end or stop.is_set():
                missing = sorted(wanted - watch.alive)
                raise RuntimeError(f"no liveliness from {missing} within {start_timeout:.0f} s")
            time.sleep(0.05)
        time.sleep(1.0)  # peer-to-peer links form after liveliness (gossip): let them settle
        # The operator's engage, sent before the clocks start: the reference couples the
        # pilot at its first safe moment (in lockstep that is the same tick every run).
        reply = control(node.session, node.keys, "reference", "engage", timeout=5.0)
        if not reply.get("ok"):
            raise RuntimeError(f"reference did not take the engage: {reply}")
        for name in CLOCK_SOURCES:
            reply = control(node.session, node.keys, name, "start", timeout=5.0)
            if not reply.get("ok"):
                raise RuntimeError(f"{name} did not start: {reply}")
        node.set_state("active")
        t_run = time.monotonic()
        health: dict[str, Any] = {}
        state: RobotState | None = None
        x0: float | None = None
        last_print = 0.0
        done_at: float | None = None
        limit = timeout if timeout > 0 else 3600.0
        while True:
            if stop.is_set():
                reason = "interrupted"
                break
            dead = stack.dead()
            if dead:
                reason = f"{dead[0]} exited unexpectedly"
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
    return RunResult(ok, reason, wall, codes, events, out, cpu)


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
    states = " ".join(f"{name}:{h.state}" for name, h in sorted(health.items()))
    end = "\r" if sys.stdout.isatty() else "\n"
    print(f"{line}  {states}".ljust(120)[:160], end=end, flush=True)


def run_main(args: argparse.Namespace) -> int:
    out = Path(args.out or f"runs/{Path(args.scenario).stem}")
    print(f"telelocomotion run: scenario {args.scenario}, {args.mode}, writing {out}/")
    result = run_stack(
        args.scenario,
        args.mode,
        out,
        timeout=args.timeout,
        start_timeout=args.start_timeout,
        progress=not args.quiet,
    )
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


def up_main(args: argparse.Namespace) -> int:
    if STACK_FILE.exists():
        print(f"a stack is already up ({STACK_FILE}); `telelocomotion down` first", file=sys.stderr)
        return 1
    env = {
        "TL_ROUTER": args.router,
        "TL_ROUTER_LISTEN": args.router,
        "TL_OUT": args.out,
        "TL_SCENARIO": args.scenario,
        "TL_MODE": args.mode,
        "TL_WAIT_FOR_START": "false",
    }
    specs = load_compose(env, profiles={"pilot"} if args.pilot else set())
    stack = Stack(env, Path(args.out) / "logs", bound_to_launcher=False)
    pids = {}
    for spec in specs:
        proc = stack.start(spec)
        pids[spec.name] = proc.popen.pid
        if spec.name == "router":
            host, port = args.router.split("/", 1)[1].rsplit(":", 1)
            wait_tcp(host, int(port), 15.0)
    STACK_FILE.parent.mkdir(parents=True, exist_ok=True)
    STACK_FILE.write_text(json.dumps({"pids": pids, "router": args.router}))
    print(
        f"up: {', '.join(pids)} (logs in {args.out}/logs); `telelocomotion status`, "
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


def add_arguments(p: argparse.ArgumentParser) -> None:  # pragma: no cover - cli fallback
    add_run_arguments(p)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.launcher")
    add_run_arguments(parser)
    return run_main(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
