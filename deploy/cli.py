"""The `telelocomotion` command."""

from __future__ import annotations

import argparse
import importlib
import runpy
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, version

from deploy import router

SERVICES = ("hmi_gateway", "reference", "controller", "sim", "pilot", "recorder")

# Subcommands defined in other modules: name -> (module, help). Each module has
# `add_arguments(parser)` and `main(args) -> int`.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "run": ("deploy.launcher", "run a whole scenario: router, every service, report"),
    "up": ("deploy.launcher", "start the stack in the background (no scenario end)"),
    "down": ("deploy.launcher", "stop a stack started with `up`"),
    "status": ("deploy.status", "a table of each service's Health"),
    "ctl": ("deploy.status", "send a control request to a service"),
    "estop": ("deploy.status", "e-stop every service (tele/{robot}/estop)"),
    "health": ("deploy.status", "exit 0 if a service's liveliness token is alive"),
    "report": ("deploy.report", "(re)write the report of a run folder"),
    "video": ("deploy.video", "render a video of a recorded run"),
    "matrix": ("deploy.matrix", "seeded pilots x scenarios, one-process lockstep runs, a table"),
    "group": ("deploy.group", "run several services in one process (a placement)"),
    "certs": ("deploy.certs", "make a lab CA and a certificate per identity (--secure)"),
}


def _version() -> str:
    try:
        return version("telelocomotion")
    except PackageNotFoundError:
        return "0.1.0 (not installed)"


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="telelocomotion",
        description="Whole-body dynamic telelocomotion stack (H-LIP HWR, SRBM QP, MuJoCo Tello).",
    )
    parser.add_argument("--version", action="version", version=f"telelocomotion {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p_router = sub.add_parser("router", help="run a Zenoh router (discovery only)")
    router.add_arguments(p_router)
    p_service = sub.add_parser("service", help="run one service: service NAME [ARGS]")
    p_service.add_argument("name", choices=SERVICES)
    p_service.add_argument("rest", nargs=argparse.REMAINDER, help="the service's own arguments")
    handlers: dict[str, Callable[[argparse.Namespace], int]] = {}
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # not built yet
        p = sub.add_parser(name, help=help_text)
        getattr(module, f"add_{name}_arguments", module.add_arguments)(p)
        handlers[name] = getattr(module, f"{name}_main", getattr(module, "main", None))
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command == "router":
        return router.run(args)
    if args.command == "service":
        sys.argv = [f"services.{args.name}", *args.rest]
        try:
            runpy.run_module(f"services.{args.name}", run_name="__main__", alter_sys=True)
        except SystemExit as exc:
            return int(exc.code or 0)
        return 0
    try:
        return handlers[args.command](args)
    except USER_ERRORS as exc:
        # what a user can fix (a name, a path, a stack that is not up): one line, no trace
        print(f"telelocomotion {args.command}: {_one_line(exc)}", file=sys.stderr)
        return 2


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if type(exc).__name__ == "ZError":  # zenoh's message ends with its source location
        text = text.split(" at /", 1)[0]
        if "Unable to connect" in text:
            text += " (is a stack up? `telelocomotion up`, or pass its router endpoint)"
    return text


def _user_errors() -> tuple[type[BaseException], ...]:
    import zenoh

    from common.config import ConfigError

    return (ConfigError, FileNotFoundError, NotADirectoryError, zenoh.ZError)


USER_ERRORS = _user_errors()


if __name__ == "__main__":
    sys.exit(main())
