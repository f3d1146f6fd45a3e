"""Per-service settings of `telelocomotion run | up`: ``--set SERVICE.KEY=VALUE``, ``--config``.

A setting names its service: ``--set hmi_gateway.codec.name=tello-hmi`` becomes the
argument ``--set codec.name=tello-hmi`` appended to the hmi_gateway's command line from
deploy/compose.yaml, and reaches no other service. ``--config FILE.toml`` holds one table
per service (``[hmi_gateway.codec] name = "tello-hmi"``), flattened the same way; the
``--set`` options come after the file, so they win.

``all.KEY=VALUE`` (and an ``[all]`` table) reaches every service of the stack, and only
takes the tables every service has (those of common.config.ServiceConfig: ``timing``,
``record``, ``gait``, ``human``, ``robot_model``, ``seed``, ...). The router is no
service: it takes only ``--listen`` (and TELE_ZENOH__LOWLATENCY from the environment).

Before anything starts, the launcher builds every service's config with the one loader
(common.config.load, through common.runtime.service.load_service_config) from the exact command
line and environment that service will get: an unknown service, an unknown key or a bad
value fails there, in one line naming the key and what is allowed.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from deploy.compose import ServiceSpec

ALL = "all"
# The config dataclass of each service (what `python -m services.<name>` loads).
SERVICE_CONFIGS: dict[str, tuple[str, str]] = {
    "hmi_gateway": ("services.hmi_gateway.config", "HmiGatewayConfig"),
    "reference": ("services.reference.config", "ReferenceConfig"),
    "controller": ("services.controller.config", "ControllerConfig"),
    "sim": ("services.sim.config", "SimConfig"),
    "pilot": ("services.pilot.config", "PilotConfig"),
    "recorder": ("services.recorder.config", "RecorderConfig"),
}
# Keys that the launcher's own wiring decides: a --set of them would be silently
# overridden by the command-line flags of compose.yaml (or would cut a service off).
RESERVED: dict[str, str] = {
    "timing.mode": "use --mode",
    "zenoh.connect": "the launcher connects every service to its router (TL_ROUTER)",
    "zenoh.listen": "set TL_PEER_LISTEN",
    "zenoh.lowlatency": "set TELE_ZENOH__LOWLATENCY in the environment (the router must agree)",
    "zenoh.certs": "use --secure --certs DIR",
    "zenoh.identity": "with --secure each process's certificate is named as the process",
}


class SettingsError(ValueError):
    """A setting that cannot be used; one line, naming the setting and what is allowed."""


def config_class(service: str) -> type:
    module_name, cls_name = SERVICE_CONFIGS[service]
    return getattr(importlib.import_module(module_name), cls_name)


def _shared_keys() -> list[str]:
    from common.config import ServiceConfig

    return sorted(f.name for f in dataclasses.fields(ServiceConfig))


def parse_set(item: str, source: str | None = None) -> tuple[str, str]:
    """``SERVICE.KEY=VALUE`` -> (SERVICE, ``KEY=VALUE``); the value is left as written."""
    source = source or f"--set {item}"
    if "=" not in item:
        raise SettingsError(
            f"{source}: expected SERVICE.KEY=VALUE (e.g. pilot.body.lateral_gain=0.9)"
        )
    dotted, value = item.split("=", 1)
    service, _, key = dotted.strip().partition(".")
    allowed = ", ".join([ALL, *sorted(SERVICE_CONFIGS)])
    if service not in SERVICE_CONFIGS and service != ALL:
        raise SettingsError(f"{source}: unknown service {service!r}; allowed: {allowed}")
    if not key:
        raise SettingsError(f"{source}: no key after {service!r} (SERVICE.KEY=VALUE)")
    for reserved, why in RESERVED.items():
        if key == reserved or key.startswith(reserved + "."):
            raise SettingsError(f"{source}: {reserved} is set by the launcher; {why}")
    if service == ALL and key.split(".", 1)[0] not in _shared_keys():
        raise SettingsError(
            f"{source}: {key.split('.', 1)[0]!r} is not a table every service has; "
            f"allowed after 'all.': {', '.join(_shared_keys())}"
        )
    return service, f"{key}={value}"


def read_settings_file(path: str | Path) -> list[tuple[str, str]]:
    """A TOML file of one table per service, as (SERVICE, ``KEY=VALUE``) in file order."""
    from common.toml_writer import flatten_overrides

    path = Path(path)
    try:
        with path.open("rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise SettingsError(f"--config {path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SettingsError(f"--config {path}: not valid TOML ({exc})") from None
    out = []
    for service, table in doc.items():
        if not isinstance(table, Mapping):
            allowed = ", ".join([ALL, *sorted(SERVICE_CONFIGS)])
            raise SettingsError(
                f"--config {path}: top-level key {service!r} must be a service table "
                f"([{service}] ...); allowed tables: {allowed}"
            )
        for override in flatten_overrides(table):
            out.append(parse_set(f"{service}.{override}", f"--config {path}: {service}.{override}"))
    return out


def collect(
    sets: Iterable[str] = (), config_file: str | Path | None = None
) -> list[tuple[str, str]]:
    """The settings of the command line: the file's first, then each --set, in order."""
    out = read_settings_file(config_file) if config_file else []
    out += [parse_set(item) for item in sets]
    return out


def per_service(
    settings: Sequence[tuple[str, str]], services: Iterable[str]
) -> dict[str, list[str]]:
    """Each service's overrides (``all.*`` expanded in place); a service outside the stack
    fails, naming the services that are in it."""
    names = [s for s in services if s in SERVICE_CONFIGS]
    out: dict[str, list[str]] = {name: [] for name in names}
    for service, override in settings:
        if service == ALL:
            for name in names:
                out[name].append(override)
        elif service not in out:
            hint = " (add --pilot)" if service == "pilot" else ""
            raise SettingsError(
                f"--set {service}.{override}: {service} is not in this stack{hint}; "
                f"services here: {', '.join(names)}"
            )
        else:
            out[service].append(override)
    return {k: v for k, v in out.items() if v}


def apply(
    specs: Sequence[ServiceSpec], overrides: Mapping[str, Sequence[str]]
) -> list[ServiceSpec]:
    """The specs with each service's overrides appended as its own ``--set`` arguments."""
    out = []
    for spec in specs:
        extra: list[str] = []
        for override in overrides.get(spec.name, ()):
            extra += ["--set", override]
        out.append(replace(spec, argv=(*spec.argv, *extra)) if extra else spec)
    return out


def service_env(spec: ServiceSpec, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment the launcher gives a service (its own, without the TL_* variables)."""
    base = os.environ if base is None else base
    env = {k: v for k, v in base.items() if not k.startswith("TL_")}
    env.update(spec.environment)
    return env


def resolve(spec: ServiceSpec, env: Mapping[str, str] | None = None) -> Any:
    """The config ``spec``'s process will build: its arguments and environment, one loader."""
    from common.runtime.service import load_service_config, service_argparser

    if spec.name not in SERVICE_CONFIGS:
        raise SettingsError(f"{spec.name} is not a service with a config")
    parser = service_argparser(spec.name)
    try:
        args = parser.parse_args(list(_service_args(spec)))
    except SystemExit:
        raise SettingsError(f"{spec.name}: bad command line in compose.yaml: {spec.argv}") from None
    try:
        return load_service_config(config_class(spec.name), args, env=service_env(spec, env))
    except ValueError as exc:  # ConfigError, or a config's own check in __post_init__
        raise SettingsError(f"{spec.name}: {exc}") from None


def resolve_all(
    specs: Sequence[ServiceSpec], env: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """Every service's resolved config, by name; the first bad one raises SettingsError."""
    configs = {s.name: resolve(s, env) for s in specs if s.name in SERVICE_CONFIGS}
    robots = {cfg.robot for cfg in configs.values()}
    if len(robots) > 1:
        raise SettingsError(
            f"services disagree on the robot namespace ({sorted(robots)}); use --set all.robot=ID"
        )
    codecs = {n: configs[n].codec for n in ("hmi_gateway", "pilot") if n in configs}
    if len(codecs) == 2 and _wire(codecs["hmi_gateway"]) != _wire(codecs["pilot"]):
        g, p = codecs["hmi_gateway"], codecs["pilot"]
        raise SettingsError(
            f"the pilot would speak codec {p.name}/{p.checksum} to a gateway that expects "
            f"{g.name}/{g.checksum}; set both ends alike: --set hmi_gateway.codec.name=NAME "
            "--set pilot.codec.name=NAME (.checksum too), or TL_CODEC / TL_CHECKSUM"
        )
    if "hmi_gateway" in configs and "pilot" in configs:
        _check_link(configs["hmi_gateway"].udp, configs["pilot"].udp)
    return configs


def _check_link(gateway: Any, pilot: Any) -> None:
    """The pilot must reach the gateway's port from an address the gateway accepts."""
    if gateway.bind_port and pilot.gateway_port != gateway.bind_port:
        raise SettingsError(
            f"the pilot would send to UDP port {pilot.gateway_port} but the gateway binds "
            f"{gateway.bind_port}; set both (hmi_gateway.udp.bind_port, pilot.udp.gateway_port) "
            "or TL_HMI_PORT"
        )
    hosts, pairs = set(), set()
    for item in gateway.allow:  # as services/hmi_gateway/validate.py reads it
        host, sep, port = item.rpartition(":")
        if sep and port.isdigit():
            pairs.add((host, int(port)))
        else:
            hosts.add(item)
    source = (pilot.bind_host, pilot.bind_port)
    if pilot.bind_host not in ("0.0.0.0", "") and not (pilot.bind_host in hosts or source in pairs):
        raise SettingsError(
            f"the gateway accepts packets from {gateway.allow} only, but the pilot sends from "
            f"{pilot.bind_host}; set hmi_gateway.udp.allow and pilot.udp.bind_host alike, "
            "or TL_CRIO_ADDR"
        )


def _wire(codec: Any) -> tuple[str, str]:
    """What both ends must agree on (the checksum variant only matters for tello-hmi)."""
    return codec.name, codec.checksum if codec.name == "tello-hmi" else ""


def _service_args(spec: ServiceSpec) -> tuple[str, ...]:
    """The arguments after ``python -m services.<name>``."""
    argv = spec.argv
    if len(argv) >= 3 and argv[1] == "-m":
        return argv[3:]
    return argv[1:]
