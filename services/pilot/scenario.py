"""Scenarios: TOML files in services/pilot/scenarios/ (format in docs/pilot.md).

A scenario is a gait (how the pilot steps), pilot gains (how it reacts), and a list of
segments of the *task target*: a point on the ground in robot-world metres (the robot's
CoM x) that moves at a given speed for a distance or a duration. ``TargetTrajectory``
is pure: target position and speed at a time, and the segment changes as events.
"""

from __future__ import annotations

import bisect
import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any

from common.config import ConfigError

SCENARIO_DIR = Path(__file__).parent / "scenarios"


@dataclass(frozen=True)
class GaitSpec:
    stepping: bool = True
    t_ssp: float = 0.30  # Eq. 14 period of one swing [s]
    t_ssp_jitter: float = 0.015  # standard deviation per step [s]
    t_dsp: float = 0.08  # [s]
    t_dsp_jitter: float = 0.01
    long_dsp_prob: float = 0.0  # probability that a DSP is a long one (lingering)
    long_dsp_s: tuple[float, float] = (0.3, 0.6)  # its duration, uniform [s]
    swing_height: tuple[float, float] = (0.04, 0.08)  # z_cl per step, uniform [m]


@dataclass(frozen=True)
class PilotSpec:
    reaction_delay_s: float = 0.2  # visual -> motor delay
    lean_tau_s: float = 0.15  # first-order lag of the lean
    k_pos: float = 0.5  # robot speed asked per metre of target error [1/s]
    k_vel: float = 0.0  # robot speed asked per m/s of target speed error [-]
    v_max: float = 0.4  # largest robot speed the pilot asks for [m/s]
    # how far ahead the pilot aims: the target preview_s later against where the robot
    # will be by then at the target's present pace (a tracking human anticipates a stop it
    # sees coming); 0: the target as seen now
    preview_s: float = 0.8


@dataclass(frozen=True)
class Segment:
    speed: float = 0.0  # target speed [m/s] (robot world); required unless stand
    distance: float | None = None  # ends after this |distance| [m] ...
    duration_s: float | None = None  # ... or after this time [s]
    # the pilot stands still on both feet (finishes its step, then no steps, upright:
    # no lean) until a segment without stand begins; the target holds (speed 0)
    stand: bool = False

    @property
    def length_s(self) -> float:
        if self.duration_s is not None:
            return self.duration_s
        assert self.distance is not None
        return abs(self.distance) / abs(self.speed)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str = ""
    duration_s: float = 60.0
    gait: GaitSpec = field(default_factory=GaitSpec)
    pilot: PilotSpec = field(default_factory=PilotSpec)
    segments: tuple[Segment, ...] = ()
    path: str = ""
    # [body]: who the pilot is (human.mass, human.lip_height, human.foot_width and body.*
    # keys, by their last name), under any value the pilot's config sets (resolve.py)
    body: tuple[tuple[str, float], ...] = ()


def _table(cls: type, raw: Any, where: str) -> Any:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a table")
    names = {f.name: f for f in fields(cls)}
    kwargs = {}
    for key, value in raw.items():
        if key not in names:
            raise ConfigError(f"{where}.{key}: unknown key; allowed: {', '.join(sorted(names))}")
        default = names[key].default
        if default is MISSING or default is None:
            default = 0.0
        if isinstance(default, tuple):
            if not (isinstance(value, list) and len(value) == 2):
                raise ConfigError(f"{where}.{key}: expected [low, high], got {value!r}")
            value = (float(value[0]), float(value[1]))
            if value[0] > value[1]:
                raise ConfigError(f"{where}.{key}: low > high in {value!r}")
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"{where}.{key}: expected true/false, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}.{key}: expected a number, got {value!r}")
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(f"{where}.{key}: not finite")
        kwargs[key] = value
    return cls(**kwargs)


def load_scenario(name_or_path: str) -> Scenario:
    """A scenario by name (``scenarios/<name>.toml``) or by path to a TOML file."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
        raise ConfigError(f"scenario {name_or_path!r}: no file {path}; known: {known}")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"scenario {path}: not valid TOML ({exc})") from None
    where = f"scenario {path.name}"
    allowed = {"name", "description", "duration_s", "gait", "pilot", "segments", "body"}
    for key in raw:
        if key not in allowed:
            ok = ", ".join(sorted(allowed))
            raise ConfigError(f"{where}: unknown key {key!r}; allowed: {ok}")
    segments = []
    for i, seg in enumerate(raw.get("segments", [])):
        s = _table(Segment, seg, f"{where} segments[{i}]")
        if s.stand and s.speed != 0.0:
            raise ConfigError(f"{where} segments[{i}]: a stand segment has speed 0")
        if not s.stand and isinstance(seg, dict) and "speed" not in seg:
            raise ConfigError(f"{where} segments[{i}]: no speed (only a stand segment may omit it)")
        if (s.distance is None) == (s.duration_s is None):
            raise ConfigError(f"{where} segments[{i}]: give exactly one of distance, duration_s")
        if s.distance is not None and s.speed == 0.0:
            raise ConfigError(f"{where} segments[{i}]: a distance needs a non-zero speed")
        if s.length_s <= 0:
            raise ConfigError(f"{where} segments[{i}]: empty segment")
        segments.append(s)
    if not segments:
        raise ConfigError(f"{where}: no [[segments]]")
    gait = _table(GaitSpec, raw.get("gait", {}), f"{where} [gait]")
    if gait.t_ssp <= 0.05 or gait.t_dsp < 0.0:
        raise ConfigError(f"{where} [gait]: t_ssp must be > 0.05 s and t_dsp >= 0")
    body = _body_table(raw.get("body", {}), f"{where} [body]")
    return Scenario(
        name=str(raw.get("name", path.stem)),
        description=str(raw.get("description", "")),
        duration_s=float(raw.get("duration_s", 60.0)),
        gait=gait,
        pilot=_table(PilotSpec, raw.get("pilot", {}), f"{where} [pilot]"),
        segments=tuple(segments),
        path=str(path),
        body=body,
    )


def _body_table(raw: Any, where: str) -> tuple[tuple[str, float], ...]:
    from services.pilot.human import HumanParams  # human.py imports this module

    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a table")
    names = sorted(f.name for f in fields(HumanParams) if f.name != "g")
    out = []
    for key, value in raw.items():
        if key not in names:
            raise ConfigError(f"{where}.{key}: unknown key; allowed: {', '.join(names)}")
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ConfigError(f"{where}.{key}: expected a finite number, got {value!r}")
        out.append((key, float(value)))
    return tuple(out)


@dataclass(frozen=True)
class SegmentEvent:
    """Payload of the pilot's Event kind "scenario"."""

    state: str  # "start" | "segment" | "done"
    segment: int
    t0: float  # scenario time at which this segment starts [s]
    target_mps: float
    target_x: float  # target position at t0 (robot world, relative to the start) [m]

    def payload(self) -> dict:
        return {
            "state": self.state,
            "segment": self.segment,
            "t0": self.t0,
            "target_mps": self.target_mps,
            "target_x": self.target_x,
        }


class TargetTrajectory:
    """The task target: piecewise-constant speed, continuous position (starts at x0)."""

    def __init__(self, scenario: Scenario, x0: float = 0.0, t_offset: float = 0.0) -> None:
        self.scenario = scenario
        self.x0 = x0
        self.t_offset = t_offset  # added to t0 in the events (pilot time of scenario t=0)
        self.starts: list[tuple[float, float]] = []  # (t0, x at t0) per segment
        t, x = 0.0, x0
        for seg in scenario.segments:
            self.starts.append((t, x))
            x += seg.speed * seg.length_s
            t += seg.length_s
        self._t0s = [t0 for t0, _ in self.starts]
        self.end_t = min(t, scenario.duration_s)
        self.end_x = x
        self._index = -1
        self._done = False

    def segment_at(self, t: float) -> int:
        """The last segment started by time t (the first, before it starts)."""
        return max(bisect.bisect_right(self._t0s, t) - 1, 0)

    def at(self, t: float) -> tuple[float, float]:
        """Target (x, speed) at scenario time t (held at the end)."""
        if t >= self.end_t:
            i = self.segment_at(self.end_t - 1e-9)
            t0, x0 = self.starts[i]
            return x0 + self.scenario.segments[i].speed * (self.end_t - t0), 0.0
        i = self.segment_at(t)
        t0, x0 = self.starts[i]
        v = self.scenario.segments[i].speed
        return x0 + v * (t - t0), v

    def events(self, t: float) -> list[SegmentEvent]:
        """Segment changes reached by time t (each reported once, in order)."""
        out = []
        if self._done:
            return out
        i = self.segment_at(t) if t < self.end_t else len(self.starts)
        while self._index < i and self._index + 1 < len(self.starts):
            self._index += 1
            t0, x0 = self.starts[self._index]
            out.append(
                SegmentEvent(
                    "start" if self._index == 0 else "segment",
                    self._index,
                    t0 + self.t_offset,
                    self.scenario.segments[self._index].speed,
                    x0,
                )
            )
        if t >= self.end_t:
            self._done = True
            x_end, _ = self.at(self.end_t)
            out.append(
                SegmentEvent("done", len(self.starts), self.end_t + self.t_offset, 0.0, x_end)
            )
        return out

    def standing(self, t: float) -> bool:
        """The segment at scenario time t asks the pilot to stand (False after the end)."""
        if t >= self.end_t:
            return False
        return self.scenario.segments[self.segment_at(t)].stand

    @property
    def done(self) -> bool:
        return self._done
