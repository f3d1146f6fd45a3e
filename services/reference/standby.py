"""The reference while the pilot is not coupled (engagement standby / engaging): stand still.

The robot is held standing where it is: CoM over the midpoint of its feet as they were
when standby began (or where the last standstill ended), at rest, DSP, no new step index,
so the controller never starts a step. Until the robot's state is known the Reference is
flagged ROBOT_STALE with no content (the controller then stands on its own); the haptic
force is zero throughout.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from common.messages import HapticFlags, Phase, ReferenceFlags

from .output import ReferenceOutput

if TYPE_CHECKING:
    from .core import ReferenceCore


class Standby:
    def __init__(self) -> None:
        self.target: tuple[float, float] | None = None  # world CoM x, y held

    def hold_at(self, com_pos) -> None:
        self.target = (float(com_pos[0]), float(com_pos[1]))

    def output(self, core: ReferenceCore, tick: int, t: float) -> ReferenceOutput:
        stale = not core.inputs.pilot_fresh(t, core.stale_timeout)
        stamp = tick * core.dt
        core.stamps.n_out += 1
        haptic = core.stamps.haptic(tick, stamp, HapticFlags.STALE if stale else 0)
        if core.inputs.robot is None:
            # nothing known of the robot: a Reference that says so (lockstep consumers wait
            # for every tick's); the controller stands on its own on it
            flags = ReferenceFlags.STANDSTILL | ReferenceFlags.STANDBY | ReferenceFlags.ROBOT_STALE
            ref = core.reference_from(np.zeros(16), tick, stamp, Phase.DSP, 1.0, flags)
            return ReferenceOutput(ref, haptic)
        if self.target is None:
            feet = core.inputs.r_feet
            self.target = (0.5 * (feet[0][0] + feet[1][0]), 0.5 * (feet[0][1] + feet[1][1]))
        x, y = self.target
        hwr = core.hwr
        flags = ReferenceFlags.STANDSTILL | ReferenceFlags.STANDBY
        if stale:
            flags |= ReferenceFlags.PILOT_STALE
        h_r = core.cfg.robot_model.lip_height
        # hwr_state, hwr_target, com_pos, com_vel, cop, force_ff, foothold
        v = np.array((hwr.x, 0.0, hwr.x_star, hwr.xd_star, x, y, h_r, 0, 0, 0, x, y, 0, 0, x, y))
        ref = core.reference_from(v, tick, stamp, Phase.DSP, 1.0, flags)
        return ReferenceOutput(ref, haptic)
