"""The launcher's verbs: `telelocomotion run | up | down`, their arguments and what they
print (deploy/run.py runs the stack, deploy/plan.py plans it).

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
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from deploy import placement as placement_mod
from deploy import security
from deploy.certs import CertsError, make_certs
from deploy.plan import DEFAULT_PLACEMENT, compose_env, plan_stack
from deploy.run import run_stack
from deploy.run_folder import (
    RUNS,
    RunFromError,
    from_run,
    git_commit,
    new_run_folder,
    point_latest,
    write_run_record,
)
from deploy.settings import SettingsError
from deploy.stack import STOP_WAVES, Stack, StartError, wait_for_liveliness, wait_tcp

STACK_FILE = RUNS / ".stack.json"
DEFAULT_SCENARIO = "velocity-tracking"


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
        + _slowest_stop(result.stop_s)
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


def _slowest_stop(stop_s: dict[str, float]) -> str:
    if not stop_s:
        return ""
    name = max(stop_s, key=stop_s.__getitem__)
    return f"; slowest stop {name} {stop_s[name]:.2f} s"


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
