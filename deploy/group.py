"""Several services in one process: ``telelocomotion group --member ARGS --member ARGS``
(or ``python -m deploy.group``).

Each ``ARGS`` is one string: the service's name and its own arguments, as after
``telelocomotion service`` (``sim --mode realtime --set timing.cpus=[0]``), or what follows
``python`` in its command (``-m services.sim --mode realtime ...``, as the launcher writes).
The members share one Zenoh session and talk through the process's LocalBus
(common/local_bus.py); each keeps its own token, queryable and config. The placements that
use this (``telelocomotion run --placement sides``) are in deploy/placement.py.
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys

from common.process import Member, run_process


class GroupError(ValueError):
    """A member that is not a service command."""


def member_of(args: str) -> Member:
    """The Member a ``NAME ARGS...`` or ``-m services.NAME ARGS...`` string names."""
    argv = shlex.split(args)
    if argv and argv[0] != "-m":
        argv = ["-m", f"services.{argv[0]}", *argv[1:]]
    if len(argv) < 2 or not argv[1].startswith("services."):
        raise GroupError(f"member {args!r}: expected 'NAME [ARGS...]' of a service")
    module = argv[1]
    try:
        entry = importlib.import_module(f"{module}.__main__")
    except ImportError as exc:
        raise GroupError(f"member {args!r}: no service {module!r} ({exc})") from exc
    rest = argv[2:]
    translate = getattr(entry, "translate_argv", None)
    if translate is not None:
        rest = translate(rest)
    return Member(entry.NODE, entry.CONFIG, rest)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--member",
        action="append",
        required=True,
        metavar="'NAME ARGS'",
        help="a service and its arguments, e.g. 'sim --mode realtime' (repeat per service)",
    )


def main(args: argparse.Namespace) -> int:
    try:
        members = [member_of(m) for m in args.member]
    except GroupError as exc:
        print(f"group: {exc}", file=sys.stderr)
        return 2
    names = [m.service for m in members]
    if len(set(names)) != len(names):
        print(f"group: a service twice in one process: {names}", file=sys.stderr)
        return 2
    return run_process(members)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m deploy.group", description=__doc__)
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
