"""The reference generator's pure core: HumanState + RobotState -> Reference, HapticCommand.

One ``step`` per tick, no I/O and no clock: the caller passes the tick and its time.
Pieces: phase.py (pilot phase and step events), step_timing.py (Eq. 14 fit), hwr.py
(Algorithm 1), scaling.py, bilateral.py, foothold.py. The frontal reference is the
pilot's own lateral motion; when the pilot is stale (or a standstill is requested) an
autonomous frontal H-LIP takes over and both planes are brought to rest.
"""

from __future__ import annotations

import math

import numpy as np

from common import lip
from common.messages import (
    LEFT,
    HapticCommand,
    HapticFlags,
    HumanState,
    Phase,
    Reference,
    ReferenceFlags,
    RobotState,
)

from .bilateral import BilateralLaw, saturate
from .config import DspHoldConfig, ReferenceConfig
from .engagement import DISENGAGING, Engagement
from .foothold import DspSpeedRatio, lateral_step, sagittal_step
from .frontal_model import FrontalModel
from .hwr import HumanWalkingReference
from .output import ReferenceOutput
from .phase import D2S, NONE, S2D, HumanPhaseDetector
from .scaling import Scaling
from .standby import Standby
from .step_timing import StepTimeFit
from .support import SupportPolygon, foot_points, foot_yaw, inside


class ReferenceCore:
    def __init__(self, cfg: ReferenceConfig) -> None:
        self.cfg = cfg
        self.dt = cfg.timing.dt
        hu, rm = cfg.human, cfg.robot_model
        self.omega_h = cfg.omega_human
        self.omega_r = cfg.omega_robot
        pc = cfg.phase
        self.swing_on_z = hu.swing_on_z if pc.swing_on_z is None else pc.swing_on_z
        self.contact_z = hu.contact_z if pc.contact_z is None else pc.contact_z
        fc = cfg.foothold
        self.max_step = rm.max_step if fc.max_step is None else fc.max_step
        self.width_limits = rm.foot_width_limits(fc.min_width, fc.max_width)
        self.dsp_ratio = DspSpeedRatio(fc.dsp_ratio_window, fc.dsp_ratio_bounds,
                                       fc.dsp_ratio_min_speed, fc.dsp_ratio_max_s)  # fmt: skip
        # What the thresholded detector sees of the nominal gait (Eq. 14 swing).
        self.nominal_ssp, self.nominal_dsp = lip.detected_gait(
            cfg.gait.t_ssp, cfg.gait.t_dsp, cfg.gait.z_cl, self.swing_on_z, self.contact_z
        )
        self.scaling = Scaling(
            hu.lip_height, self.omega_h, rm.lip_height, self.omega_r, cfg.scaling.velocity
        )
        self.law = BilateralLaw(
            hu.mass, hu.lip_height, self.omega_h, rm.mass, rm.lip_height, self.omega_r
        )
        st = cfg.step_timing
        self.fit = StepTimeFit(
            pc.ground_z,
            cfg.gait.t_ssp,
            cfg.gait.z_cl,
            max_samples=st.max_samples,
            lm_iterations=st.lm_iterations,
            lm_lambda0=st.lm_lambda0,
            prior_weight_t=st.prior_weight_t,
            prior_weight_z=st.prior_weight_z,
            t_ssp_bounds=(st.t_ssp_min, st.t_ssp_max),
            z_cl_bounds=(st.z_cl_min, st.z_cl_max),
        )
        self.detector = HumanPhaseDetector(self.swing_on_z, self.contact_z, pc.ground_z)
        dh = cfg.dsp_hold
        _check_dsp_hold(dh)
        self.hwr = HumanWalkingReference(
            self.omega_h, self.nominal_ssp, self.nominal_dsp, dh.cop_heel_x, dh.cop_toe_x
        )
        self.frontal = FrontalModel()
        self.engagement = Engagement(cfg.engage)
        self.standby = Standby()
        self._constants()
        self.n_out = 0  # messages produced (the seq of both outputs; survives reset())
        self.nonfinite = 0  # ticks whose result was not finite (held the last Reference)
        self.last_valid: Reference | None = None
        self.holding = False
        self.reset()

    def _constants(self) -> None:
        """What the tick needs of the config, looked up (and multiplied out) once."""
        cfg, hu, rm, bl = self.cfg, self.cfg.human, self.cfg.robot_model, self.cfg.bilateral
        sc = self.scaling
        self.stale_timeout = cfg.standstill.stale_timeout_s
        self.default_origin = (cfg.scaling.origin_x, cfg.scaling.origin_y)
        self.lip_force_h = hu.mass * self.omega_h**2  # m_H w_H^2: F = this (y - p) (Eq. 1)
        self.lip_force_r = rm.mass * self.omega_r**2
        # the CoP the nominal (scaled) force implies: p = c - F h_R / (m_R g)
        self.k_cop = rm.lip_height / (rm.mass * cfg.g)
        self.to_human = (sc.h_h * sc.omega_h) / (sc.h_r * sc.omega_r)  # robot -> pilot velocity
        self.haptic_gain_x = bl.haptic_sign_x * bl.haptic_gain_sagittal
        self.haptic_gain_y = bl.haptic_sign_y * bl.haptic_gain_frontal
        self.haptic_limits = np.array([bl.haptic_limit_x, bl.haptic_limit_y])
        self.haptic_limits.flags.writeable = False  # one array for every HapticCommand

    # -- life cycle -----------------------------------------------------------------------
    def reset(self) -> None:
        cfg = self.cfg
        self.detector.reset()
        self.hwr.reset()
        self.hwr.t_ssp, self.hwr.t_dsp = self.nominal_ssp, self.nominal_dsp
        self.frontal.active = False
        self.t_ssp_est = self.nominal_ssp  # detected SSP duration, current step
        self.t_ssp_prior = self.nominal_ssp  # last step's measured SSP duration
        self.t_dsp_est = self.nominal_dsp
        self.swing_z_prior = (cfg.gait.t_ssp, cfg.gait.z_cl)  # last step's Eq. 14 fit
        self.z_cl_est = cfg.gait.z_cl
        self._robot_ok = False
        self.human: HumanState | None = None
        self.human_t = -math.inf
        self.robot: RobotState | None = None
        self.robot_t = -math.inf
        # the latest messages' vectors as floats, read once per message
        self._h_com = self._h_vel = self._h_feet = None
        self._r_com = self._r_vel = self._r_feet = None
        self.origin: tuple[float, float] | None = (
            None if cfg.scaling.origin_from_robot else (cfg.scaling.origin_x, cfg.scaling.origin_y)
        )
        self.stale = False
        self.standstill_requested = False
        self.autonomous = False
        self.blend_left = 0.0
        self.ramp_left = 0.0
        self.blend_s = cfg.standstill.resume_blend_s  # length of the blend / ramp under way
        self.ramp_s = cfg.standstill.resume_ramp_s
        self.prev_y: tuple[float, float] | None = None  # last frontal output (pilot frame)
        self.pilot_jumps = 0
        self.jump_event = False
        self.blend_dy = 0.0
        self.blend_dyd = 0.0
        self.swing_ticks = 0
        self.dsp_valid = False
        self.y_hold: tuple[float, float] | None = None  # held lateral CoM (robot world, y, yd)
        self._y_hold_target: tuple[float, tuple[float, float]] = (0.0, (0.0, 0.0))
        self.x_hold: tuple[float, float] | None = None  # held sagittal CoM (robot world, x, xd)
        self.support: SupportPolygon | None = None  # the held DSP's polygon (robot world)
        self.hold_cop: tuple[float, float] | None = None  # its CoP this tick (robot world)
        self.foothold = (0.0, 0.0)  # next touchdown (world x, y)
        self.foothold_set = False
        self.last_tick = -1
        self.capture = False  # the robot steps on its own until at rest (capture_outside)

    def request_standstill(self, on: bool) -> None:
        self.standstill_requested = on

    # -- the tick ---------------------------------------------------------------------------
    def step(
        self, human: HumanState | None, robot: RobotState | None, tick: int, t: float
    ) -> ReferenceOutput:
        """One tick. ``t`` ages the inputs (the caller's clock); the outputs are stamped
        ``tick`` and ``tick * dt``, the robot's time (docs/architecture.md, "Time")."""
        fresh = human is not None
        if fresh:
            self.human, self.human_t = human, t
            self._h_com = human.com_pos.tolist()
            self._h_vel = human.com_vel.tolist()
            self._h_feet = human.foot_pos.tolist()
        if robot is not None:
            self.robot, self.robot_t = robot, t
            self._r_com = robot.com_pos.tolist()
            self._r_vel = robot.com_vel.tolist()
            self._r_feet = robot.foot_pos.tolist()
            if self.origin is None:
                self.origin = (self._r_com[0], self._r_com[1])
        eng = self.engagement
        events: list[tuple[str, dict]] = []
        if not eng.coupled:
            if not self._couple_now(fresh, t):
                return self.standby.output(self, tick, t)
            events.append(("engage", {"state": eng.state, "pilot_vel": self._h_vel}))
        out = self._walk(fresh, tick, t, events)
        if eng.state == DISENGAGING and out.reference.flags & ReferenceFlags.STANDSTILL:
            eng.at_rest()
            self.standby.hold_at(self._standing_point(out.reference.com_pos))
            out.events.append(("engage", {"state": eng.state}))
        return out

    def _walk(self, fresh: bool, tick: int, t: float, events: list) -> ReferenceOutput:
        """Coupled: Algorithm 1 from the pilot (or the autonomous standstill)."""
        cfg = self.cfg
        h = self.human
        stale_now = h is None or (t - self.human_t) > self.stale_timeout
        robot_ok = self.robot is not None and (t - self.robot_t) <= self.stale_timeout
        self._robot_ok = robot_ok
        if stale_now and not self.stale and h is not None:
            events.append(("pilot_stale", {"age_s": t - self.human_t}))
        if not stale_now and self.stale:
            events.append(("pilot_resumed", {"standstill": self.autonomous}))
        self.stale = stale_now and h is not None
        if (
            self.cfg.dsp_hold.capture_outside is not None
            and self.hwr.holding
            and not self.autonomous
            and robot_ok
            and self.cfg.dsp_hold.cop_bound == "polygon"
            and self._dcm_outside() > self.cfg.dsp_hold.capture_outside
        ):
            self.capture = True
            events.append(("info", {"capture_step": True}))
        want_autonomous = (
            self.capture
            or self.stale
            or self.standstill_requested
            or h is None
            or self.engagement.state == DISENGAGING
        )

        # -- phase: the pilot's feet, or our own clock while autonomous ------------------
        upd = None
        if fresh:
            upd = self._detect()
        if want_autonomous and not self.autonomous:
            self._enter_autonomous()
        transition, stance = NONE, self.hwr.stance
        if self.autonomous:
            if not want_autonomous and self.hwr.phase == Phase.DSP:
                self._leave_autonomous()
                if self.detector.phase == Phase.SSP:  # the pilot is already mid-step
                    transition, stance = D2S, self.detector.stance
            else:
                transition, stance = self._autonomous_phase()
        elif upd is not None and upd.transition != NONE:
            transition, stance = upd.transition, upd.stance

        # -- step timing (Eq. 14 fit) and the HWR's duration estimates ---------------------
        hwr = self.hwr
        if transition == S2D:
            measured = hwr.t + self.dt
            self.dsp_valid = not self.autonomous  # a pilot touchdown: its DSP can be timed
            if not self.autonomous:
                self.t_ssp_prior = min(
                    max(measured, cfg.step_timing.t_ssp_min), cfg.step_timing.t_ssp_max
                )
                if self.fit.fit is not None:
                    self.swing_z_prior = (self.fit.fit.t_ssp, self.fit.fit.z_cl)
        elif transition == D2S:
            # a held DSP (the pilot lingered) is not the walking DSP Eq. 6 plans with:
            # it would make the next steps plan for a coasting DSP that is then held
            if self.dsp_valid and not hwr.holding:
                measured = hwr.t + self.dt
                a = cfg.step_timing.dsp_filter
                self.t_dsp_est = (1.0 - a) * self.t_dsp_est + a * measured
            z_swing = self._h_feet[1 - stance][2] if h is not None else self.swing_on_z
            self.fit.begin(z_swing, *self.swing_z_prior)
            self.swing_ticks = 0
            if not self.autonomous:
                self.t_ssp_est = self.t_ssp_prior
        if (hwr.phase == Phase.SSP and transition == NONE) or transition == D2S:
            self._update_fit(h, fresh, stance, transition)
        hwr.t_ssp, hwr.t_dsp = self.t_ssp_est, self.t_dsp_est
        # a piloted DSP that outlasts the T_DSP Eq. 6 planned with is held (the autonomous
        # standstill has its own rest logic)
        hold = cfg.dsp_hold
        hwr.hold_after = (
            self.t_dsp_est + hold.margin_s if hold.enabled and not self.autonomous else math.inf
        )
        if (
            hold.early
            and hold.enabled
            and hold.cop_bound == "polygon"
            and not self.autonomous
            and robot_ok
            and hwr.phase == Phase.DSP
            and transition == NONE
            and not hwr.holding
            and hwr.t + self.dt >= hold.early_min_s
            and self._dcm_leaving_support()
        ):
            hwr.hold_after = hwr.t  # held from this tick on

        # -- Algorithm 1 ---------------------------------------------------------------------
        x_h = 0.0 if self.autonomous or h is None else self._h_com[0]
        if self.ramp_left > 0.0:  # back from a standstill: the lean ramps in, no 2-step sprint
            x_h *= 1.0 - self.ramp_left / self.ramp_s
            self.ramp_left = max(0.0, self.ramp_left - self.dt)
        ev = hwr.step(transition, stance, self.dt, x_h)
        if ev is not None:
            events.append(
                (
                    ev.kind,
                    {
                        "step_index": ev.step_index,
                        "stance": ev.stance,
                        "step_length": ev.step_length,
                        "t_ssp": self.t_ssp_est,
                        "z_cl": self.z_cl_est,
                        "autonomous": self.autonomous,
                    },
                )
            )

        # -- frontal: the pilot's own lateral motion (or the autonomous model) --------------
        y_h, yd_h, f_h_y, width_h = self._frontal(h, transition, stance)
        if self.jump_event:
            self.jump_event = False
            events.append(("info", {"pilot_jump": True, "jumps": self.pilot_jumps}))

        # -- scaling, bilateral law, foothold -----------------------------------------------
        at_rest = self.autonomous and hwr.phase == Phase.DSP and self._at_rest()
        stamp = tick * self.dt  # the robot's time, whatever clock ages the inputs
        out = self._outputs(tick, stamp, y_h, yd_h, f_h_y, width_h, robot_ok, transition, at_rest)
        if at_rest and self.capture:
            self.capture = False
        if out.events:
            events += out.events
        out.events = events
        self.last_tick = tick
        return out

    # -- engagement ---------------------------------------------------------------------------
    def engage(self, on: bool = True) -> str:
        """An operator's engage (True) or disengage (False); returns the new state."""
        return self.engagement.request(on)

    def _detect(self):
        feet = self._h_feet
        return self.detector.update(feet[0][2], feet[1][2])

    def _couple_now(self, fresh: bool, t: float) -> bool:
        """Uncoupled tick: watch the pilot; couple it to the robot if now is a safe moment."""
        eng = self.engagement
        if fresh:
            self._detect()
        h = self.human
        pilot_fresh = h is not None and (t - self.human_t) <= self.stale_timeout
        robot_known = self.robot is not None and (t - self.robot_t) <= self.stale_timeout
        eng.watch(pilot_fresh and self.detector.phase == Phase.DSP, self.dt)
        if h is None or not eng.safe_to_couple(pilot_fresh, robot_known, self._h_vel):
            return False
        self._couple()
        eng.coupled_now()
        return True

    def _couple(self) -> None:
        """Start walking from where the robot stands: the HWR at rest over its stance (as at
        a lockstep start), the origin on the robot's CoM with the pilot's lateral offset
        taken out, the pilot's lean ramped in and its lateral velocity blended in."""
        kept = (
            self.human, self.human_t, self._h_com, self._h_vel, self._h_feet,
            self.robot, self.robot_t, self._r_com, self._r_vel, self._r_feet,
        )  # fmt: skip
        step_index, stance = self.hwr.step_index, self.detector.stance
        self.reset()
        (
            self.human, self.human_t, self._h_com, self._h_vel, self._h_feet,
            self.robot, self.robot_t, self._r_com, self._r_vel, self._r_feet,
        ) = kept  # fmt: skip
        self.hwr.step_index = step_index  # step indices stay new for the controller
        self.hwr.stance = stance
        if self.robot is not None:
            self.origin = (self._r_com[0], self._r_com[1] - self.scaling.pos(self._h_com[1]))
        ec = self.cfg.engage
        self.ramp_left = ec.ramp_s  # the standstill's resume ramp, with its own length
        self.ramp_s = ec.ramp_s
        if ec.blend_s > 0.0:
            self.blend_dy, self.blend_dyd = 0.0, -self._h_vel[1]
            self.blend_left = self.blend_s = ec.blend_s
            self.prev_y = (self._h_com[1], 0.0)

    # -- pieces ---------------------------------------------------------------------------------
    def _update_fit(self, h: HumanState | None, fresh: bool, stance: int, transition: int) -> None:
        st = self.cfg.step_timing
        if self.autonomous or not fresh or h is None:
            return
        t_phase = 0.0 if transition == D2S else self.hwr.t + self.dt
        self.fit.add(t_phase, self._h_feet[1 - stance][2])
        self.swing_ticks += 1
        if self.fit.n >= st.min_samples and self.swing_ticks % st.refit_every == 0:
            fit = self.fit.refit()
            if fit is not None:
                touchdown = self.fit.predicted_touchdown(self.contact_z)
                if touchdown is not None and math.isfinite(touchdown):
                    self.t_ssp_est = min(max(touchdown, st.t_ssp_min), st.t_ssp_max)
                self.z_cl_est = fit.z_cl
        # the SSP lasts at least as long as it has so far
        self.t_ssp_est = max(self.t_ssp_est, t_phase + self.dt)

    def _enter_autonomous(self) -> None:
        self.autonomous = True
        h, hwr, cfg = self.human, self.hwr, self.cfg
        fc = cfg.foothold
        limits = self.width_limits
        st = hwr.stance
        width_h = cfg.human.foot_width
        if h is not None:
            width_h = abs(float(h.foot_pos[0, 1] - h.foot_pos[1, 1])) or width_h
        robot = self.robot if self._robot_ok else None
        if robot is not None:  # the robot's own frontal H-LIP, from its measured state
            width = cfg.robot_model.foot_width if fc.width_source == "robot" else width_h
            if fc.width_source != "robot":
                width *= self.scaling.length
            self.frontal.start(
                self.omega_r,
                True,
                float(robot.com_pos[1]),
                float(robot.com_vel[1]),
                float(robot.foot_pos[st, 1]),
                float(robot.foot_pos[1 - st, 1]),
                hwr.phase,
                min(max(width, self.width_limits[0]), self.width_limits[1]),
                limits,
            )
        elif h is not None:  # the pilot's, in the HMI frame (an exact model)
            self.frontal.start(
                self.omega_h,
                False,
                float(h.com_pos[1]),
                float(h.com_vel[1]),
                float(h.foot_pos[st, 1]),
                float(h.foot_pos[1 - st, 1]),
                hwr.phase,
                width_h,
                (limits[0] / self.scaling.length, limits[1] / self.scaling.length),
            )
        else:
            self.frontal.start(
                self.omega_h, False, 0.0, 0.0, 0.0, 0.0, hwr.phase, width_h, (0.0, 1.0)
            )
        self.width_h = width_h
        if self._can_settle_in_place(robot):
            # the pilot stood (or paused) and went quiet: nothing to bring to rest, so no
            # footfalls (stepping without pilot data only to stop a moving robot)
            hwr.xd = hwr.xd_plus = 0.0
            hwr.holding = False  # at rest: Eq. 3b keeps it there (a held DSP would move it)
            self.frontal.settle_now()
        # Whole ticks, so the autonomous phases last exactly what the plans assume and
        # the deadbeat (sagittal) and the two-step plan (frontal) land exactly at rest.
        dt = self.dt
        ssp_ticks = round(self.t_ssp_est / dt)
        if hwr.phase == Phase.SSP:  # mid-step: this SSP lasts at least as long as it has
            ssp_ticks = max(ssp_ticks, round(hwr.t / dt) + 1)
        self.t_ssp_est = ssp_ticks * dt
        self.t_dsp_est = max(round(self.t_dsp_est / dt), 1) * dt
        if hwr.phase == Phase.SSP:
            hwr.t_ssp, hwr.t_dsp = self.t_ssp_est, self.t_dsp_est

    def _can_settle_in_place(self, robot: RobotState | None) -> bool:
        v = self.cfg.standstill.settle_in_place_speed
        if self.hwr.phase != Phase.DSP or abs(self.hwr.xd) > v:
            return False
        return robot is None or abs(float(robot.com_vel[1])) <= v

    def _leave_autonomous(self) -> None:
        self.autonomous = False
        self.dsp_valid = False
        h = self.human
        if h is not None and self.frontal.active:
            y_eq, yd_eq, _ = self._frontal_model_output()
            self.blend_dy = y_eq - float(h.com_pos[1])
            self.blend_dyd = yd_eq - float(h.com_vel[1])
            self.blend_left = self.blend_s = self.cfg.standstill.resume_blend_s
        self.ramp_left = self.ramp_s = self.cfg.standstill.resume_ramp_s
        self.frontal.active = False

    def _at_rest(self) -> bool:
        tol = self.cfg.standstill.rest_tolerance
        return abs(self.hwr.xd) < tol and (not self.frontal.active or self.frontal.settled)

    def _frontal_model_output(self) -> tuple[float, float, float]:
        """The autonomous frontal model as pilot-frame (y, yd, F) (scaled back, if robot)."""
        fm = self.frontal
        ssp = self.hwr.phase == Phase.SSP and not fm.settled
        if not fm.robot_frame:
            f = self.lip_force_h * fm.y if ssp else 0.0
            return fm.world_y, fm.yd, f
        sc = self.scaling
        oy = self.origin[1] if self.origin is not None else self.cfg.scaling.origin_y
        f_r = self.lip_force_r * fm.y if ssp else 0.0
        return (fm.world_y - oy) / sc.length, fm.yd / sc.velocity, f_r / self.law.force_scale

    def _autonomous_phase(self) -> tuple[int, int]:
        hwr = self.hwr
        half = 0.5 * self.dt
        if hwr.phase == Phase.SSP:
            if hwr.t + self.dt >= self.t_ssp_est - half:
                return S2D, 1 - hwr.stance
        elif not self._at_rest() and hwr.t + self.dt >= self.t_dsp_est - half:
            return D2S, hwr.stance  # the newest foot (the DSP stance) carries the SSP
        return NONE, hwr.stance

    def _frontal(self, h: HumanState | None, transition: int, stance: int):
        hwr = self.hwr
        if self.frontal.active:
            fm = self.frontal
            fm.tick(hwr.phase, transition, self.dt)
            if transition == D2S and fm.robot_frame and self._robot_ok:
                # re-start each SSP from the robot as measured: plans stay closed loop
                feet = self._r_feet
                fm.reset_state(self._r_com[1], self._r_vel[1], feet[hwr.stance][1], hwr.phase)
                fm.other_y = feet[1 - hwr.stance][1]
            if hwr.phase == Phase.SSP:
                fm.plan(hwr.stance, self.t_ssp_est - hwr.t, self.t_ssp_est, self.t_dsp_est)
            y_eq, yd_eq, f_eq = self._frontal_model_output()
            self.prev_y = None  # the resume blend takes over from here
            self.y_hold = self.x_hold = self.support = None
            return y_eq, yd_eq, f_eq, self.width_h
        if h is None:
            return 0.0, 0.0, 0.0, self.cfg.human.foot_width
        feet = self._h_feet
        width = abs(feet[0][1] - feet[1][1])
        if hwr.holding and self._robot_ok and self.prev_y is not None:
            return (*self._frontal_hold(), width)
        y_h, yd_h = self._h_com[1], self._h_vel[1]
        if self.cfg.bilateral.frontal_force_source == "force_plate":
            f_h = float(h.wrench[1])
        else:  # LIP: m_H w_H^2 (y_H - CoP_y)
            f_h = self.lip_force_h * (y_h - float(h.cop[1]))
        ss = self.cfg.standstill
        prev = self.prev_y
        if self.y_hold is not None and prev is not None:
            # the held DSP is over: back to the pilot, the offset blended out as after a
            # standstill
            self.y_hold = self.x_hold = self.support = None
            self.blend_dy = prev[0] - y_h
            self.blend_dyd = prev[1] - yd_h
            self.blend_left = self.blend_s = ss.resume_blend_s
        elif prev is not None and self.blend_left <= 0.0 and abs(y_h - prev[0]) > ss.pilot_jump_m:
            # no body moves this far in a tick: a glitch or a reset of the pilot's data.
            # Count it and blend from where the reference was, as after a standstill.
            self.pilot_jumps += 1
            self.blend_dy = prev[0] - y_h
            self.blend_dyd = prev[1] - yd_h
            self.blend_left = self.blend_s = ss.resume_blend_s
            self.jump_event = True
        if self.blend_left > 0.0:
            w = self.blend_left / self.blend_s
            y_h += w * self.blend_dy
            yd_h += w * self.blend_dyd
            self.blend_left = max(0.0, self.blend_left - self.dt)
        self.prev_y = (y_h, yd_h)
        return y_h, yd_h, f_h, width

    def _p2_start_dcm(self) -> float:
        """World y of the lateral DCM with which the next SSP starts on the P2 orbit the
        footholds aim for (stance = the foot that landed last; Eq. 5 orbit, omega_R)."""
        fc, st = self.cfg.foothold, self.hwr.stance
        if fc.width_source == "robot":
            width = self.cfg.robot_model.foot_width
        else:  # the scaled pilot's, as lateral_step plans the next footholds
            width = self.scaling.length * abs(self._h_feet[0][1] - self._h_feet[1][1])
        width = min(max(width, self.width_limits[0]), self.width_limits[1])
        y_star, yd_star = lip.p2_orbit(self.omega_r, self.t_ssp_est, self.t_dsp_est, width, st)
        # the symmetric orbit starts its SSP at (y*, -yd*)
        return self._r_feet[st][1] + lip.dcm(y_star, -yd_star, self.omega_r)

    def _frontal_hold(self) -> tuple[float, float, float]:
        """A held DSP, frontal: the robot's lateral CoM brought to rest where its next SSP
        starts on the P2 orbit (`_p2_start_dcm`: the weight shifted toward the foot that
        landed last), by lip.dsp_hold_flow with omega_R, the CoP inside its measured feet.

        The scaled pilot's lateral CoM is a position about the origin, not about the
        robot's feet (the robot's footholds follow its own lateral dynamics, wider than the
        scaled pilot's): held there, it pulls the robot's CoM toward a point that may be
        off its support or on the wrong side of its next stance foot, and the SSP after the
        long DSP then starts far inside the stance foot, at rest: the LIP falls outward
        faster than any step within the width limits can catch. Starts from the robot's
        measured lateral state; returned in the pilot's frame, like the scaled pilot.
        """
        sc, law = self.scaling, self.law
        oy = self.origin[1] if self.origin is not None else self.cfg.scaling.origin_y
        if self.cfg.dsp_hold.cop_bound == "polygon":
            return self._polygon_hold()
        if self.y_hold is None:  # from the robot as measured: the reference is then one
            # it can follow (its own capture), not one that has left its feet already
            self.y_hold = (self._r_com[1], self._r_vel[1])
            # the feet stay down and the gait estimates stay fixed while the DSP is held:
            # its CoP range and rest point are set once
            left, right = self._r_feet[0][1], self._r_feet[1][1]
            inset = self.cfg.dsp_hold.cop_inset_y
            lo, hi = min(left, right) + inset, max(left, right) - inset
            if lo > hi:
                lo = hi = 0.5 * (left + right)
            self._y_hold_target = (min(max(self._p2_start_dcm(), lo), hi), (lo, hi))
        rest, cop = self._y_hold_target
        y, yd, ydd = lip.dsp_hold_flow(*self.y_hold, rest, cop, self.omega_r, self.dt)
        self.y_hold = (y, yd)
        out = ((y - oy) / sc.length, yd / sc.velocity)
        self.prev_y = out
        return out[0], out[1], self.cfg.robot_model.mass * ydd / law.force_scale

    def _standing_point(self, com) -> tuple[float, float]:
        """Where the robot is held standing once it has come to rest: where it stands (its
        CoM; ``com``, the last Reference's, without a robot state), moved into its feet's
        polygon shrunk by dsp_hold.polygon_margin, toward the polygon's centre. The last
        Reference of a disengage can lie 12 cm from the robot and outside its feet (two-host
        test: the robot, standing over its front foot, fell toward it)."""
        if self.robot is None:
            return float(com[0]), float(com[1])
        point = (float(self._r_com[0]), float(self._r_com[1]))
        support = self._support_now(self.cfg.dsp_hold.polygon_margin)
        return support.rest(point) if support.ok else point

    def _support_now(self, margin: float) -> SupportPolygon:
        dh, feet, quat = self.cfg.dsp_hold, self._r_feet, self.robot.foot_quat
        pts = [
            foot_points((feet[i][0], feet[i][1]), foot_yaw(quat[i]), dh.foot_half_length)
            for i in (0, 1)
        ]
        return SupportPolygon(pts, margin)

    def _dcm_outside(self) -> float:
        """How far the robot's DCM lies outside its feet's polygon (max over edges, m)."""
        poly = self._support_now(0.0)
        if not poly.ok:
            return 0.0
        w, c, v = self.omega_r, self._r_com, self._r_vel
        xi = (c[0] + v[0] / w, c[1] + v[1] / w)
        return max(nx * xi[0] + ny * xi[1] - cc for nx, ny, cc in poly.raw)

    def _dcm_leaving_support(self) -> bool:
        """The robot's DCM is outside its feet's polygon shrunk by ``early_margin``."""
        poly = self._support_now(self.cfg.dsp_hold.early_margin)
        w, c, v = self.omega_r, self._r_com, self._r_vel
        return poly.ok and not inside(poly.shrunk, (c[0] + v[0] / w, c[1] + v[1] / w))

    def _polygon_hold(self) -> tuple[float, float, float]:
        """A held DSP, both planes together in the robot frame: the robot's CoM (x, y) is
        brought to rest by the LIP of Eq. 1 (omega_R) with one CoP p inside the support
        polygon of its two measured line feet (support.SupportPolygon, shrunk by
        ``polygon_margin``), on the ray from its DCM away from the rest point (the DCM
        moves straight to it). The rest point is the per-plane one of the box hold (the
        P1 orbit's SSP-start DCM over the landed foot, sagittal; `_p2_start_dcm`,
        frontal), moved into the polygon. The sagittal result is written back into the
        HWR (pilot scale), so the reset at lift-off (Eq. 2b) starts from it; the frontal
        one is returned in the pilot's frame, like the scaled pilot."""
        dh, hwr, sc, law = self.cfg.dsp_hold, self.hwr, self.scaling, self.law
        ox, oy = self.origin if self.origin is not None else self.default_origin
        feet = self._r_feet
        land = hwr.stance
        if self.y_hold is None:
            self.support = self._support_now(dh.polygon_margin)
            self.support.band = dh.polygon_band
            self.y_hold = (self._r_com[1], self._r_vel[1])
            if dh.polygon_start_x == "robot":
                self.x_hold = (self._r_com[0], self._r_vel[0])
            else:
                self.x_hold = (ox + sc.pos(hwr.world_x), sc.vel(hwr.xd))
            left, right = feet[0][1], feet[1][1]
            inset = dh.cop_inset_y
            lo, hi = min(left, right) + inset, max(left, right) - inset
            if lo > hi:
                lo = hi = 0.5 * (left + right)
            self._y_hold_target = (min(max(self._p2_start_dcm(), lo), hi), (lo, hi))
            w = self.omega_r
            self._stop_rest = (
                self.x_hold[0] + self.x_hold[1] / w,
                self.y_hold[0] + self.y_hold[1] / w,
            )
        poly = self.support
        w = self.omega_r
        (x, xd), (y, yd) = self.x_hold, self.y_hold
        # sagittal rest: the HWR's (its x* follows the pilot's lean), over the robot's feet
        start_dcm = sc.pos(lip.dcm(-hwr.x_star, hwr.xd_star, self.omega_h))
        xs = (feet[0][0], feet[1][0])
        rest_x = min(max(feet[land][0] + start_dcm, min(xs)), max(xs))
        rest = (rest_x, self._y_hold_target[0])
        if dh.polygon_rest == "stop":
            rest = self._stop_rest
        xi = (x + xd / w, y + yd / w)
        if poly.ok:
            rest = poly.rest(rest)
            if dh.polygon_outside == "lateral" and not inside(poly.raw, xi):
                p = poly.lateral_first_cop(xi, rest, raw=True)
            else:
                p = poly.held_cop(xi, rest)
        else:  # feet in one line (no area): the box hold's CoP, per axis
            lo, hi = self._y_hold_target[1]
            p = (2.0 * xi[0] - rest[0], min(max(2.0 * xi[1] - rest[1], lo), hi))
        self.hold_cop = p
        x1, xd1 = lip.ssp_flow(x - p[0], xd, w, self.dt)
        y1, yd1 = lip.ssp_flow(y - p[1], yd, w, self.dt)
        xdd, ydd = w * w * x1, w * w * y1
        self.x_hold, self.y_hold = (p[0] + x1, xd1), (p[1] + y1, yd1)
        # back into the HWR (pilot scale): com_x = ox + s (stance_world + x_H)
        hwr.x = (self.x_hold[0] - ox) / sc.length - hwr.stance_world
        hwr.xd = xd1 / sc.velocity
        hwr._xdd_hold = self.cfg.robot_model.mass * xdd / (law.force_scale * self.cfg.human.mass)
        out = ((self.y_hold[0] - oy) / sc.length, yd1 / sc.velocity)
        self.prev_y = out
        return out[0], out[1], self.cfg.robot_model.mass * ydd / law.force_scale

    def _outputs(self, tick, t, y_h, yd_h, f_h_y, width_h, robot_ok, transition, at_rest):
        cfg = self.cfg
        hwr, sc, law, bl = self.hwr, self.scaling, self.law, cfg.bilateral
        ox, oy = self.origin if self.origin is not None else self.default_origin
        # robot 2D LIP reference (world): scaled HWR sagittal, scaled pilot frontal
        world_x, xd = hwr.world_x, hwr.xd
        com_x = ox + sc.pos(world_x)
        com_y = oy + sc.pos(y_h)
        vx = sc.vel(xd)
        vy = sc.vel(yd_h)
        f_h_x = cfg.human.mass * hwr.xdd  # HWR horizontal force m_H xdd (Eq. 1)
        # the pilot side of the law: the HWR / pilot as DESIGN 8 writes it ("pilot"), or
        # the robot reference built from them ("reference"); equal under dcm scaling
        if bl.compare_to == "reference":
            ndcm_hx = sc.robot_ndcm(com_x - ox, vx)
            ndcm_hy = sc.robot_ndcm(com_y - oy, vy)
            xd_hx, xd_hy = vx * self.to_human, vy * self.to_human
        else:
            ndcm_hx = sc.human_ndcm(world_x, xd)
            ndcm_hy = sc.human_ndcm(y_h, yd_h)
            xd_hx, xd_hy = xd, yd_h
        flags = 0
        if not robot_ok:
            flags |= ReferenceFlags.ROBOT_STALE
            ndcm_rx = ndcm_ry = None
        else:
            r_com, r_vel = self._r_com, self._r_vel
            ndcm_rx = sc.robot_ndcm(r_com[0] - ox, r_vel[0])
            ndcm_ry = sc.robot_ndcm(r_com[1] - oy, r_vel[1])
        fx_nom = law.force_scale * f_h_x
        fy_nom = law.force_scale * f_h_y
        fx = law.robot_force(f_h_x, ndcm_hx, ndcm_rx, bl.k_sagittal)
        fy = law.robot_force(f_h_y, ndcm_hy, ndcm_ry, bl.k_frontal)

        # haptic force on the pilot: sagittal against the HWR, frontal against the pilot
        hx = hy = 0.0
        hflags = 0
        if robot_ok and not self.autonomous:
            hx = self.haptic_gain_x * law.haptic_force(self._r_vel[0], xd_hx)
            hy = self.haptic_gain_y * law.haptic_force(self._r_vel[1], xd_hy)
        if self.stale or self.human is None:
            hflags |= HapticFlags.STALE
        hx, bad_x = saturate(hx, bl.haptic_limit_x)
        hy, bad_y = saturate(hy, bl.haptic_limit_y)
        if bad_x or bad_y:
            hflags |= HapticFlags.FAULT

        foot_x, foot_y = self._foothold(robot_ok, ox, oy, width_h, transition, t)
        if self.stale:
            flags |= ReferenceFlags.PILOT_STALE
        if at_rest:
            flags |= ReferenceFlags.STANDSTILL
        phase_len = self.t_ssp_est if hwr.phase == Phase.SSP else self.t_dsp_est
        s = min(max(hwr.t / phase_len, 0.0), 1.0) if phase_len > 0 else 1.0
        values = (com_x, com_y, vx, vy, fx, fy, foot_x, foot_y, hwr.x, xd)
        if not all(map(math.isfinite, values)):  # never let a NaN reach the robot
            return self._hold_last(tick, t, at_rest)
        self.n_out += 1
        # every vector of the Reference from one array (read-only views of it)
        v = np.array(
            (
                *(hwr.x, xd),  # hwr_state
                *(hwr.x_star, hwr.xd_star),  # hwr_target
                *(com_x, com_y, cfg.robot_model.lip_height),  # com_pos
                *(vx, vy, 0.0),  # com_vel
                *(com_x - self.k_cop * fx_nom, com_y - self.k_cop * fy_nom),  # cop
                *(fx, fy),  # force_ff
                *(foot_x, foot_y),  # foothold
            )
        )
        ref = self.reference_from(v, tick, t, hwr.phase, s, flags)
        force = np.array((hx, hy))
        force.flags.writeable = False
        haptic = HapticCommand(
            seq=self.n_out, tick=tick, t=t, force=force, limits=self.haptic_limits, flags=hflags
        )
        self.last_valid = ref
        self.holding = False
        return ReferenceOutput(ref, haptic)

    def reference_from(
        self, v: np.ndarray, tick: int, t: float, phase: int, s: float, flags: int
    ) -> Reference:
        """A Reference whose vectors are read-only views of ``v``: hwr_state, hwr_target,
        com_pos, com_vel, cop, force_ff, foothold (16 values, in that order)."""
        v.flags.writeable = False
        hwr = self.hwr
        return Reference(
            seq=self.n_out,
            tick=tick,
            t=t,
            phase=phase,
            stance=hwr.stance,
            s=s,
            step_index=hwr.step_index,
            hwr_state=v[0:2],
            hwr_target=v[2:4],
            com_pos=v[4:7],
            com_vel=v[7:10],
            cop=v[10:12],
            force_ff=v[12:14],
            foothold=v[14:16],
            t_ssp=self.t_ssp_est,
            t_dsp=self.t_dsp_est,
            z_cl=self.z_cl_est,
            flags=flags,
        )

    def _hold_last(self, tick: int, t: float, at_rest: bool) -> ReferenceOutput:
        """A non-finite result (it should not happen): hold the last valid Reference,
        zero haptic force with the FAULT flag, and report it; nothing raises into a loop."""
        self.n_out += 1
        self.nonfinite += 1
        last = self.last_valid
        if last is None:  # nothing valid yet: a Reference that says so (standby's)
            ref = self.standby.output(self, tick, t).reference
        else:
            flags = last.flags & ~ReferenceFlags.STANDSTILL  # STANDSTILL is of this tick
            if at_rest:
                flags |= ReferenceFlags.STANDSTILL
            ref = last.replace(seq=self.n_out, tick=tick, t=t, flags=flags)
        haptic = HapticCommand(
            seq=self.n_out, tick=tick, t=t, limits=self.haptic_limits, flags=HapticFlags.FAULT
        )
        events = [] if self.holding else [("fault", {"reason": "non-finite reference"})]
        self.holding = True  # one event per episode, not one per tick
        return ReferenceOutput(ref, haptic, events)

    def _foothold(self, robot_ok, ox, oy, width_h, transition, t) -> tuple[float, float]:
        """Next swing-foot touchdown (world x, y); planned in SSP, held in DSP."""
        hwr, sc, fc = self.hwr, self.scaling, self.cfg.foothold
        if robot_ok and transition:
            self.dsp_ratio.observe(transition, self._r_vel[1], t)
        if hwr.phase != Phase.SSP and self.foothold_set:
            return self.foothold
        stance = hwr.stance
        remaining = self.t_ssp_est - hwr.t
        if fc.width_source == "robot":
            width_r = self.cfg.robot_model.foot_width
        else:
            width_r = sc.length * width_h
        scaled_next = sc.length * hwr.next_step_dcm()
        if fc.max_next_dcm is not None:
            scaled_next = min(scaled_next, fc.max_next_dcm)
        if fc.max_overstep is not None and robot_ok:
            # no step past the capture point by more than max_overstep in the direction
            # the robot moves: line feet have no ankle torque to brake with
            if self._r_vel[0] > 0.0:
                scaled_next = max(scaled_next, -fc.max_overstep)
            elif self._r_vel[0] < 0.0:
                scaled_next = min(scaled_next, fc.max_overstep)
        if robot_ok:
            com, vel = self._r_com, self._r_vel
            foot_x, foot_y = self._r_feet[stance][:2]
            dx = sagittal_step(
                com[0] - foot_x,
                vel[0],
                remaining,
                self.omega_r,
                self.t_dsp_est,
                scaled_next,
                self.max_step,
            )
            if self.frontal.active and self.frontal.robot_frame:
                dy = self.frontal.foot_y + self.frontal.step - foot_y  # its plan
            else:
                dy = lateral_step(
                    com[1] - foot_y,
                    vel[1],
                    remaining,
                    stance,
                    self.omega_r,
                    self.t_ssp_est,
                    self.t_dsp_est,
                    width_r,
                    fc.lateral_gain,
                    *self.width_limits,
                    self.dsp_ratio.value if fc.dsp_model == "measured" else 1.0,
                )
            self.foothold = (foot_x + dx, foot_y + dy)
        else:  # no robot state: the scaled HWR's own footstep, scaled pilot width
            side = -1.0 if stance == LEFT else 1.0
            y = oy + side * 0.5 * width_r
            if self.frontal.active and not self.frontal.robot_frame:
                y = oy + sc.pos(self.frontal.foot_y + self.frontal.step)
            self.foothold = (ox + sc.pos(hwr.stance_world + hwr.step_length), y)
        self.foothold_set = hwr.phase == Phase.SSP or self.foothold_set
        return self.foothold


def _check_dsp_hold(dh: DspHoldConfig) -> None:
    """Refuse a `dsp_hold` table whose held CoP range would not be a range."""
    for key in ("margin_s", "cop_heel_x", "cop_toe_x", "cop_inset_y", "polygon_margin"):
        value = getattr(dh, key)
        if value < 0.0:
            raise ValueError(f"dsp_hold.{key} = {value!r}: allowed values: >= 0")
