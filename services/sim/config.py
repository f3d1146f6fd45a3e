"""Simulator configuration (issue 4). Loaded with ``common.config.load(SimConfig, ...)``.

Numbers and why they are what they are: docs/robot.md (fall detection, damping, pushes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.config import POSITIVE, ServiceConfig, check, check_table


@dataclass
class FallConfig:
    """The robot has fallen when any of these holds (latched until a reset)."""

    # Torso origin height [m] below which the robot is down (stand: 0.69 m, hips at 0.47 m).
    min_torso_height: float = 0.40
    # Angle between the torso z axis and the world z axis [rad] (~57 deg).
    max_tilt: float = 1.0
    # Any geom other than the toe/heel spheres touching the floor (knee, torso, hip...).
    non_foot_contact: bool = True

    def __post_init__(self) -> None:
        check_table(self, "sim.fall.", min_torso_height=(0, None), max_tilt=POSITIVE)


@dataclass
class PushConfig:
    """Defaults of the ``push`` control op: a force on the torso CoM for a duration."""

    force: list[float] = field(default_factory=lambda: [20.0, 0.0, 0.0])  # N, world frame
    duration: float = 0.1  # s
    max_force: float = 2000.0  # N; larger requests are refused (a typo, not a push)
    max_duration: float = 5.0  # s
    # pushes at set times of the robot's clock, each [t, fx, fy, fz, duration] (s, N, s):
    # push studies repeat exactly in lockstep (docs/robot.md, "Pushes")
    schedule: list[list[float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_table(
            self, "sim.push.", {"force": 3}, duration=POSITIVE, max_force=POSITIVE,
            max_duration=POSITIVE,
        )  # fmt: skip
        for i, item in enumerate(self.schedule):
            key = f"sim.push.schedule[{i}]"
            ok = isinstance(item, list) and len(item) == 5
            ok = ok and all(isinstance(v, int | float) and math.isfinite(v) for v in item)
            check(key, item, ok, "[t, fx, fy, fz, duration] (5 finite numbers)")
            check(key, item, item[0] >= 0.0 and 0.0 < item[4] <= self.max_duration,
                  f"t >= 0, 0 < duration <= {self.max_duration:g}")  # fmt: skip


@dataclass
class SimSettings:
    keyframe: str = "stand"  # the keyframe of reset (and of the start)
    max_ticks: int = 0  # run length in ticks; 0 = forever (CLI: --ticks N)
    # Joint damping [N m s/rad] of the safe state (e-stop, DAMPING command, stale commands),
    # applied through the motors (tau_m = J_MJ^T (-c qd_j)) and so inside the motor limits.
    estop_damping: float = 2.0
    stale_damping: float = 2.0
    # realtime: the last command is held this long [s], then the motors go to damping.
    stale_command_s: float = 0.02
    # realtime: periods the pacer missed are stepped on return (physics keeps the wall
    # clock, like the world a real robot lives in), up to this many at once [ticks]; a
    # longer stall is counted (``stalls``) and the robot's time falls behind by the rest.
    max_catch_up_ticks: int = 50
    start_paused: bool = False
    fall: FallConfig = field(default_factory=FallConfig)
    push: PushConfig = field(default_factory=PushConfig)

    def __post_init__(self) -> None:
        check_table(
            self, "sim.", max_ticks=(0, None), estop_damping=(0, None),
            stale_damping=(0, None), stale_command_s=POSITIVE, max_catch_up_ticks=(0, None),
        )  # fmt: skip


@dataclass
class SimConfig(ServiceConfig):
    sim: SimSettings = field(default_factory=SimSettings)
