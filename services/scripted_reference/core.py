"""Scripted robot-scale H-LIP reference: walking without a pilot (tests, demos).

A robot-scale H-LIP (common/lip.py) follows a speed profile and produces Reference
messages exactly like the reference service would: phase, stance side, s, step index,
desired CoM (x, y, z) and velocity, horizontal force feedforward, level torso, the next
foothold, T_SSP, T_DSP, z_cl.

Two H-LIPs per plane:
- the *reference* H-LIP (virtual): steps with the deadbeat controller (Eq. 6) toward the P1
  orbit of the commanded speed (sagittal) and the P2 in-place orbit (frontal). Its state,
  relative to its own stance foot, is the desired CoM relative to the robot's stance foot,
  and m omega^2 x its force feedforward (zero in DSP). Its DCM is what the robot's DCM is
  compared with (normalised DCM error).
- the *robot's* measured CoM relative to its stance foot, predicted to the end of SSP with
  the SSP flow (Eq. 3a), gives the foothold: stance foot + deadbeat step (Eq. 6) toward the
  same orbit (sagittal), and the P2 step with the deadbeat correction (frontal, gain
  ``lateral_gain``; 0 = the paper's foot-width rule). This is the H-LIP stepping
  stabiliser of DESIGN section 8 (frontal balance with line feet).

Timeline: ``t_stand`` of standing (DSP, step 0), then an initiation DSP of ``t_init`` that
sways the CoM (cubic Hermite) onto the start of the first left-stance SSP of the P2 orbit,
then SSP/DSP steps, left stance first. Lockstep: Reference(k) uses RobotState(k-1).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from common import lip
from common.messages import LEFT, RIGHT, Phase, Reference, RobotState


@dataclass
class ScriptedConfig:
    t_ssp: float = 0.25  # DESIGN section 7
    t_dsp: float = 0.075
    z_cl: float = 0.06
    lip_height: float = 0.58
    g: float = 9.81
    mass: float = 15.8
    step_width: float = 0.252  # lateral distance between feet on the P2 orbit (hip spacing)
    lateral_gain: float = 1.0  # deadbeat correction on the lateral DCM error (0 = paper rule)
    sagittal_feedback: bool = True  # robot foothold from its measured state (else the ref's)
    t_stand: float = 0.5
    t_init: float = 0.5
    walk: bool = True  # False: stand still forever (DSP)
    # speed profile: (time [s], speed [m/s]) breakpoints, linear in between, measured from
    # the first step; constant after the last one
    profile: list[tuple[float, float]] = field(default_factory=lambda: [(0.0, 0.0)])
    freeze_foothold_s: float = 0.85  # the foothold stops moving after this progress
    # Outer position loop (what a pilot does by eye): the robot's footholds aim at the orbit
    # of the profile's speed plus position_gain x (reference CoM x - robot CoM x), clipped;
    # keeps the robot with the reference instead of drifting with foot-placement errors.
    position_gain: float = 0.5  # 1/s
    max_speed_correction: float = 0.1  # m/s
    # Step timing like a pilot's: each step's real T_SSP is t_ssp (1 + U(-j, j)); the
    # Reference reports the previous step's T_SSP as its estimate (what adaptive step timing
    # predicts), so s and the phase end disagree and touchdowns come early or late.
    t_ssp_jitter: float = 0.0
    seed: int = 0


@dataclass
class _Plane:
    """One plane of the reference H-LIP: state relative to its stance foot."""

    x: float = 0.0
    xd: float = 0.0


class ScriptedReference:
    def __init__(self, cfg: ScriptedConfig, robot0: RobotState) -> None:
        self.cfg = cfg
        self.omega = lip.lip_omega(cfg.g, cfg.lip_height)
        self.step_index = 0
        self.stance = LEFT
        self.phase = Phase.DSP
        self.t_phase = 0.0  # time in the current phase
        self.mode = "stand"  # stand -> init -> walk
        self.t_walk0 = 0.0
        feet = robot0.foot_pos
        self.ground_z = float(0.5 * (feet[0, 2] + feet[1, 2]))
        self.stance_foot = feet[LEFT, :2].copy()  # robot's stance foot of the current step
        mid = 0.5 * (feet[0, :2] + feet[1, :2])
        self.stand_xy = np.array(robot0.com_pos[:2])
        self.stand_xy[1] = mid[1]
        self.sag = _Plane()
        self.lat = _Plane()
        self.foothold = feet[RIGHT, :2].copy()
        self.speed = 0.0
        self.x_star = (0.0, 0.0)
        self.x_star_robot = (0.0, 0.0)
        # the reference H-LIP's own sagittal stance foot (world x): the desired CoM x is
        # anchored to it, not to the robot's measured foot (which would let foot-placement
        # errors feed back into the reference and drift)
        self.ref_foot_x = float(self.stance_foot[0])
        # initiation: lateral Hermite from the current CoM to the P2 orbit's SSP start
        y_star, yd_star = lip.p2_orbit(
            self.omega, cfg.t_ssp, cfg.t_dsp, cfg.step_width, stance_side=LEFT
        )
        self._y_start = (y_star, -yd_star)  # SSP start = time-mirror of the pre-impact state
        self._init_from = (float(self.stand_xy[1] - self.stance_foot[1]), 0.0)
        self._init_x = float(self.stand_xy[0] - self.stance_foot[0])
        self.t_ssp_step = cfg.t_ssp  # this step's real single-support time
        self.t_ssp_est = cfg.t_ssp  # what the Reference reports (previous step's)
        self._rng = np.random.default_rng(cfg.seed)

    # -- speed profile ------------------------------------------------------------------
    def speed_at(self, t_walk: float) -> float:
        prof = self.cfg.profile
        if t_walk <= prof[0][0]:
            return prof[0][1]
        for (t0, v0), (t1, v1) in itertools.pairwise(prof):
            if t_walk <= t1:
                return v0 + (v1 - v0) * (t_walk - t0) / max(t1 - t0, 1e-9)
        return prof[-1][1]

    def _orbit(self, v: float) -> tuple[float, float]:
        c = self.cfg
        x_h = lip.p1_xh_for_speed(v, self.omega, self.t_ssp_step, c.t_dsp)
        return lip.p1_target_hlip(x_h, self.omega, self.t_ssp_step, c.t_dsp)

    # -- one tick -----------------------------------------------------------------------
    def step(self, tick: int, robot: RobotState | None) -> Reference:
        """Reference(tick) from RobotState(tick - 1) (None at tick 0: the initial state)."""
        c = self.cfg
        dt = 0.001
        t = tick * dt
        w = self.omega
        if self.mode == "stand":
            if c.walk and t >= c.t_stand:
                self.mode = "init"
                self.t_phase = 0.0
            return self._make(tick, t, self._stand_ref())
        if self.mode == "init":
            self.t_phase += dt
            T = c.t_init
            if self.t_phase >= T:
                self.mode = "walk"
                self.t_walk0 = t
                self.phase = Phase.SSP
                self.t_phase = 0.0
                self.step_index = 1
                self.stance = LEFT
                self.sag = _Plane(self._init_x, 0.0)
                self.ref_foot_x = float(self.stance_foot[0])
                self.lat = _Plane(*self._y_start)
                if robot is not None:
                    self.stance_foot = robot.foot_pos[LEFT, :2].copy()
            else:
                y, yd, ydd = _hermite(self._init_from, self._y_start, self.t_phase, T)
                pos = (self.ref_foot_x + self._init_x, self.stance_foot[1] + y)
                return self._make(
                    tick,
                    t,
                    dict(
                        phase=Phase.DSP,
                        com=pos,
                        vel=(0.0, yd),
                        ff=(0.0, c.mass * ydd),
                        foothold=self.foothold,
                    ),
                )
        # -- walking: advance the reference H-LIP by one tick -----------------------------
        self.t_phase += dt
        v = self.speed_at(t - self.t_walk0)
        self.speed = v
        self.x_star = self._orbit(v)
        v_robot = v
        if robot is not None:
            ref_x = self.ref_foot_x + self.sag.x
            corr = c.position_gain * (ref_x - float(robot.com_pos[0]))
            v_robot += min(max(corr, -c.max_speed_correction), c.max_speed_correction)
        self.x_star_robot = self._orbit(v_robot)
        if self.phase == Phase.SSP:
            if self.t_phase >= self.t_ssp_step - 1e-9:
                self.phase = Phase.DSP  # Eq. 2a: identity reset
                self.t_phase = 0.0
            else:
                self.sag.x, self.sag.xd = lip.ssp_flow(self.sag.x, self.sag.xd, w, dt)
                self.lat.x, self.lat.xd = lip.ssp_flow(self.lat.x, self.lat.xd, w, dt)
                if robot is not None:
                    self._update_foothold(robot)
        if self.phase == Phase.DSP and self.t_phase > 0.0:
            if self.t_phase >= c.t_dsp - 1e-9:
                self._new_step(robot)
            else:
                self.sag.x, self.sag.xd = lip.dsp_flow(self.sag.x, self.sag.xd, dt)
                self.lat.x, self.lat.xd = lip.dsp_flow(self.lat.x, self.lat.xd, dt)
        ssp = self.phase == Phase.SSP
        m_w2 = c.mass * w * w
        com = (self.ref_foot_x + self.sag.x, self.stance_foot[1] + self.lat.x)
        return self._make(
            tick,
            t,
            dict(
                phase=self.phase,
                com=com,
                vel=(self.sag.xd, self.lat.xd),
                ff=(m_w2 * self.sag.x, m_w2 * self.lat.x) if ssp else (0.0, 0.0),
                foothold=self.foothold,
            ),
        )

    def _update_foothold(self, robot: RobotState) -> None:
        """Robot foothold from its measured state predicted to the end of SSP (Eq. 3a, 6)."""
        c = self.cfg
        s = self.t_phase / self.t_ssp_step
        if s > c.freeze_foothold_s:
            return
        w = self.omega
        t_rem = max(self.t_ssp_step - self.t_phase, 0.0)
        rel = robot.com_pos[:2] - self.stance_foot
        x_m, xd_m = lip.ssp_flow(float(rel[0]), float(robot.com_vel[0]), w, t_rem)
        y_m, yd_m = lip.ssp_flow(float(rel[1]), float(robot.com_vel[1]), w, t_rem)
        x_s, xd_s = self.x_star_robot
        if c.sagittal_feedback:
            u_x = lip.deadbeat_step(x_m, xd_m, x_s, xd_s, w, self.t_ssp_step, c.t_dsp)  # Eq. 6
        else:
            u_x = self._ref_step_x()
        u_y = lip.p2_step(
            y_m, yd_m, self.stance, w, self.t_ssp_step, c.t_dsp, c.step_width, c.lateral_gain
        )
        self.foothold = self.stance_foot + np.array([u_x, u_y])

    def _ref_step_x(self) -> float:
        c = self.cfg
        t_rem = max(self.t_ssp_step - self.t_phase, 0.0)
        x_m, xd_m = lip.ssp_flow(self.sag.x, self.sag.xd, self.omega, t_rem)
        return lip.deadbeat_step(x_m, xd_m, *self.x_star, self.omega, self.t_ssp_step, c.t_dsp)

    def _new_step(self, robot: RobotState | None) -> None:
        """End of DSP: the reference H-LIP steps (Eq. 2b) with its own deadbeat step."""
        c = self.cfg
        w = self.omega
        self.t_ssp_est = self.t_ssp_step
        if c.t_ssp_jitter > 0.0:
            self.t_ssp_step = c.t_ssp * (1.0 + self._rng.uniform(-c.t_ssp_jitter, c.t_ssp_jitter))
        # the reference H-LIP's own step, from its pre-impact state (end of the SSP)
        x_pre = self.sag.x - self.sag.xd * c.t_dsp
        u_x = lip.deadbeat_step(x_pre, self.sag.xd, *self.x_star, w, self.t_ssp_step, c.t_dsp)
        y_pre = self.lat.x - self.lat.xd * c.t_dsp
        u_y = lip.p2_step(
            y_pre, self.lat.xd, self.stance, w, self.t_ssp_step, c.t_dsp, c.step_width
        )
        self.sag.x, self.sag.xd = lip.reset_d2s(self.sag.x, self.sag.xd, u_x)  # Eq. 2b
        self.ref_foot_x += u_x
        self.lat.x, self.lat.xd = lip.reset_d2s(self.lat.x, self.lat.xd, u_y)
        self.stance = RIGHT if self.stance == LEFT else LEFT
        # the robot's new stance foot is where its swing foot is now (measured)
        if robot is not None:
            self.stance_foot = robot.foot_pos[self.stance, :2].copy()
        else:
            self.stance_foot = self.foothold.copy()
        self.foothold = self.stance_foot + np.array([u_x, u_y])
        self.phase = Phase.SSP
        self.t_phase = 0.0
        self.step_index += 1

    # -- messages -----------------------------------------------------------------------
    def _stand_ref(self) -> dict:
        return dict(
            phase=Phase.DSP,
            com=(self.stand_xy[0], self.stand_xy[1]),
            vel=(0.0, 0.0),
            ff=(0.0, 0.0),
            foothold=self.foothold,
        )

    def _make(self, tick: int, t: float, r: dict) -> Reference:
        c = self.cfg
        phase = r["phase"]
        T = self.t_ssp_est if phase == Phase.SSP else c.t_dsp
        s = min(self.t_phase / T, 1.0) if self.mode == "walk" else 0.0
        ref = Reference(
            tick=tick,
            t=t,
            phase=phase,
            stance=self.stance,
            s=s,
            step_index=self.step_index,
            hwr_state=np.array([self.sag.x, self.sag.xd]),
            hwr_target=np.array(self.x_star),
            com_pos=np.array([r["com"][0], r["com"][1], self.ground_z + c.lip_height]),
            com_vel=np.array([r["vel"][0], r["vel"][1], 0.0]),
            cop=self.stance_foot.copy(),
            force_ff=np.array(r["ff"], dtype=float),
            torso_rpy=np.zeros(3),
            foothold=np.array(r["foothold"], dtype=float),
            t_ssp=self.t_ssp_est,
            t_dsp=c.t_dsp,
            z_cl=c.z_cl,
        )
        return ref

    def dcm_local(self) -> tuple[float, float]:
        """The reference H-LIP's DCM relative to its stance foot (x, y) [m]."""
        w = self.omega
        return lip.dcm(self.sag.x, self.sag.xd, w), lip.dcm(self.lat.x, self.lat.xd, w)


def _hermite(a: tuple[float, float], b: tuple[float, float], t: float, T: float):
    """Cubic Hermite from (pos, vel) a at 0 to b at T: (pos, vel, acc) at t."""
    s = min(max(t / T, 0.0), 1.0)
    p0, v0 = a[0], a[1] * T
    p1, v1 = b[0], b[1] * T
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    pos = h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    vel = (d00 * p0 + d10 * v0 + d01 * p1 + d11 * v1) / T
    e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
    acc = (e00 * p0 + e10 * v0 + e01 * p1 + e11 * v1) / (T * T)
    return pos, vel, acc


__all__ = ["ScriptedConfig", "ScriptedReference", "math"]
