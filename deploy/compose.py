"""Reads deploy/compose.yaml, the one description of the stack, for the local launcher."""

from __future__ import annotations

import re
import shlex
import sys
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import yaml

COMPOSE_FILE = Path(__file__).with_name("compose.yaml")

_VAR = re.compile(r"\$(?:\$|\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?-)([^}]*))?\})")


class ComposeError(ValueError):
    pass


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    argv: tuple[str, ...]
    depends_on: tuple[str, ...] = ()
    profiles: tuple[str, ...] = ()
    environment: Mapping[str, str] = field(default_factory=dict)


def interpolate(text: str, env: Mapping[str, str]) -> str:
    """Compose-style ``${VAR}``, ``${VAR:-default}``, ``${VAR-default}`` and ``$$``."""

    def sub(m: re.Match) -> str:
        if m.group(0) == "$$":
            return "$"
        name, op, default = m.group(1), m.group(2), m.group(3)
        value = env.get(name)
        if op == ":-" and not value:
            return default
        if op == "-" and value is None:
            return default
        if value is None:
            raise ComposeError(f"variable {name} is not set and has no default")
        return value

    return _VAR.sub(sub, text)


def load_compose(
    env: Mapping[str, str],
    profiles: Collection[str] = (),
    path: Path = COMPOSE_FILE,
    python: str = sys.executable,
) -> list[ServiceSpec]:
    """Services active for ``profiles``, in dependency order, commands interpolated."""
    doc = yaml.safe_load(path.read_text())
    services = doc.get("services") if isinstance(doc, dict) else None
    if not isinstance(services, dict):
        raise ComposeError(f"{path}: no services mapping")
    specs: dict[str, ServiceSpec] = {}
    for name, body in services.items():
        svc_profiles = tuple(body.get("profiles", ()))
        if svc_profiles and not set(svc_profiles) & set(profiles):
            continue
        command = body.get("command")
        if not isinstance(command, str):
            raise ComposeError(f"{path}: service {name} has no command string")
        argv = shlex.split(interpolate(command, env))
        if argv and argv[0] == "python":
            argv[0] = python
        environment = {
            str(k): interpolate(str(v), env) for k, v in (body.get("environment") or {}).items()
        }
        depends = body.get("depends_on") or ()
        if isinstance(depends, dict):
            depends = tuple(depends)
        specs[name] = ServiceSpec(name, tuple(argv), tuple(depends), svc_profiles, environment)
    return _ordered(specs)


def _ordered(specs: dict[str, ServiceSpec]) -> list[ServiceSpec]:
    out: list[ServiceSpec] = []
    seen: set[str] = set()

    def visit(name: str, stack: tuple[str, ...]) -> None:
        if name in seen:
            return
        if name in stack:
            raise ComposeError(f"dependency cycle: {' -> '.join((*stack, name))}")
        spec = specs.get(name)
        if spec is None:
            return  # a dependency outside the active profiles
        for dep in spec.depends_on:
            visit(dep, (*stack, name))
        seen.add(name)
        out.append(spec)

    for name in specs:
        visit(name, ())
    return out
