"""The autonomous frontal H-LIP of the reference: the lateral motion brought to rest in
three footfalls while the pilot is stale, on a standstill or while disengaging."""

from __future__ import annotations

import math

from common import lip
from common.messages import LEFT, Phase

from .phase import D2S, NONE, S2D


class FrontalModel:
    """Autonomous frontal H-LIP, used only while the pilot is stale (or on standstill).

    It runs in the robot's world frame with omega_R, started (and re-started at every
    lift-off) from the robot's measured lateral state and stance foot, so the frontal
    reference and the lateral footholds stay consistent with the robot; without a robot
    state it runs in the pilot's frame with omega_H (the same logic, an exact model).

    It brings the lateral motion to rest in three footfalls, each planned at the start
    of its SSP from the (predicted) pre-impact state (Eq. 3a, Eq. 5):
    0. ``lip.two_step_to``: the step that, with the next, ends two SSPs later at rest
       half a width inside the stance foot;
    1. the step that makes the next SSP end with zero lateral velocity (one equation,
       one unknown: the velocity row of Eq. 5);
    2. the last step, twice the CoM's offset from the stance foot (clamped to the width
       limits), so the feet are symmetric about the resting CoM.
    The DSP after it is the standstill: the reference then settles on the midpoint of
    the feet (critically damped, ``settle_tau`` s), where a DSP can hold it.
    """

    MIN_T_SSP = 0.05  # s, the shortest SSP a plan assumes

    def __init__(self, settle_tau: float = 0.15) -> None:
        self.bad_plans = 0  # plans that were not finite (replaced by the nominal width)
        self.active = False
        self.settle_tau = settle_tau
        self.omega = 1.0
        self.robot_frame = False
        self.settled = False
        self.reset_state(0.0, 0.0, 0.0, Phase.DSP)

    def reset_state(self, y_world: float, yd: float, foot_y: float, phase: int) -> None:
        self.foot_y = foot_y  # stance foot (newest in DSP)
        self.other_y = foot_y  # the other foot
        self.y_plus, self.yd_plus = y_world - foot_y, yd
        self.y, self.yd = self.y_plus, self.yd_plus
        self.t = 0.0
        self.phase = phase

    def start(
        self,
        omega: float,
        robot_frame: bool,
        y_world: float,
        yd: float,
        foot_y: float,
        other_y: float,
        phase: int,
        width: float,
        limits: tuple[float, float],
    ) -> None:
        self.active = True
        self.omega = omega
        self.robot_frame = robot_frame
        self.width = width
        self.limits = limits
        self.reset_state(y_world, yd, foot_y, phase)
        self.other_y = other_y
        self.stage = 0
        self.step = 0.0  # planned offset of the next foot from foot_y
        self.planned = False
        self.settled = False
        self.settle_from: tuple[float, float] | None = None

    def settle_now(self) -> None:
        """Already in DSP and (near) still: settle on the midpoint of the feet, no steps."""
        self.stage = 3
        self.settled = True
        self.settle_from = (self.foot_y + self.y, self.yd)
        self.t = 0.0

    def tick(self, phase: int, transition: int, dt: float) -> None:
        self.t += dt
        if self.settle_from is not None:
            self._settle()
        elif self.phase == Phase.SSP:
            self.y, self.yd = lip.ssp_flow(self.y_plus, self.yd_plus, self.omega, self.t)
        else:
            self.y, self.yd = lip.dsp_flow(self.y_plus, self.yd_plus, self.t)
        if transition == S2D:
            self.other_y = self.foot_y + self.step  # the swing foot lands
            self.stage += 1
            self.planned = False
            if self.stage >= 3:  # the last footfall: settle in this DSP
                self.settled = True
                self.settle_from = (self.foot_y + self.y, self.yd)
                self.t = 0.0
        elif transition == D2S:
            self.foot_y, self.other_y = self.other_y, self.foot_y
            self.y, self.yd = lip.reset_d2s(self.y, self.yd, self.step)  # Eq. 2b
        if transition != NONE and self.settle_from is None:
            self.y_plus, self.yd_plus = self.y, self.yd
            self.t = 0.0
            self.phase = phase

    def _settle(self) -> None:
        """Critically damped approach of the midpoint of the feet, at rest."""
        y0, v0 = self.settle_from
        mid = 0.5 * (self.foot_y + self.other_y)
        tau = self.settle_tau
        e0 = y0 - mid
        c = v0 + e0 / tau
        decay = math.exp(-self.t / tau)
        y_world = mid + (e0 + c * self.t) * decay
        self.yd = (c - (e0 + c * self.t) / tau) * decay
        self.y = y_world - self.foot_y

    def plan(self, stance: int, remaining: float, t_ssp: float, t_dsp: float) -> None:
        """At the start of each autonomous SSP: this footfall's lateral step."""
        if self.planned:
            return
        self.planned = True
        y_pre, yd_pre = lip.ssp_flow(self.y, self.yd, self.omega, max(remaining, 0.0))
        side = -1.0 if stance == LEFT else 1.0  # the swing foot's side
        lo, hi = self.limits
        t_ssp = max(t_ssp, self.MIN_T_SSP)  # Eq. 5 degenerates (one step, no SSP) at 0
        if self.stage == 0:
            y_rest = side * 0.5 * self.width  # CoM half a width inside the stance foot
            u, _ = lip.two_step_to(y_pre, yd_pre, y_rest, 0.0, self.omega, t_ssp, t_dsp)
        elif self.stage == 1:
            A, B = lip.s2s_matrices(self.omega, t_ssp, t_dsp)
            u = -(A[1, 0] * y_pre + A[1, 1] * yd_pre) / B[1]
        else:
            u = 2.0 * y_pre
        if not math.isfinite(u):  # never a NaN foothold: the nominal width instead
            self.bad_plans += 1
            u = side * self.width
        self.step = side * min(max(side * u, lo), hi)  # on the swing side, within limits

    @property
    def world_y(self) -> float:
        return self.foot_y + self.y
