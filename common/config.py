"""The one config loader: dataclass defaults <- TOML file <- environment <- command line.

Every service describes its configuration as a dataclass (nested dataclasses for
tables). ``load`` fills it from, in order of increasing precedence:

1. the dataclass defaults,
2. a TOML file (``--config FILE``),
3. environment variables ``TELE_<TABLE>__<KEY>=value`` (``__`` separates levels),
4. command-line overrides ``--set table.key=value``.

Values from the environment and the command line are parsed as TOML values
(``1.5``, ``true``, ``"text"``, ``["a", "b"]``), falling back to a bare string.
An unknown key, a wrong type or a value outside a ``Literal`` raises ``ConfigError``
naming the key, where it came from, and what is allowed.

Each config dataclass checks its own values in ``__post_init__`` (``check_table``,
``check``), so a config built in code is checked too: a ``Literal`` field outside its
values, or a number outside its range, raises ``ConfigError`` naming the dotted key and
the allowed values.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin

T = TypeVar("T")

ENV_PREFIX = "TELE_"


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names key, source and allowed."""


# ----------------------------------------------------------------------------------------
# The checks of a config dataclass's __post_init__
# ----------------------------------------------------------------------------------------
POSITIVE = "> 0"  # a bound of check_table; the others are (low, high), None: unbounded
Bound = str | tuple[float | None, float | None]


def check(key: str, value: Any, ok: bool, allowed: str) -> None:
    """ConfigError naming the dotted ``key``, its value and the ``allowed`` values unless ``ok``."""
    if not ok:
        raise ConfigError(f"{key} = {value!r}: allowed values: {allowed}")


def check_table(
    table: Any, prefix: str, sizes: Mapping[str, int] | None = None, **bounds: Bound
) -> None:
    """The checks of config dataclass ``table`` at dotted ``prefix`` (``"timing."``): every
    ``Literal`` field holds one of its values; every field named in ``bounds`` is within
    its bound, ``POSITIVE`` or an inclusive (low, high), each element of a list field, and
    None (an optional left unset) passes; a list field named in ``sizes`` has that many."""
    for name, choices in _literal_fields(type(table)):
        value = getattr(table, name)
        check(prefix + name, value, value in choices, _one_of(choices))
    sizes = sizes or {}
    for name in dict.fromkeys([*sizes, *bounds]):
        value = getattr(table, name)
        bound = bounds.get(name)
        items = value if isinstance(value, list | tuple) else [value]
        ok = all(v is None or bound is None or _within(v, bound) for v in items)
        allowed = "" if bound is None else _bound_text(bound)
        if name in sizes:
            ok = ok and isinstance(value, list | tuple) and len(value) == sizes[name]
            allowed = f"{sizes[name]} numbers" + (f", each {allowed}" if allowed else "")
        check(prefix + name, value, ok, allowed)


def check_order(table: Any, prefix: str, low: str, high: str) -> None:
    """Field ``high`` of config dataclass ``table`` at least its field ``low`` (both set)."""
    lo, hi = getattr(table, low), getattr(table, high)
    if lo is not None and hi is not None:
        check(prefix + high, hi, hi >= lo, f">= {prefix}{low} ({lo:g})")


@functools.cache
def _literal_fields(cls: type) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    hints = typing.get_type_hints(cls)
    return tuple(
        (f.name, get_args(hints[f.name]))
        for f in dataclasses.fields(cls)
        if get_origin(hints[f.name]) is Literal
    )


def _within(value: Any, bound: Bound) -> bool:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    if bound == POSITIVE:
        return value > 0
    lo, hi = bound
    return (lo is None or value >= lo) and (hi is None or value <= hi)


def _bound_text(bound: Bound) -> str:
    if isinstance(bound, str):
        return bound
    lo, hi = bound
    if hi is None:
        return f">= {lo:g}"
    return f"<= {hi:g}" if lo is None else f"{lo:g} to {hi:g}"


def _one_of(choices: Sequence[Any]) -> str:
    return ", ".join(repr(c) for c in choices)


ZENOH_RUNTIME_ONE_THREAD = (
    "(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), "
    "acc: (handover: app), net: (handover: app))"
)


# ----------------------------------------------------------------------------------------
# Shared tables
# ----------------------------------------------------------------------------------------
@dataclass
class ZenohConfig:
    """How a process joins the Zenoh network (DESIGN section 3)."""

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    multicast_scouting: bool = False
    gossip: bool = True
    # The lowlatency transport writes from the publishing thread: +10 % full-stack RTF here,
    # but lockstep runs lost messages while the peer links came up, so it is off by default.
    # Every peer and the router must agree on it (docs/architecture.md, "lowlatency").
    lowlatency: bool = False
    connect_timeout_s: float = 5.0
    # Zenoh's tokio runtimes without lowlatency (RON, the ZENOH_RUNTIME syntax; "" = zenoh's
    # defaults): one worker thread for every pool, as cross-thread wake-ups at 1 kHz cost
    # more than the work. Ignored with lowlatency, which hung with it (zenoh 1.10.2).
    runtime: str = ZENOH_RUNTIME_ONE_THREAD
    # A Zenoh JSON5 config file read first (deploy/zenoh/*.json5); the settings above are
    # written over it. "" = zenoh's defaults, as before. docs/security.md
    config_file: str = ""
    # TLS with mutual authentication: a folder made by `telelocomotion certs` (ca.pem and
    # <identity>.pem/.key) and the identity (the certificate's common name, that the ACL
    # of deploy/zenoh/secure.json5 knows). "" = no certificate.
    certs: str = ""
    identity: str = ""

    def __post_init__(self) -> None:
        check_table(self, "zenoh.", connect_timeout_s=POSITIVE)


@dataclass
class TimingConfig:
    """Time and modes (DESIGN section 5)."""

    mode: Literal["lockstep", "realtime"] = "lockstep"
    dt: float = 0.001
    lockstep_timeout_s: float = 2.0  # a missing input past this is a fault
    stale_s: float = 0.05  # realtime: an input older than this is stale
    health_hz: float = 10.0
    # Clock sources (sim, pilot) hold their first tick until a `start` control request,
    # so that every peer link exists before tick 0 (the launcher sends it).
    wait_for_start: bool = False
    # CPUs this process runs on (empty: wherever the OS puts it). On 2 cores the launcher
    # gives the robot side (sim, controller) one and the human side the other: wake-ups
    # between processes on one CPU cost no inter-processor interrupt, and each side's
    # ticks stay in its own core's cache (docs/architecture.md, "CPU placement").
    cpus: list[int] = field(default_factory=list)
    # PM QoS for the whole machine while this process runs: 0 keeps idle CPUs polling
    # instead of halting (what cyclictest and tuned's latency profiles do), so a wake-up
    # from the other side's CPU finds it running. -1 leaves the machine's setting alone.
    # Needs write access to /dev/cpu_dma_latency (root); without it, a log line and no change.
    cpu_dma_latency_us: int = 0
    # Scheduling policy of every thread of the process: 0 = the kernel's normal policy;
    # 1..99 = SCHED_FIFO at that priority. With one priority for the whole stack, no thread
    # of it preempts another when a message wakes it: each finishes its burst first, on warm
    # caches (docs/architecture.md, "Scheduling"). Needs CAP_SYS_NICE (root) or an
    # RLIMIT_RTPRIO that allows it; without, a log line and the normal policy.
    rt_priority: int = 0

    def __post_init__(self) -> None:
        check_table(
            self, "timing.", dt=POSITIVE, lockstep_timeout_s=POSITIVE, stale_s=POSITIVE,
            health_hz=POSITIVE, cpus=(0, None), cpu_dma_latency_us=(-1, None),
            rt_priority=(0, 99),
        )  # fmt: skip


@dataclass
class RobotConstants:
    """Tello (DESIGN section 7)."""

    mass: float = 15.8
    lip_height: float = 0.58
    thigh: float = 0.2286
    shank: float = 0.26
    max_step: float = 0.5
    foot_width: float = 0.252  # distance between the hip roll axes (2 x 0.126)
    # the lateral distance between the feet the robot steps within: the reference plans
    # its footholds inside it and the controller clamps to it (one owner: a planner that
    # asks for less than the controller gives plans an orbit the robot never walks)
    min_foot_width: float = 0.12
    max_foot_width: float = 0.40
    friction: float = 1.0

    def __post_init__(self) -> None:
        check_table(
            self, "robot_model.", mass=POSITIVE, lip_height=POSITIVE, thigh=POSITIVE,
            shank=POSITIVE, max_step=POSITIVE, foot_width=POSITIVE, min_foot_width=POSITIVE,
            friction=POSITIVE,
        )  # fmt: skip
        check_order(self, "robot_model.", "min_foot_width", "max_foot_width")

    def foot_width_limits(self, lo: float | None, hi: float | None) -> tuple[float, float]:
        """(min, max) lateral foot distance: a service's own override, else the robot's."""
        return (
            self.min_foot_width if lo is None else lo,
            self.max_foot_width if hi is None else hi,
        )


@dataclass
class HumanConstants:
    """The pilot and the HMI (DESIGN section 7)."""

    mass: float = 76.0
    lip_height: float = 1.05
    swing_on_z: float = 0.007  # foot z above which the foot is in swing
    contact_z: float = 0.004  # foot z below which the foot is in contact
    joystick_base_separation: float = 1.525
    foot_width: float = 0.175

    def __post_init__(self) -> None:
        check_table(
            self, "human.", mass=POSITIVE, lip_height=POSITIVE, contact_z=(0.0, None),
            joystick_base_separation=POSITIVE, foot_width=POSITIVE,
        )  # fmt: skip
        # a foot between the two heights keeps its phase: the hysteresis needs contact <= swing
        check_order(self, "human.", "contact_z", "swing_on_z")


@dataclass
class GaitConstants:
    t_ssp: float = 0.25
    t_dsp: float = 0.075
    z_cl: float = 0.06

    def __post_init__(self) -> None:
        check_table(self, "gait.", t_ssp=POSITIVE, t_dsp=(0.0, None), z_cl=POSITIVE)


@dataclass
class RecordConfig:
    """Recording copies of the 1 kHz streams (see docs/architecture.md, recording)."""

    # Every publisher of a 1 kHz stream also puts one message in `every` (by tick) on
    # tele/{robot}/rec/<key>, which is what the recorder and the launcher subscribe to.
    # 1 records everything; 0 turns the copies off. 10 (100 Hz) keeps ~30 samples per step
    # for the figures; 5 cost the full stack ~5 % of its real-time factor in deliveries.
    every: int = 10

    def __post_init__(self) -> None:
        check_table(self, "record.", every=(0, None))


@dataclass
class ServiceConfig:
    """Fields every service has. Service configs subclass this and add their own tables."""

    robot: str = "tello"
    seed: int = 0
    g: float = 9.81
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    robot_model: RobotConstants = field(default_factory=RobotConstants)
    human: HumanConstants = field(default_factory=HumanConstants)
    gait: GaitConstants = field(default_factory=GaitConstants)
    record: RecordConfig = field(default_factory=RecordConfig)

    def __post_init__(self) -> None:
        check_table(self, "", g=POSITIVE)

    @property
    def omega_robot(self) -> float:
        return math.sqrt(self.g / self.robot_model.lip_height)

    @property
    def omega_human(self) -> float:
        return math.sqrt(self.g / self.human.lip_height)


# ----------------------------------------------------------------------------------------
# Loader
# ----------------------------------------------------------------------------------------
def load(
    cls: type[T],
    file: str | Path | None = None,
    overrides: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
    env_prefix: str = ENV_PREFIX,
) -> T:
    """Build ``cls`` from defaults, then ``file``, then ``env``, then ``overrides``."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    data: dict[str, Any] = {}
    if file is not None:
        path = Path(file)
        try:
            with path.open("rb") as fh:
                from_file = tomllib.load(fh)
        except FileNotFoundError:
            raise ConfigError(f"config file {path} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {path}: not valid TOML ({exc})") from None
        _merge(data, from_file, cls, f"file {path}", ())
    env = os.environ if env is None else env
    for name, raw in sorted(env.items()):
        if not name.startswith(env_prefix) or name == env_prefix:
            continue
        dotted = name[len(env_prefix) :].lower().split("__")
        _set_dotted(data, dotted, _parse_value(raw), cls, f"environment variable {name}")
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected KEY=VALUE (e.g. timing.mode=realtime)")
        key, raw = item.split("=", 1)
        _set_dotted(data, key.strip().split("."), _parse_value(raw), cls, f"override {item!r}")
    cfg = _build(cls, data, ())
    sources: dict[str, str] = {}
    _collect_sources(data, (), sources)
    object.__setattr__(cfg, _SOURCES_ATTR, sources)
    return cfg


_SOURCES_ATTR = "_config_sources"


def config_sources(cfg: Any) -> dict[str, str]:
    """The dotted keys that ``load`` took from a file, the environment or an override, each
    with where it came from (keys left at their defaults are absent). A config made another
    way (a constructor, ``dataclasses.replace``) has none."""
    return dict(getattr(cfg, _SOURCES_ATTR, {}))


def _collect_sources(data: Mapping, prefix: tuple[str, ...], out: dict[str, str]) -> None:
    for key, value in data.items():
        if isinstance(value, dict):
            _collect_sources(value, (*prefix, key), out)
        else:
            out[_dotted(prefix, key)] = value[1]


def _parse_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def _fields(cls: type) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _merge(dst: dict, src: Mapping, cls: type, source: str, prefix: tuple[str, ...]) -> None:
    fields = _fields(cls)
    hints = _hints(cls)
    for key, value in src.items():
        if key not in fields:
            _unknown(key, prefix, fields, source)
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, Mapping):
                raise ConfigError(
                    f"{_dotted(prefix, key)} ({source}): expected a table of "
                    f"{sorted(_fields(hint))}, got {value!r}"
                )
            _merge(dst.setdefault(key, {}), value, hint, source, (*prefix, key))
        else:
            dst[key] = (value, source)


def _set_dotted(dst: dict, path: list[str], value: Any, cls: type, source: str) -> None:
    *tables, leaf = path
    cursor = dst
    current: type = cls
    prefix: tuple[str, ...] = ()
    for name in tables:
        fields = _fields(current)
        hint = _hints(current).get(name)
        if name not in fields or not dataclasses.is_dataclass(hint):
            _unknown(name, prefix, fields, source)
        cursor = cursor.setdefault(name, {})
        current = hint
        prefix = (*prefix, name)
    _merge(cursor, {leaf: value}, current, source, prefix)


def _unknown(key: str, prefix: tuple[str, ...], fields: Mapping, source: str) -> typing.NoReturn:
    raise ConfigError(
        f"unknown config key {_dotted(prefix, key)!r} ({source}); allowed keys here: "
        f"{', '.join(sorted(fields))}"
    )


def _dotted(prefix: tuple[str, ...], key: str) -> str:
    return ".".join((*prefix, key))


def _build(cls: type[T], data: Mapping, prefix: tuple[str, ...]) -> T:
    hints = _hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init or f.name not in data:
            continue
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            kwargs[f.name] = _build(hint, data[f.name], (*prefix, f.name))
        else:
            value, source = data[f.name]
            kwargs[f.name] = _coerce(value, hint, _dotted(prefix, f.name), source)
    return cls(**kwargs)


def _coerce(value: Any, hint: Any, key: str, source: str) -> Any:
    origin = get_origin(hint)
    args = get_args(hint)
    if origin is Literal:
        if value not in args:
            raise ConfigError(
                f"{key} ({source}): {value!r} is not allowed; allowed values: {_one_of(args)}"
            )
        return value
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key, source)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{key} ({source}): {value!r} matches none of {hint}")
    if origin in (list, tuple):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key} ({source}): expected a list, got {value!r}")
        item_hint = args[0] if args else Any
        items = [_coerce(v, item_hint, f"{key}[{i}]", source) for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if hint is Any:
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key} ({source}): expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key} ({source}): expected a finite number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} ({source}): expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} ({source}): expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} ({source}): expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key} ({source}): unsupported config type {hint}")


def to_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain data (for reports and `--print-config`)."""
    return dataclasses.asdict(cfg)
