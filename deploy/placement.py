"""Placements: which services share a process (docs/architecture.md, "Placements").

- ``split``: every service in a process of its own (compose.yaml as it is: one container
  each; the two-host deploy of deploy/hosts/README.md).
- ``sides``: the robot side (sim, controller) in one process on the robot CPUs, the
  HMI side (hmi_gateway, reference) in one on the human CPUs; the pilot (it plays the
  cRIO, another machine in the lab), the recorder and the router stay apart. The messages
  inside a side (RobotState and MotorCommand, HumanState and HapticCommand) go through
  the process's LocalBus instead of Zenoh; Reference and RobotState still cross between
  the sides on Zenoh, as they would between two hosts.
- ``single``: sim, controller, hmi_gateway and reference in one process (``stack``): every
  edge between them on the LocalBus, one interpreter (one GIL) for the four loops; the
  pilot, the recorder and the router apart as in ``sides``.

The graph, the keys and the configs do not change with the placement: the same seed gives
the same MotorCommand stream in lockstep under each (tests/test_placement.py).
"""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence
from dataclasses import replace

from deploy.compose import ServiceSpec

PLACEMENTS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    "split": (),
    "sides": (
        ("robot_side", ("sim", "controller")),
        ("hmi_side", ("hmi_gateway", "reference")),
    ),
    "single": (("stack", ("sim", "controller", "hmi_gateway", "reference")),),
}


class PlacementError(ValueError):
    pass


def check(placement: str) -> None:
    if placement not in PLACEMENTS:
        raise PlacementError(f"placement {placement!r}: allowed values: {', '.join(PLACEMENTS)}")


def place(specs: Sequence[ServiceSpec], placement: str) -> list[ServiceSpec]:
    """The processes to start: each group of ``placement`` whose services are all in
    ``specs`` becomes one ``python -m deploy.group`` process named for the group."""
    check(placement)
    by_name = {s.name: s for s in specs}
    grouped: dict[str, ServiceSpec] = {}
    for group, names in PLACEMENTS[placement]:
        members = [by_name[n] for n in names if n in by_name]
        if len(members) < 2:
            continue
        argv = [sys.executable, "-m", "deploy.group"]
        env: dict[str, str] = {}
        depends: list[str] = []
        for m in members:
            if m.argv[1:2] != ("-m",):
                raise PlacementError(f"{m.name}: command {m.argv!r} is not 'python -m ...'")
            argv += ["--member", shlex.join(m.argv[1:])]
            env.update(m.environment)
            depends += [d for d in m.depends_on if d not in names and d not in depends]
        first = members[0]
        spec = replace(first, name=group, argv=tuple(argv), depends_on=tuple(depends),
                       environment=env)  # fmt: skip
        for m in members:
            grouped[m.name] = spec
    out: list[ServiceSpec] = []
    for s in specs:
        spec = grouped.get(s.name, s)
        if spec not in out:
            out.append(spec)
    return out


def members_of(spec: ServiceSpec) -> tuple[str, ...]:
    """The services a process runs: a group's members, else the process itself."""
    argv = spec.argv
    members = [
        shlex.split(argv[i + 1])[1].removeprefix("services.")
        for i, flag in enumerate(argv[:-1])
        if flag == "--member"
    ]
    return tuple(members) if members else (spec.name,)


def describe(spec: ServiceSpec) -> str:
    """``hmi_side (hmi_gateway, reference)`` for a group, the name for one service."""
    members = members_of(spec)
    return spec.name if members == (spec.name,) else f"{spec.name} ({', '.join(members)})"
