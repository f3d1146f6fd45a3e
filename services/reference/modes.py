"""The reference core's modes and their transitions, in one place.

The engagement (engagement.py: standby, engaging, engaged, disengaging) decides whether
the pilot drives the robot at all; while it is not coupled the core is in STANDBY.
Coupled, the core is in one of:

- PILOT: Algorithm 1 from the pilot's lean and phases (the paper's step-to-step
  reference, Eqs. 1-9).
- HELD_DSP: the pilot's DSP has outlasted the T_DSP Eq. 6 planned with: the HWR holds
  the DSP (Eq. 1 with the CoP between the feet, the DCM brought to rest).
- CAPTURE: the robot's DCM left its feet's polygon in a held DSP
  (``dsp_hold.capture_outside``): the robot steps on its own until at rest.
- AUTONOMOUS: the pilot is stale or absent, a standstill is requested, or the operator
  disengaged: the autonomous H-LIP (sagittal deadbeat, frontal FrontalModel) brings the
  robot to rest in at most three footfalls.
- STANDSTILL: autonomous and at rest (ReferenceFlags.STANDSTILL).

Two transients run on top of PILOT / HELD_DSP and are not modes: the lean ramp and the
lateral blend after a standstill, an engage or a held DSP (ReferenceCore, frontal.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class Mode(Enum):
    STANDBY = "standby"
    PILOT = "pilot"
    HELD_DSP = "held_dsp"
    CAPTURE = "capture"
    AUTONOMOUS = "autonomous"
    STANDSTILL = "standstill"


AUTONOMOUS_MODES = frozenset({Mode.CAPTURE, Mode.AUTONOMOUS, Mode.STANDSTILL})

# (from, to): what makes the transition; ModeMachine is the only writer of the mode
TRANSITIONS: dict[tuple[Mode, Mode], str] = {
    (Mode.STANDBY, Mode.PILOT): "engaging and the pilot stands still in DSP (couple)",
    (Mode.PILOT, Mode.HELD_DSP): "the pilot's DSP outlasts T_DSP + margin (or early hold)",
    (Mode.HELD_DSP, Mode.PILOT): "the pilot lifts a foot (Eq. 2b)",
    (Mode.PILOT, Mode.AUTONOMOUS): "pilot stale or absent, standstill asked, disengaging",
    (Mode.HELD_DSP, Mode.AUTONOMOUS): "as PILOT -> AUTONOMOUS",
    (Mode.HELD_DSP, Mode.CAPTURE): "the robot's DCM is capture_outside beyond its feet",
    (Mode.CAPTURE, Mode.STANDSTILL): "at rest (the capture is over)",
    (Mode.AUTONOMOUS, Mode.STANDSTILL): "at rest in DSP",
    (Mode.STANDSTILL, Mode.AUTONOMOUS): "no longer at rest",
    (Mode.AUTONOMOUS, Mode.PILOT): "no reason left to be autonomous, in DSP",
    (Mode.STANDSTILL, Mode.PILOT): "as AUTONOMOUS -> PILOT",
    (Mode.STANDSTILL, Mode.STANDBY): "disengaging and at rest",
}


@dataclass(slots=True)
class ModeMachine:
    mode: Mode = Mode.STANDBY

    @property
    def autonomous(self) -> bool:
        return self.mode in AUTONOMOUS_MODES

    def _go(self, to: Mode) -> None:
        # TRANSITIONS lists the pairs this can make (tests/test_reference_golden.py checks
        # it on every golden run); no check here: a tick never raises into the loop
        self.mode = to

    def reset(self) -> None:
        self.mode = Mode.STANDBY

    def couple(self) -> None:
        self._go(Mode.PILOT)

    def want_autonomous(self, pilot_stale: bool, standstill: bool, disengaging: bool) -> bool:
        """Whether the robot should step on its own: a capture under way, or no pilot to
        follow (stale, absent), or a standstill asked for, or the operator disengaged."""
        return self.mode is Mode.CAPTURE or pilot_stale or standstill or disengaging

    def enter_autonomous(self, capture: bool) -> None:
        self._go(Mode.CAPTURE if capture else Mode.AUTONOMOUS)

    def leave_autonomous(self) -> None:
        self._go(Mode.PILOT)

    def after_hwr(self, holding: bool) -> None:
        """The HWR's step of this tick decided whether the pilot's DSP is held."""
        if not self.autonomous and self.mode is not Mode.STANDBY:
            self._go(Mode.HELD_DSP if holding else Mode.PILOT)

    def rest(self, at_rest: bool) -> None:
        """Autonomous: at rest (STANDSTILL) or not (a capture stays a capture until then)."""
        if at_rest:
            self._go(Mode.STANDSTILL)
        elif self.mode is Mode.STANDSTILL:
            self._go(Mode.AUTONOMOUS)

    def disengaged(self) -> None:
        self._go(Mode.STANDBY)
