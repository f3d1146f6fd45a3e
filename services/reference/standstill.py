"""The autonomous standstill: with no pilot to follow (stale, absent), on a requested
standstill, after a disengage or for a capture step, the robot steps on its own clock
until at rest: sagittal by the HWR's deadbeat step (Eq. 6) on a zero lean, frontal by
the FrontalModel (frontal_model.py) in at most three footfalls."""

from __future__ import annotations

from common.messages import Phase, RobotState

from .config import StandstillConfig
from .frontal import FrontalReference
from .gait import GaitEstimator
from .hwr import HumanWalkingReference
from .phase import D2S, NONE, S2D


class AutonomousStandstill:
    def __init__(
        self,
        cfg: StandstillConfig,
        dt: float,
        hwr: HumanWalkingReference,
        gait: GaitEstimator,
        lateral: FrontalReference,
    ) -> None:
        self.cfg, self.dt, self.hwr, self.gait, self.lateral = cfg, dt, hwr, gait, lateral

    def enter(self, robot: RobotState | None) -> None:
        """Start the autonomous phases from the HWR and the robot (None: not fresh)."""
        hwr, g = self.hwr, self.gait
        self.lateral.start_model(robot is not None)
        if self._can_settle_in_place(robot):
            # the pilot stood (or paused) and went quiet: nothing to bring to rest, so no
            # footfalls (stepping without pilot data only to stop a moving robot)
            hwr.xd = hwr.xd_plus = 0.0
            hwr.holding = False  # at rest: Eq. 3b keeps it there (a held DSP would move it)
            self.lateral.model.settle_now()
        g.whole_ticks(hwr.phase, hwr.t)
        if hwr.phase == Phase.SSP:
            hwr.t_ssp, hwr.t_dsp = g.t_ssp, g.t_dsp

    def _can_settle_in_place(self, robot: RobotState | None) -> bool:
        v = self.cfg.settle_in_place_speed
        if self.hwr.phase != Phase.DSP or abs(self.hwr.xd) > v:
            return False
        return robot is None or abs(float(robot.com_vel[1])) <= v

    def at_rest(self) -> bool:
        fm = self.lateral.model
        return abs(self.hwr.xd) < self.cfg.rest_tolerance and (not fm.active or fm.settled)

    def phase(self, tick_dt: float) -> tuple[int, int]:
        """The autonomous clock's (transition, stance) for a tick of ``tick_dt``: phases of
        whole estimated ticks, no lift-off once at rest."""
        hwr, g = self.hwr, self.gait
        half = 0.5 * self.dt
        if hwr.phase == Phase.SSP:
            if hwr.t + tick_dt >= g.t_ssp - half:
                return S2D, 1 - hwr.stance
        elif not self.at_rest() and hwr.t + tick_dt >= g.t_dsp - half:
            return D2S, hwr.stance  # the newest foot (the DSP stance) carries the SSP
        return NONE, hwr.stance
