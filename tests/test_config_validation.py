"""Every config dataclass checks its values in ``__post_init__``: a value outside its
``Literal`` or its range raises ConfigError naming the dotted key and the allowed values,
whether the config comes from the loader or is built in code (common/config.py)."""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Iterator
from typing import Any, Literal, get_args, get_origin

import pytest

from common.config import ConfigError, ServiceConfig, load
from services.controller.config import ControllerConfig
from services.hmi_gateway.config import HmiGatewayConfig
from services.pilot.config import PilotConfig
from services.recorder.config import RecorderConfig
from services.reference.config import ReferenceConfig
from services.sim.config import SimConfig

SERVICE_CONFIGS = (
    ServiceConfig,
    HmiGatewayConfig,
    ReferenceConfig,
    ControllerConfig,
    SimConfig,
    PilotConfig,
    RecorderConfig,
)


# (config, override, the key and the allowed values the message must name)
BAD_VALUES = [
    (ServiceConfig, "timing.dt=0.0", "timing.dt", "> 0"),
    (ServiceConfig, "timing.rt_priority=100", "timing.rt_priority", "0 to 99"),
    (ServiceConfig, "robot_model.max_foot_width=0.1", "robot_model.max_foot_width",
     ">= robot_model.min_foot_width (0.12)"),
    (HmiGatewayConfig, "udp.bind_port=70000", "udp.bind_port", "0 to 65535"),
    (HmiGatewayConfig, "haptic.stale_s=0.0", "haptic.stale_s", "> 0"),
    (HmiGatewayConfig, "haptic.max_force=[120.0]", "haptic.max_force", "2 numbers, each >= 0"),
    (ReferenceConfig, "bilateral.haptic_sign_x=0.5", "bilateral.haptic_sign_x", "-1.0, 1.0"),
    (ReferenceConfig, "dsp_hold.polygon_band=1.5", "dsp_hold.polygon_band", "0 to 1"),
    (ReferenceConfig, "engage.min_dsp_s=-1.0", "engage.min_dsp_s", ">= 0"),
    (ReferenceConfig, "step_timing.t_ssp_max=0.05", "step_timing.t_ssp_max",
     ">= step_timing.t_ssp_min (0.08)"),
    (ControllerConfig, "qp.motor_limit_fraction=1.5", "qp.motor_limit_fraction", "0 to 1"),
    (ControllerConfig, "swing.kp=[60.0, 80.0]", "swing.kp", "5 numbers, each >= 0"),
    (ControllerConfig, "contact.early_touchdown_s=2.0", "contact.early_touchdown_s", "0 to 1"),
    (SimConfig, "sim.stale_command_s=0.0", "sim.stale_command_s", "> 0"),
    (SimConfig, "sim.push.max_duration=-1.0", "sim.push.max_duration", "> 0"),
    (PilotConfig, "udp.resend_s=0.0", "udp.resend_s", "> 0"),
    (PilotConfig, "pilot.start_wait_s=-1.0", "pilot.start_wait_s", ">= 0"),
    (RecorderConfig, "recorder.chunk_kib=0", "recorder.chunk_kib", "> 0"),
    (RecorderConfig, 'recorder.compression="gzip"', "recorder.compression",
     "'zstd', 'lz4', 'none'"),
]  # fmt: skip


@pytest.mark.parametrize(("cls", "override", "key", "allowed"), BAD_VALUES)
def test_a_bad_value_names_the_key_and_the_allowed_values(
    cls: type, override: str, key: str, allowed: str
) -> None:
    with pytest.raises(ConfigError) as exc:
        load(cls, overrides=[override], env={})
    message = str(exc.value)
    assert message.startswith(key) and f"allowed values: {allowed}" in message, message


def test_every_service_config_has_a_bad_value_case() -> None:
    assert {cls for cls, *_ in BAD_VALUES} == set(SERVICE_CONFIGS)


def _tables(cfg: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """Every table of a config (itself first) with its dotted prefix."""
    yield prefix, cfg
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            yield from _tables(value, f"{prefix}{f.name}.")


def _every_table() -> Iterator[tuple[str, Any]]:
    seen = set()
    for cls in SERVICE_CONFIGS:
        for prefix, table in _tables(cls()):
            if (prefix, type(table)) not in seen:
                seen.add((prefix, type(table)))
                yield prefix, table


def test_every_literal_field_is_checked_by_its_table_under_its_dotted_key() -> None:
    checked = 0
    for prefix, table in _every_table():
        for name, hint in typing.get_type_hints(type(table)).items():
            if get_origin(hint) is not Literal:
                continue
            with pytest.raises(ConfigError) as exc:
                dataclasses.replace(table, **{name: "no-such-value"})
            allowed = ", ".join(repr(a) for a in get_args(hint))
            assert str(exc.value) == (
                f"{prefix}{name} = 'no-such-value': allowed values: {allowed}"
            )
            checked += 1
    assert checked >= 15  # every mode and model choice of the six services


def _out_of_any_range(hint: Any, default: Any) -> Any:
    """A value of the field's type that no bound admits (None: the field is not a number)."""
    if get_origin(hint) in (types.UnionType, typing.Union):  # an optional: its type
        hint = next(a for a in get_args(hint) if a is not type(None))
    if hint is float:
        return math.nan
    if hint is int:
        return -(10**9)
    origin = get_origin(hint)
    if origin in (list, tuple) and get_args(hint)[0] is float:
        return origin([math.nan] * max(len(default or ()), 1))
    return None


def test_every_range_check_names_its_own_dotted_key() -> None:
    """A number out of any range (NaN, a large negative int) is refused, if at all, under the
    field's own dotted key: the prefix each table writes in its __post_init__ is its path."""
    refused = 0
    for prefix, table in _every_table():
        hints = typing.get_type_hints(type(table))
        for f in dataclasses.fields(table):
            bad = _out_of_any_range(hints[f.name], getattr(table, f.name))
            if bad is None:
                continue
            try:
                dataclasses.replace(table, **{f.name: bad})
            except ConfigError as exc:
                assert str(exc).startswith(f"{prefix}{f.name} = "), str(exc)
                assert "allowed values: " in str(exc)
                refused += 1
    assert refused >= 150  # most numbers of the configs have a range
