"""A Zenoh router in a Python process (no zenohd on PyPI): `python -m deploy.router`."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--listen",
        action="append",
        help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN}; "
        "use tcp/0.0.0.0:7447 across hosts)",
    )
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="scheduling of every thread, as the services' timing.rt_priority: 0 = the "
        "normal policy, 1..99 = SCHED_FIFO (give it the stack's level, or the stack's "
        "SCHED_FIFO services can starve it); default: as the parent's",
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="telelocomotion router", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """Listen until SIGTERM or SIGINT; exit 0 then (1: cannot listen, 2: config error)."""
    from common.config import ConfigError, ServiceConfig, load
    from common.process import (
        arm_exit_watchdog,
        close_bounded,
        leave,
        set_rt_priority,
        stop_with_parent,
    )
    from common.runtime.session import open_router

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    stop_with_parent()
    listen = args.listen or [DEFAULT_LISTEN]
    if args.rt_priority is not None:  # before the session: Zenoh's threads inherit it
        try:
            applied = set_rt_priority(args.rt_priority, "router")
        except ValueError as exc:
            print(f"router: config error: --rt-priority: {exc}", file=sys.stderr)
            return 2
        if args.rt_priority and not applied:
            print("router: timing.rt_priority not applied (no CAP_SYS_NICE or RLIMIT_RTPRIO)",
                  file=sys.stderr, flush=True)  # fmt: skip
    try:
        # The transport settings must match the peers': TELE_ZENOH__LOWLATENCY as theirs;
        # TELE_ZENOH__CONFIG_FILE, __CERTS, __IDENTITY: the secure profile (docs/security.md).
        zc = load(ServiceConfig).zenoh
    except ConfigError as exc:
        print(f"router: config error: {exc}", file=sys.stderr)
        return 2
    try:
        session = open_router(listen, base=zc)
    except ConfigError as exc:
        print(f"router: config error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        print(f"router: cannot listen on {listen}: {exc}", file=sys.stderr)
        return 1
    print(f"router: listening on {', '.join(listen)}", flush=True)
    try:
        while not stop.wait(0.1):
            pass
    finally:
        arm_exit_watchdog()
        close_bounded(session, "router")
    leave(0)


if __name__ == "__main__":
    sys.exit(main())
