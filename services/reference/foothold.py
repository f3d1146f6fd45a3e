"""Next robot foothold (DESIGN section 8), relative to the robot's current stance foot.

Sagittal: place the foot so that at the start of the next step the robot's DCM relative
to its new stance foot equals the scaled HWR's:
    l_R = xi_R^- + xd_R^- T_DSP - s xi_HWR^+,
with xi_R^- the robot's local DCM predicted at the end of the SSP (its own LIP, omega_R)
and xi_HWR^+ the HWR's DCM relative to its next stance foot; saturated at max_step.
Frontal: the paper's rule, the robot's step width is the pilot's, scaled; plus an H-LIP
P2 stepping correction on the robot's lateral error with ``lateral_gain`` (0 = paper),
whose model of the double support may be the robot's measured one (``DspSpeedRatio``).
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass

from common import lip
from common.messages import LEFT, Phase

from .config import ReferenceConfig
from .frontal_model import FrontalModel
from .gait import GaitEstimator
from .hwr import HumanWalkingReference
from .inputs import Inputs
from .phase import D2S, S2D
from .scaling import Scaling


def sagittal_step(
    x_rel: float,
    xd: float,
    remaining: float,
    omega_r: float,
    t_dsp: float,
    scaled_hwr_next_dcm: float,
    max_step: float,
) -> float:
    x_pre, xd_pre = lip.ssp_flow(x_rel, xd, omega_r, max(remaining, 0.0))  # Eq. 3a
    step = lip.dcm(x_pre, xd_pre, omega_r) + xd_pre * t_dsp - scaled_hwr_next_dcm
    return min(max(step, -max_step), max_step)


def lateral_step(
    y_rel: float,
    yd: float,
    remaining: float,
    stance: int,
    omega_r: float,
    t_ssp: float,
    t_dsp: float,
    width: float,
    gain: float,
    min_width: float,
    max_width: float,
    dsp_speed_ratio: float = 1.0,
) -> float:
    """Lateral offset of the next foot from the stance foot (negative from a left foot)."""
    width = min(max(abs(width), min_width), max_width)
    y_pre, yd_pre = lip.ssp_flow(y_rel, yd, omega_r, max(remaining, 0.0))  # Eq. 3a
    u = lip.p2_step(y_pre, yd_pre, stance, omega_r, t_ssp, t_dsp, width, gain, dsp_speed_ratio)
    # never cross the feet, never split: the step stays on the swing foot's side
    if stance == LEFT:
        return min(max(u, -max_width), -min_width)
    return min(max(u, min_width), max_width)


class DspSpeedRatio:
    """The robot's lateral speed at the end of each double support over its speed at the
    start (the reference's DSP, the window the foothold's model covers): the median of the
    last ``window``, within ``bounds``; 1 (Eq. 3b) until ``window`` are measured (the first
    steps from standing are not walking's). A DSP longer than ``max_dsp_s`` or started
    slower than ``min_speed`` is not counted."""

    def __init__(
        self, window: int, bounds: tuple[float, float], min_speed: float, max_dsp_s: float
    ) -> None:
        self.ratios: deque[float] = deque(maxlen=window)
        self.bounds = bounds
        self.min_speed = min_speed
        self.max_dsp_s = max_dsp_s
        self.value = 1.0
        self._start: float | None = None
        self._t0 = 0.0

    def observe(self, transition: int, yd: float, t: float) -> None:
        if transition == S2D:
            self._start = yd if abs(yd) >= self.min_speed else None
            self._t0 = t
        elif transition == D2S and self._start is not None:
            if t - self._t0 > self.max_dsp_s:  # a held DSP (the pilot lingers): not walking's
                self._start = None
                return
            lo, hi = self.bounds
            self.ratios.append(min(max(yd / self._start, lo), hi))
            if len(self.ratios) == self.ratios.maxlen:
                self.value = statistics.median(self.ratios)
            self._start = None


def next_dcm_cap(cap: float, v: float | None, omega_r: float, t_ssp: float, t_dsp: float) -> float:
    """The most the robot's DCM may lie ahead of its new foot at its next lift-off: ``cap``,
    or the robot's own P1 orbit's at speed v if that is more (v None: ``cap``)."""
    return cap if v is None else max(cap, lip.p1_start_dcm(v, omega_r, t_ssp, t_dsp))


@dataclass(slots=True)
class WalkSpeed:
    """The robot's forward speed, low-passed over ``tau`` (about a step: the P1 orbit's
    speed swings within a step, its mean does not)."""

    tau: float
    value: float = 0.0
    t_last: float | None = None

    def observe(self, v: float, t: float) -> None:
        dt = 0.0 if self.t_last is None else min(max(t - self.t_last, 0.0), self.tau)
        self.value += dt / self.tau * (v - self.value)
        self.t_last = t


class FootholdPlanner:
    """The next swing-foot touchdown (world x, y): planned every SSP tick, held in DSP."""

    def __init__(
        self,
        cfg: ReferenceConfig,
        inputs: Inputs,
        gait: GaitEstimator,
        hwr: HumanWalkingReference,
        scaling: Scaling,
        model: FrontalModel,
        width_limits: tuple[float, float],
    ) -> None:
        self.cfg, self.inputs, self.gait, self.hwr = cfg, inputs, gait, hwr
        self.scaling, self.model, self.width_limits = scaling, model, width_limits
        fc, rm = cfg.foothold, cfg.robot_model
        self.omega_r = cfg.omega_robot
        self.max_step = rm.max_step if fc.max_step is None else fc.max_step
        self.dsp_ratio = DspSpeedRatio(fc.dsp_ratio_window, fc.dsp_ratio_bounds,
                                       fc.dsp_ratio_min_speed, fc.dsp_ratio_max_s)  # fmt: skip
        self.reset()

    def reset(self) -> None:
        # the DSP speed ratio is the robot's, not the walk's: it survives a reset
        self.foothold = (0.0, 0.0)  # next touchdown (world x, y)
        self.foothold_set = False
        self.walk_speed = WalkSpeed(self.cfg.foothold.walk_speed_tau)

    def step(
        self, robot_ok: bool, ox: float, oy: float, width_h: float, transition: int, t: float
    ) -> tuple[float, float]:
        hwr, sc, fc, inp, g = self.hwr, self.scaling, self.cfg.foothold, self.inputs, self.gait
        if robot_ok and transition:
            self.dsp_ratio.observe(transition, inp.r_vel[1], t)
        if robot_ok:
            self.walk_speed.observe(inp.r_vel[0], t)
        if hwr.phase != Phase.SSP and self.foothold_set:
            return self.foothold
        stance = hwr.stance
        remaining = g.t_ssp - hwr.t
        if fc.width_source == "robot":
            width_r = self.cfg.robot_model.foot_width
        else:
            width_r = sc.length * width_h
        scaled_next = sc.length * hwr.next_step_dcm()
        if fc.max_next_dcm is not None:
            v_orbit = None  # "fixed"
            if fc.next_dcm_cap == "robot_speed" and robot_ok:
                v_orbit = self.walk_speed.value
            elif fc.next_dcm_cap == "robot_orbit":  # at the HWR's target orbit's speed
                v_orbit = sc.vel(lip.p1_speed(hwr.x_star, hwr.xd_star, hwr.omega, g.t_ssp, g.t_dsp))
            cap = next_dcm_cap(fc.max_next_dcm, v_orbit, self.omega_r, g.t_ssp, g.t_dsp)
            scaled_next = min(scaled_next, cap)
        if fc.max_overstep is not None and robot_ok:
            # no step past the capture point by more than max_overstep in the direction
            # the robot moves: line feet have no ankle torque to brake with
            if inp.r_vel[0] > 0.0:
                scaled_next = max(scaled_next, -fc.max_overstep)
            elif inp.r_vel[0] < 0.0:
                scaled_next = min(scaled_next, fc.max_overstep)
        fm = self.model
        if robot_ok:
            com, vel = inp.r_com, inp.r_vel
            foot_x, foot_y = inp.r_feet[stance][:2]
            dx = sagittal_step(
                com[0] - foot_x, vel[0], remaining, self.omega_r, g.t_dsp, scaled_next,
                self.max_step,
            )  # fmt: skip
            if fm.active and fm.robot_frame:
                dy = fm.foot_y + fm.step - foot_y  # its plan
            else:
                dy = lateral_step(
                    com[1] - foot_y,
                    vel[1],
                    remaining,
                    stance,
                    self.omega_r,
                    g.t_ssp,
                    g.t_dsp,
                    width_r,
                    fc.lateral_gain,
                    *self.width_limits,
                    self.dsp_ratio.value if fc.dsp_model == "measured" else 1.0,
                )
            self.foothold = (foot_x + dx, foot_y + dy)
        else:  # no robot state: the scaled HWR's own footstep, scaled pilot width
            side = -1.0 if stance == LEFT else 1.0
            y = oy + side * 0.5 * width_r
            if fm.active and not fm.robot_frame:
                y = oy + sc.pos(fm.foot_y + fm.step)
            self.foothold = (ox + sc.pos(hwr.stance_world + hwr.step_length), y)
        self.foothold_set = hwr.phase == Phase.SSP or self.foothold_set
        return self.foothold
