"""Engagement: the robot stands until an operator couples the pilot to it (DESIGN section 5).

States (``Engagement.state``):
- ``standby``: the robot is held standing where it is; the pilot is watched (phase,
  staleness) but drives nothing. The state at start, whatever the pilot is doing.
- ``engaging``: an operator asked to engage; the pilot is coupled at the first safe moment:
  its data fresh, the robot's state known, the pilot standing (DSP for ``min_dsp_s``,
  longer than a walking DSP) with its CoM near still on the HMI. Coupling starts the HWR
  at rest over the robot's stance (the start every scenario walks from), with the pilot's
  lean ramped in and its lateral velocity blended in. A pilot who keeps stepping is not
  coupled until it pauses: a robot at rest cannot take a pilot's step mid-stride (it
  would lift a foot with its CoM between its feet, no weight shift).
- ``engaged``: the pilot drives the robot (Algorithm 1); a stale pilot still brings the
  robot to rest on its own (standstill), and a returning one takes over again.
- ``disengaging``: the operator disengaged; the autonomous standstill brings the robot to
  rest (<= 3 footfalls), then ``standby``.

Pure: the reference core calls ``safe_to_couple`` each uncoupled tick and tells this
object when the standstill is reached.
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import EngageConfig

STANDBY = "standby"
ENGAGING = "engaging"
ENGAGED = "engaged"
DISENGAGING = "disengaging"
STATES = (STANDBY, ENGAGING, ENGAGED, DISENGAGING)
# Health carries integers: the state's index in STATES (0 standby ... 3 disengaging)
STATE_CODE = {s: i for i, s in enumerate(STATES)}


@dataclass(slots=True)
class Engagement:
    cfg: EngageConfig
    state: str = STANDBY
    dsp_s: float = 0.0  # how long the pilot has been in DSP (uncoupled ticks only)
    engage_after_rest: bool = False  # engage asked while a disengage comes to rest

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.state = ENGAGING if self.cfg.auto else STANDBY
        self.dsp_s = 0.0
        self.engage_after_rest = False

    @property
    def coupled(self) -> bool:
        """The HWR runs (engaged, or coming to rest after a disengage)."""
        return self.state in (ENGAGED, DISENGAGING)

    def request(self, on: bool) -> str:
        """An operator's engage (on) or disengage; returns the state after it."""
        if on:
            if self.state == STANDBY:
                self.state = ENGAGING
            elif self.state == DISENGAGING:
                self.engage_after_rest = True  # come to rest first, then couple again
        else:
            self.engage_after_rest = False
            if self.state == ENGAGING:
                self.state = STANDBY
            elif self.state == ENGAGED:
                self.state = DISENGAGING
        return self.state

    def watch(self, pilot_dsp: bool, dt: float) -> None:
        self.dsp_s = self.dsp_s + dt if pilot_dsp else 0.0

    def safe_to_couple(
        self, pilot_fresh: bool, robot_known: bool, pilot_vel: tuple[float, float]
    ) -> bool:
        """Engaging, and now is a safe moment: the pilot standing near still."""
        c = self.cfg
        return (
            self.state == ENGAGING
            and pilot_fresh
            and (robot_known or not c.require_robot)
            and self.dsp_s >= c.min_dsp_s
            and abs(pilot_vel[0]) <= c.max_pilot_speed
            and abs(pilot_vel[1]) <= c.max_pilot_lateral_speed
        )

    def coupled_now(self) -> None:
        self.state = ENGAGED

    def at_rest(self) -> None:
        """The standstill after a disengage is reached: stand (or couple again if asked)."""
        if self.state == DISENGAGING:
            self.state = ENGAGING if self.engage_after_rest else STANDBY
            self.engage_after_rest = False
            self.dsp_s = 0.0
