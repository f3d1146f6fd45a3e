"""The human walking reference (HWR): Algorithm 1 of the paper, one call per tick.

An H-LIP with the pilot's omega_H whose phase follows the pilot's (or, when the pilot
is stale, its own clock). On a phase change the current state is the pre-impact state
(x^-, xd^-); SSP -> DSP applies Eq. 2a, DSP -> SSP applies Eq. 2b with the step length
the deadbeat controller chose during the SSP. In SSP the state flows by Eq. 3a, the
target x* follows the pilot (Eq. 4, H-LIP form), the pre-impact state is predicted at
the current T_SSP estimate and the step length recomputed (Eq. 6); in DSP the state
flows by Eq. 3b and the step length stays as it was at touchdown (the foot is down).
A DSP that outlasts ``hold_after`` (the pilot lingers, or stands) is no longer Eq. 3b:
coasting at the touchdown velocity would carry the CoM out of its support, so the CoP
moves within the feet to bring the CoM to rest where the next SSP of the target orbit
starts (its DCM over the landed foot, kept within the feet; ``lip.dsp_hold_flow``).

The HWR also keeps its world position: the world x of its stance foot is the sum of its
step lengths, so the world CoM is continuous across every reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common import lip
from common.messages import LEFT, Phase

from .phase import D2S, NONE, S2D


@dataclass
class HwrEvent:
    kind: str  # "touchdown" (S2D) or "step_start" (D2S)
    step_index: int
    stance: int
    step_length: float
    x_minus: float
    xd_minus: float


class HumanWalkingReference:
    def __init__(
        self,
        omega: float,
        t_ssp: float,
        t_dsp: float,
        hold_heel: float = 0.08,
        hold_toe: float = 0.15,
    ) -> None:
        self.omega = omega
        self.t_ssp = t_ssp  # current estimates (updated by the caller each tick)
        self.t_dsp = t_dsp
        # a DSP longer than this is held (set by the caller each tick; inf = never)
        self.hold_after = math.inf
        # the held CoP may reach this far behind / ahead of the feet (a foot has a length)
        self.hold_heel, self.hold_toe = hold_heel, hold_toe
        self.reset()

    def reset(self, x: float = 0.0, xd: float = 0.0) -> None:
        """Standing: DSP, at rest over its stance foot (Algorithm 1's initialisation)."""
        self.phase = Phase.DSP
        self.stance = LEFT
        self.t = 0.0  # time in the current phase
        self.x, self.xd = x, xd  # relative to the stance foot
        self.x_plus, self.xd_plus = x, xd  # state at the start of the phase
        self.x_minus, self.xd_minus = x, xd  # last pre-impact / pre-reset state
        self.x_star, self.xd_star = 0.0, 0.0  # target pre-impact state (Eq. 4)
        self.x_pred, self.xd_pred = x, xd  # predicted pre-impact state (SSP)
        self.step_length = 0.0  # u_k: planned in SSP, fixed at touchdown
        self.stance_world = 0.0  # world x of the stance foot
        self.step_index = 0
        self.holding = False  # this DSP outlasted hold_after: the CoM is brought to rest
        self._xdd_hold = 0.0

    @property
    def world_x(self) -> float:
        return self.stance_world + self.x

    @property
    def xdd(self) -> float:
        """CoM acceleration of the H-LIP now (Eq. 1)."""  # Eq. 1
        if self.phase == Phase.SSP:
            return self.omega * self.omega * self.x
        return self._xdd_hold if self.holding else 0.0

    def update_target(self, x_h: float) -> None:
        """x* from the pilot's CoM along the HMI (Eq. 4, H-LIP form)."""
        self.x_star, self.xd_star = lip.p1_target_hlip(x_h, self.omega, self.t_ssp, self.t_dsp)

    def step(self, transition: int, stance: int, dt: float, x_h: float) -> HwrEvent | None:
        """Advance one tick. ``transition`` is NONE, S2D or D2S (see phase.py)."""
        # Flow to now in the current phase, so a phase lasts (ticks between changes) * dt.
        self.t += dt
        self._flow(dt, x_h)
        if transition != NONE:
            self.x_minus, self.xd_minus = self.x, self.xd  # Algorithm 1, line 3
            if transition == S2D:
                self.x_plus, self.xd_plus = lip.reset_s2d(self.x, self.xd)  # Eq. 2a
                self.phase = Phase.DSP
                kind = "touchdown"
            else:
                self.x_plus, self.xd_plus = lip.reset_d2s(  # Eq. 2b
                    self.x, self.xd, self.step_length
                )
                self.stance_world += self.step_length
                self.phase = Phase.SSP
                self.step_index += 1
                kind = "step_start"
            self.stance = stance
            self.x, self.xd = self.x_plus, self.xd_plus
            self.t = 0.0
            self.holding = False
            self._xdd_hold = 0.0
            event = HwrEvent(
                kind, self.step_index, stance, self.step_length, self.x_minus, self.xd_minus
            )
            if transition == D2S:
                self._plan(x_h)
            return event
        if self.phase == Phase.SSP:
            self._plan(x_h)
        return None

    def _flow(self, dt: float, x_h: float) -> None:
        if self.phase == Phase.SSP:
            self.x, self.xd = lip.ssp_flow(self.x_plus, self.xd_plus, self.omega, self.t)  # Eq. 3a
        elif self.holding or self.t > self.hold_after:
            self._hold(dt, x_h)
        else:
            self.x, self.xd = lip.dsp_flow(self.x_plus, self.xd_plus, self.t)  # Eq. 3b

    def _hold(self, dt: float, x_h: float) -> None:
        """A lingering DSP: from where Eq. 3b left it, the CoM comes to rest within the
        feet (the old stance foot at x = 0, the landed one at x = step_length).

        Where: the DCM with which the target orbit's next SSP starts, over the landed foot
        (P1 orbit: (-x*, xd*) at lift-off, Eq. 4 from the pilot's lean now), kept on the
        feet. Standing (x* = 0) that is over the landed foot: the next SSP starts over its
        stance foot, as a person's weight shift before a step does, not behind it (the
        backward first step the H-LIP needs from rest between the feet).
        """
        if not self.holding:  # the tick the DSP outlasts hold_after: Eq. 3b up to here
            self.holding = True
            self.x, self.xd = lip.dsp_flow(self.x_plus, self.xd_plus, self.t - dt)
        l = self.step_length
        back, front = min(0.0, l), max(0.0, l)
        self.update_target(x_h)
        start_dcm = lip.dcm(-self.x_star, self.xd_star, self.omega)  # Eq. 4 orbit, SSP start
        # at rest between the feet, not beyond the front one: a CoM over the toes leaves
        # only that toe loaded, and a single toe has no lateral CoP range
        rest = min(max(l + start_dcm, back), front)
        cop = (back - self.hold_heel, front + self.hold_toe)
        self.x, self.xd, self._xdd_hold = lip.dsp_hold_flow(
            self.x, self.xd, rest, cop, self.omega, dt
        )

    def _plan(self, x_h: float) -> None:
        """SSP: target (Eq. 4), predicted pre-impact state (Eq. 3a), step length (Eq. 6)."""
        self.update_target(x_h)
        t_end = max(self.t_ssp, self.t)
        self.x_pred, self.xd_pred = lip.ssp_flow(self.x_plus, self.xd_plus, self.omega, t_end)
        self.step_length = lip.deadbeat_step(
            self.x_pred,
            self.xd_pred,
            self.x_star,
            self.xd_star,
            self.omega,
            self.t_ssp,
            self.t_dsp,
        )

    def next_step_dcm(self) -> float:
        """DCM relative to the next stance foot at the start of the next SSP (predicted)."""
        if self.phase == Phase.SSP:
            x, xd = self.x_pred, self.xd_pred
            x, xd = lip.dsp_flow(x, xd, self.t_dsp)
        elif self.holding:  # a held DSP ends where it is now, nearly at rest
            x, xd = self.x, self.xd
        else:
            x, xd = lip.dsp_flow(self.x_plus, self.xd_plus, max(self.t_dsp, self.t))
        x, xd = lip.reset_d2s(x, xd, self.step_length)
        return lip.dcm(x, xd, self.omega)
