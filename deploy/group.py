"""Several services in one process: ``python -m deploy.group --member ARGS --member ARGS``.

Each ``ARGS`` is what follows ``python`` in that service's own command, as one string:
``-m services.sim --mode realtime --connect tcp/127.0.0.1:7447 --set timing.cpus=[0]``.
The members share one Zenoh session and talk through the process's LocalBus
(common/local_bus.py); each keeps its own token, queryable and config. The placements that
use this (``telelocomotion run --placement sides``) are in deploy/placement.py.
"""

from __future__ import annotations

import argparse
import importlib
import shlex
import sys
from collections.abc import Sequence

from common.process import Member, run_process


class GroupError(ValueError):
    """A member that is not a service command."""


def member_of(args: str) -> Member:
    """The Member a ``-m services.NAME ...`` command string names."""
    argv = shlex.split(args)
    if len(argv) < 2 or argv[0] != "-m" or not argv[1].startswith("services."):
        raise GroupError(f"member {args!r}: expected '-m services.NAME [ARGS...]'")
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m deploy.group", description=__doc__)
    parser.add_argument("--member", action="append", required=True, metavar="ARGS")
    args = parser.parse_args(argv)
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
    sys.exit(main())
