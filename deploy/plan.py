"""What a launch will run: compose.yaml with the settings applied, every service's config
resolved by the one loader, the services placed in processes (`run`, `up`, tests)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from deploy import placement as placement_mod
from deploy import security
from deploy import settings as settings_mod
from deploy.compose import ServiceSpec, load_compose
from deploy.settings import SettingsError

DEFAULT_PLACEMENT = "sides"  # docs/architecture.md, "Placements"


def compose_env(launcher: Mapping[str, str], base: Mapping[str, str] | None = None) -> dict:
    """The variables compose.yaml is interpolated with: the caller's TL_* environment (as
    `docker compose` would see it), then the launcher's own (ports, paths, mode) on top."""
    base = os.environ if base is None else base
    return {**{k: v for k, v in base.items() if k.startswith("TL_")}, **launcher}


@dataclass
class Plan:
    """What a launch will run: the services' commands and the configs they will build."""

    specs: list[ServiceSpec]  # the processes to start (deploy/placement.py)
    configs: dict[str, Any]  # service -> the config it builds
    settings: list[tuple[str, str]]
    placement: str = "split"

    @property
    def services(self) -> set[str]:
        """Every service of the stack (each shows a liveliness token), whatever process."""
        return set(self.configs)

    @property
    def robot(self) -> str:
        return next(iter(self.configs.values())).robot if self.configs else "tello"


def plan_stack(
    env: Mapping[str, str],
    profiles: set[str],
    sets: Sequence[str] = (),
    config_file: str | Path | None = None,
    placement: str = "split",
    certs: Path | None = None,
) -> Plan:
    """compose.yaml with the settings applied, every service's config resolved by the one
    loader from the arguments and environment it will get, the services placed in
    processes. SettingsError before anything has started when a setting cannot be used.
    ``certs``: the secure profile, each process with its certificate (deploy/security.py)."""
    try:
        placement_mod.check(placement)
    except placement_mod.PlacementError as exc:
        raise SettingsError(str(exc)) from exc
    settings = settings_mod.collect(sets, config_file)
    specs = load_compose(env, profiles=profiles)
    overrides = settings_mod.per_service(settings, [s.name for s in specs])
    specs = settings_mod.apply(specs, overrides)
    if certs is not None:
        specs = security.with_identities(specs, certs)
    configs = settings_mod.resolve_all(specs)
    placed = placement_mod.place(specs, placement)
    if certs is not None:
        placed = security.with_identities(placed, certs)  # a group is its own identity
    return Plan(placed, configs, settings, placement)
