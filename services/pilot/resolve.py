"""Who the virtual pilot is and how it steps: the scenario and the config, merged and checked.

The pilot's body (HumanParams) and gait (GaitSpec) each come, per parameter, from (highest
first):

1. the pilot's config, when it sets the key (file, environment or ``--set``):
   ``human.mass``, ``human.lip_height``, ``human.foot_width``, ``body.*``, and
   ``pilot.gait.*`` (None fields leave the scenario's [gait]);
2. the scenario file: its ``[body]`` table (the same names without the table) and ``[gait]``;
3. the defaults (HumanConstants / BodyConfig, GaitSpec).

``RANGES`` are the values the model is meant for (docs/pilot.md); a value outside raises
ConfigError naming the key, where it came from and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from common.config import ConfigError, config_sources
from services.pilot.config import PilotConfig
from services.pilot.human import HumanParams
from services.pilot.scenario import GaitSpec, Scenario

HUMAN_KEYS = ("mass", "lip_height", "foot_width")  # from the shared `human` table

# key -> (low, high, unit): the range each parameter of the pilot may take
RANGES: dict[str, tuple[float, float, str]] = {
    "human.lip_height": (0.95, 1.15, "m"),
    "human.mass": (60.0, 95.0, "kg"),
    "human.foot_width": (0.12, 0.25, "m"),
    "pilot.gait.t_ssp": (0.22, 0.35, "s"),
    "pilot.gait.t_dsp": (0.05, 0.15, "s"),
    "pilot.gait.swing_height": (0.04, 0.09, "m"),
    "pilot.gait.t_ssp_jitter": (0.0, 0.05, "s"),
    "pilot.gait.t_dsp_jitter": (0.0, 0.05, "s"),
    "pilot.gait.long_dsp_prob": (0.0, 1.0, ""),
    "pilot.gait.long_dsp_s": (0.05, 3.0, "s"),
    "body.lateral_gain": (0.75, 1.25, ""),  # the LQR foot placement is stable in it
    "body.sagittal_stiffness": (1500.0, 10000.0, "N/m"),
    "body.ankle_gain": (0.0, 1.5, ""),
    "body.ankle_range": (0.0, 0.05, "m"),
    "body.placement_noise": (0.0, 0.02, "m"),
    "body.z_noise": (0.0, 0.002, "m"),  # swing z noise: well under the 7 mm swing threshold
    "body.stance_z_noise": (0.0, 0.001, "m"),
    "body.com_noise": (0.0, 0.002, "m"),
    "body.lean_drift": (0.0, 0.02, "m"),
    "body.lean_drift_tau": (0.05, 10.0, "s"),
    "body.max_lean_rate": (0.05, 2.0, "m/s"),
    "body.body_tau_s": (0.005, 0.5, "s"),
    "body.max_lean": (0.05, 0.6, "m"),
    "body.start_dsp_s": (0.1, 3.0, "s"),
}


def body_key(name: str) -> str:
    """The config key of a HumanParams field."""
    return f"human.{name}" if name in HUMAN_KEYS else f"body.{name}"


def check_range(key: str, value: Any, source: str) -> None:
    """ConfigError unless ``value`` (a number or a [low, high] pair) is within RANGES[key]."""
    if key not in RANGES:
        return
    lo, hi, unit = RANGES[key]
    allowed = f"{lo:g}-{hi:g}{' ' + unit if unit else ''}"
    if isinstance(value, list | tuple):
        if len(value) != 2 or value[0] > value[1]:
            raise ConfigError(
                f"{key} ({source}): expected [low, high] with low <= high, got {value!r}"
            )
        items = list(value)
    else:
        items = [value]
    for v in items:
        if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"{key} ({source}): {value!r} is outside the allowed range {allowed}")


def resolve(cfg: PilotConfig, scenario: Scenario) -> tuple[Scenario, HumanParams]:
    """The scenario with the config's gait overrides applied, and the pilot's body."""
    sources = config_sources(cfg)
    where = f"scenario {scenario.path or scenario.name}"
    # -- gait ------------------------------------------------------------------------
    gait_over: dict[str, Any] = {}
    for f in dataclasses.fields(GaitSpec):
        key = f"pilot.gait.{f.name}"
        value = getattr(cfg.pilot.gait, f.name)
        if value is None:
            check_range(key, getattr(scenario.gait, f.name), f"{where} [gait]")
            continue
        check_range(key, value, sources.get(key, "config"))
        gait_over[f.name] = tuple(value) if isinstance(value, list) else value
    # -- body ------------------------------------------------------------------------
    from_scenario = dict(scenario.body)
    body = dataclasses.asdict(cfg.body)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(HumanParams):
        if f.name == "g":
            continue
        key = body_key(f.name)
        value = getattr(cfg.human, f.name) if f.name in HUMAN_KEYS else body[f.name]
        source = sources.get(key, "default")
        if key not in sources and f.name in from_scenario:
            value, source = from_scenario[f.name], f"{where} [body]"
        check_range(key, value, source)
        kwargs[f.name] = value
    resolved = scenario
    if gait_over:
        resolved = dataclasses.replace(
            scenario, gait=dataclasses.replace(scenario.gait, **gait_over)
        )
    return resolved, HumanParams(g=cfg.g, **kwargs)
