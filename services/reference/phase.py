"""Human phase detection from the pilot's foot heights, with hysteresis, and step events.

A foot goes to swing when its height rises above ``swing_on_z`` (7 mm) and back to
contact when it falls below ``contact_z`` (4 mm); between the two it keeps its state,
so sensor noise near one threshold cannot chatter. Both feet down = DSP; one foot up =
SSP on the other. The walking phase always passes through DSP: a swing foot landing on
the tick the stance foot lifts gives one DSP tick, then the new SSP.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.messages import LEFT, RIGHT, Phase

NONE = 0
S2D = 1  # touchdown: SSP -> DSP
D2S = 2  # lift-off: DSP -> SSP


@dataclass(slots=True)
class PhaseUpdate:
    phase: int
    stance: int  # stance foot in SSP; the newest stance foot in DSP
    transition: int  # NONE, S2D, D2S
    swing: int  # swing foot in SSP (the other side)


class HumanPhaseDetector:
    def __init__(self, swing_on_z: float, contact_z: float, ground_z: float = 0.0) -> None:
        if not swing_on_z > contact_z:
            raise ValueError(
                f"phase detection: swing_on_z ({swing_on_z}) must exceed contact_z ({contact_z})"
            )
        self.swing_on_z = swing_on_z
        self.contact_z = contact_z
        self.ground_z = ground_z
        self.reset()

    def reset(self) -> None:
        self.in_swing = [False, False]  # per foot, LEFT, RIGHT
        self.phase = Phase.DSP
        self.stance = LEFT

    def _in_swing(self, was: bool, z: float) -> bool:
        """One foot's state after this height (between the thresholds it keeps it)."""
        h = z - self.ground_z
        return not h < self.contact_z if was else h > self.swing_on_z

    def update(self, z_left: float, z_right: float) -> PhaseUpdate:
        up = self.in_swing
        up[LEFT] = self._in_swing(up[LEFT], z_left)
        up[RIGHT] = self._in_swing(up[RIGHT], z_right)
        transition = NONE
        if self.phase == Phase.DSP:
            if up[LEFT] != up[RIGHT]:  # both up from DSP (a jump) is not a step: wait
                self.phase = Phase.SSP
                self.stance = RIGHT if up[LEFT] else LEFT  # the foot that stays down
                transition = D2S
        else:
            swing = 1 - self.stance
            if not self.in_swing[swing]:  # the swing foot landed
                self.phase = Phase.DSP
                self.stance = swing  # the newest stance foot leads the DSP
                transition = S2D
        return PhaseUpdate(self.phase, self.stance, transition, 1 - self.stance)
