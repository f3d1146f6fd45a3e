"""`telelocomotion status` (a table of each service's Health), `telelocomotion ctl`, and
`telelocomotion estop` (the pub/sub e-stop every moving service obeys)."""

from __future__ import annotations

import argparse
import json
import time

from common.config import ServiceConfig
from common.keys import Keys


def _session(router: str, certs: str | None = None):
    from common.node import open_session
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
    from common.node import LivelinessWatch, Subscription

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
        print(f"no service answers on {args.router} (namespace {keys.ns})")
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


def ctl_main(args: argparse.Namespace) -> int:
    from common.node import control

    kwargs = {}
    for item in args.args:
        key, _, raw = item.partition("=")
        try:
            kwargs[key] = json.loads(raw)
        except ValueError:
            kwargs[key] = raw
    with _session(args.router, getattr(args, "certs", None)) as session:
        reply = control(session, Keys(args.robot), args.service, args.op, **kwargs)
    print(json.dumps(reply, indent=2, default=str))
    return 0 if reply.get("ok") else 1


def add_estop_arguments(p: argparse.ArgumentParser) -> None:
    _add_router_arguments(p)
    p.add_argument("--robot", default=ServiceConfig().robot)
    p.add_argument("--reason", default="operator")


ESTOP_REPEATS = 5  # the Event goes out this many times, 20 ms apart (it is idempotent)


def estop_main(args: argparse.Namespace) -> int:
    """Publish an active ``estop`` Event on ``tele/{robot}/events``: the gateway ramps the
    haptic force to zero, the sim damps the joints, the controller faults to its safe
    command (docs/architecture.md, "E-stop"). No route or reply to wait for; clear with
    each service's ctl (`clear_estop` on sim and gateway, `reset` on the controller)."""
    from common.messages import Event
    from common.node import declare_publisher

    keys = Keys(args.robot)
    with _session(args.router, getattr(args, "certs", None)) as session:
        pub = declare_publisher(session, keys.events, qos="event")
        time.sleep(0.3)  # the session learns its subscribers' routes (as ctl must)
        for _ in range(ESTOP_REPEATS):
            pub.put(Event(seq=pub.next_seq(), kind="estop", source="operator",
                          payload={"active": True, "reason": args.reason}))  # fmt: skip
            time.sleep(0.02)
        pub.undeclare()
    print(f"e-stop sent on {keys.events} ({ESTOP_REPEATS} times)")
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:  # pragma: no cover
    add_status_arguments(p)
