"""`telelocomotion status` (a table of each service's Health), `telelocomotion ctl`, and
`telelocomotion estop` (the pub/sub e-stop every moving service obeys)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from common.config import ServiceConfig
from common.keys import Keys


def _session(router: str, certs: str | None = None):
    from common.runtime.session import open_session
    from deploy.security import operator_zenoh

    return open_session(operator_zenoh([router], certs))


def _add_router_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--router", default="tcp/127.0.0.1:7447")
    p.add_argument(
        "--certs",
        metavar="DIR",
        help="a secure stack's certificates: connect as `operator` (--router tls/HOST:PORT)",
    )


def add_status_arguments(p: argparse.ArgumentParser) -> None:
    _add_router_arguments(p)
    p.add_argument("--robot", default=ServiceConfig().robot)
    p.add_argument("--wait", type=float, default=1.5, help="seconds to listen for Health")


def status_main(args: argparse.Namespace) -> int:
    from common.messages import Health
    from common.runtime.client import LivelinessWatch, Subscription

    keys = Keys(args.robot)
    with _session(args.router, getattr(args, "certs", None)) as session:
        sub = Subscription(session, keys.health("*"), Health)
        watch = LivelinessWatch(session, keys)
        time.sleep(args.wait)
        latest: dict[str, Health] = {}
        for h in sub.drain():
            latest[h.service] = h
        alive = watch.update()
        sub.undeclare()
        watch.undeclare()
    names = sorted(set(latest) | alive)
    if not names:
        print(f"telelocomotion status: no service answers on {args.router} (namespace "
              f"{keys.ns}); is a stack up? `telelocomotion up`", file=sys.stderr)  # fmt: skip
        return 1
    print(
        f"{'service':<12} {'alive':<6} {'state':<10} {'rate Hz':>8} {'p50 us':>8} "
        f"{'p99 us':>8}  counters"
    )
    for name in names:
        h = latest.get(name)
        if h is None:
            print(f"{name:<12} {'yes' if name in alive else 'no':<6} (no health yet)")
            continue
        counters = ", ".join(f"{k}={v}" for k, v in sorted(h.counters.items()) if v)
        print(
            f"{name:<12} {'yes' if name in alive else 'no':<6} {h.state:<10} "
            f"{h.loop_rate_hz:>8.1f} {h.tick_p50_us:>8.1f} {h.tick_p99_us:>8.1f}  {counters}"
        )
    ref = latest.get("reference")
    if ref is not None and "engagement" in ref.counters:
        from services.reference.engagement import STATES

        code = int(ref.counters["engagement"])
        state = STATES[code] if 0 <= code < len(STATES) else f"unknown ({code})"
        print(f"engagement: {state} (`telelocomotion ctl reference engage` / `disengage`)")
    return 0


def add_ctl_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("service")
    p.add_argument("op", help="e.g. status, estop, clear_estop, reset, push, pause, resume")
    p.add_argument("args", nargs="*", metavar="KEY=JSON", help="e.g. force=[0,20,0] duration=0.1")
    _add_router_arguments(p)
    p.add_argument("--robot", default=ServiceConfig().robot)
    p.add_argument("--timeout", type=float, default=CTL_TIMEOUT_S,
                   help="seconds to wait for the route and the reply")  # fmt: skip


CTL_TIMEOUT_S = 3.0  # a fresh session: route (gossip) + reply, with room for a loaded host


def ctl_request(router: str, robot: str, service: str, op: str, timeout: float = CTL_TIMEOUT_S,
                certs: str | None = None, **kwargs: object) -> dict:  # fmt: skip
    """One `telelocomotion ctl` call: a fresh session (as ``operator`` with ``certs``), the
    route waited for, the reply."""
    from common.runtime.client import control

    with _session(router, certs) as session:
        return control(session, Keys(robot), service, op, timeout=timeout, **kwargs)


def ctl_main(args: argparse.Namespace) -> int:
    kwargs = {}
    for item in args.args:
        key, _, raw = item.partition("=")
        try:
            kwargs[key] = json.loads(raw)
        except ValueError:
            kwargs[key] = raw
    reply = ctl_request(
        args.router, args.robot, args.service, args.op, args.timeout,
        certs=getattr(args, "certs", None), **kwargs,
    )  # fmt: skip
    if not reply.get("ok"):
        print(f"telelocomotion ctl: {args.service} {args.op}: {reply.get('error')}",
              file=sys.stderr)  # fmt: skip
        return 1
    print(json.dumps(reply, indent=2, default=str))
    return 0


def add_estop_arguments(p: argparse.ArgumentParser) -> None:
    _add_router_arguments(p)
    p.add_argument("--robot", default=ServiceConfig().robot)
    p.add_argument("--reason", default="operator")


# The e-stop goes out this many times, ESTOP_SPACING_S apart (it is idempotent): the first
# put reaches the subscribers whose routes the fresh session knows, the repeats the ones
# learnt in the next ~100 ms (a standing stack's recorder took 4 of 5 at 20 ms apart).
ESTOP_REPEATS = 5
ESTOP_SPACING_S = 0.05
ESTOP_ROUTE_S = 1.0  # how long to wait for a subscriber's route before sending anyway


def estop_main(args: argparse.Namespace) -> int:
    """Publish an active ``estop`` Event on ``tele/{robot}/estop``, the key every service
    obeys: the gateway ramps the haptic force to zero, the reference asks for none, the
    controller faults to its safe damping, the sim damps the joints and keeps simulating,
    the pilot (a person) goes on (docs/architecture.md, "E-stop"). No reply to wait for;
    clear with each service's `ctl SERVICE clear_estop` (`reset` on the controller)."""
    from common.messages import Event
    from common.runtime.client import declare_publisher

    keys = Keys(args.robot)
    with _session(args.router, getattr(args, "certs", None)) as session:
        pub = declare_publisher(session, keys.estop, qos="estop")
        alive = pub.wait_matched(ESTOP_ROUTE_S)  # a fresh session learns the routes first
        for _ in range(ESTOP_REPEATS):
            pub.put(Event(kind="estop", source="operator",
                          payload={"active": True, "reason": args.reason}))  # fmt: skip
            time.sleep(ESTOP_SPACING_S)
        pub.undeclare()
    where = "" if alive else " (no subscriber was seen: is a stack up?)"
    print(f"e-stop sent on {keys.estop} ({ESTOP_REPEATS} times){where}")
    return 0 if alive else 1


def add_health_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("service", help="a service (its token tele/{robot}/alive/NAME) or router")
    p.add_argument("--router", default="tcp/127.0.0.1:7447")
    p.add_argument("--robot", default=ServiceConfig().robot)
    p.add_argument("--timeout", type=float, default=2.0)


def health_main(args: argparse.Namespace) -> int:
    """Exit 0 if the service's liveliness token is alive (a container HEALTHCHECK)."""
    from common.runtime.client import alive_services

    keys = Keys(args.robot)
    end = time.monotonic() + args.timeout
    if args.service == "router":  # no token of its own: a session to it opens, or raises
        with _session(args.router):
            print(f"router: alive ({args.router})")
        return 0
    with _session(args.router) as session:
        # a fresh session may ask before its router link carries the tokens: ask again
        while not (alive := args.service in alive_services(session, keys, 0.5, args.service)):
            if time.monotonic() >= end:
                break
            time.sleep(0.05)
    print(f"{args.service}: {'alive' if alive else 'not alive'} ({keys.alive(args.service)})")
    return 0 if alive else 1


def add_arguments(p: argparse.ArgumentParser) -> None:  # pragma: no cover
    add_status_arguments(p)


def main(argv: list[str] | None = None) -> int:
    """``python -m deploy.status --health SERVICE``: the check without the CLI's imports."""
    parser = argparse.ArgumentParser(prog="python -m deploy.status")
    parser.add_argument("--health", metavar="SERVICE", required=True)
    parser.add_argument("--router", default="tcp/127.0.0.1:7447")
    parser.add_argument("--robot", default=ServiceConfig().robot)
    parser.add_argument("--timeout", type=float, default=2.0)
    args = parser.parse_args(argv)
    args.service = args.health
    try:
        return health_main(args)
    except Exception as exc:  # a HEALTHCHECK reads the exit code; one line for the log
        print(f"{args.service}: not alive ({type(exc).__name__}: {str(exc).splitlines()[0]})")
        return 1


if __name__ == "__main__":
    sys.exit(main())
