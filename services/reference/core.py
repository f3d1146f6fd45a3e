"""The reference generator's pure core: HumanState + RobotState -> Reference, HapticCommand.

One ``step`` per tick, no I/O and no clock: the caller passes the tick and its time.
Pieces: inputs.py (the latest messages), modes.py (the mode machine), gait.py (the
pilot's phases and step timing: phase.py, step_timing.py), hwr.py (Algorithm 1),
frontal.py (the lateral reference, the held DSP, the autonomous frontal H-LIP of
frontal_model.py), scaling.py, bilateral.py, foothold.py. The frontal reference is the
pilot's own lateral motion; when the pilot is stale (or a standstill is requested) an
autonomous frontal H-LIP takes over and both planes are brought to rest.
"""

from __future__ import annotations

import math

import numpy as np

from common.messages import (
    HapticFlags,
    HumanState,
    Phase,
    Reference,
    ReferenceFlags,
    RobotState,
)

from .bilateral import BilateralLaw, saturate
from .config import ReferenceConfig
from .engagement import DISENGAGING, Engagement
from .foothold import FootholdPlanner
from .frontal import FrontalReference
from .gait import GaitEstimator
from .hwr import HumanWalkingReference, HwrEvent
from .inputs import Inputs
from .modes import Mode, ModeMachine
from .output import ReferenceOutput, Stamps
from .phase import D2S, NONE, S2D, PhaseUpdate
from .scaling import Scaling
from .standby import Standby
from .standstill import AutonomousStandstill
from .support import SupportPolygon


class ReferenceCore:
    def __init__(self, cfg: ReferenceConfig) -> None:
        self.cfg = cfg
        self.dt = cfg.timing.dt
        self.tick_dt = self.dt  # the length of the tick being stepped (see step)
        hu, rm = cfg.human, cfg.robot_model
        self.omega_h = cfg.omega_human
        self.omega_r = cfg.omega_robot
        pc = cfg.phase
        self.swing_on_z = hu.swing_on_z if pc.swing_on_z is None else pc.swing_on_z
        self.contact_z = hu.contact_z if pc.contact_z is None else pc.contact_z
        fc = cfg.foothold
        self.width_limits = rm.foot_width_limits(fc.min_width, fc.max_width)
        self.scaling = Scaling(
            hu.lip_height, self.omega_h, rm.lip_height, self.omega_r, cfg.scaling.velocity
        )
        self.law = BilateralLaw(
            hu.mass, hu.lip_height, self.omega_h, rm.mass, rm.lip_height, self.omega_r
        )
        self.gait = GaitEstimator(cfg, self.swing_on_z, self.contact_z)
        dh = cfg.dsp_hold
        self.hwr = HumanWalkingReference(
            self.omega_h, self.gait.nominal_ssp, self.gait.nominal_dsp, dh.cop_heel_x, dh.cop_toe_x
        )
        self.inputs = Inputs()
        self.modes = ModeMachine()
        self.lateral = FrontalReference(
            cfg, self.inputs, self.gait, self.hwr, self.scaling, self.law, self.width_limits
        )
        self.frontal = self.lateral.model  # the autonomous frontal H-LIP
        self.footholds = FootholdPlanner(
            cfg, self.inputs, self.gait, self.hwr, self.scaling, self.frontal, self.width_limits
        )
        self.standstill = AutonomousStandstill(
            cfg.standstill, self.dt, self.hwr, self.gait, self.lateral
        )
        self.engagement = Engagement(cfg.engage)
        self.standby = Standby()
        self._constants()
        self.stamps = Stamps(self.haptic_limits)
        self.reset()

    def _constants(self) -> None:
        """What the tick needs of the config, looked up (and multiplied out) once."""
        cfg, rm, bl = self.cfg, self.cfg.robot_model, self.cfg.bilateral
        sc = self.scaling
        self.stale_timeout = cfg.standstill.stale_timeout_s
        self.default_origin = (cfg.scaling.origin_x, cfg.scaling.origin_y)
        # the CoP the nominal (scaled) force implies: p = c - F h_R / (m_R g)
        self.k_cop = rm.lip_height / (rm.mass * cfg.g)
        self.to_human = (sc.h_h * sc.omega_h) / (sc.h_r * sc.omega_r)  # robot -> pilot velocity
        self.haptic_gain_x = bl.haptic_sign_x * bl.haptic_gain_sagittal
        self.haptic_gain_y = bl.haptic_sign_y * bl.haptic_gain_frontal
        self.haptic_limits = np.array([bl.haptic_limit_x, bl.haptic_limit_y])
        self.haptic_limits.flags.writeable = False  # one array for every HapticCommand

    # -- life cycle -----------------------------------------------------------------------
    def reset(self, keep_inputs: bool = False) -> None:
        """Back to the start; ``keep_inputs``: the latest messages stay (a coupling)."""
        cfg = self.cfg
        self.gait.reset()
        self.hwr.reset()
        self.hwr.t_ssp, self.hwr.t_dsp = self.gait.nominal_ssp, self.gait.nominal_dsp
        self.lateral.reset()
        self.footholds.reset()
        self.modes.reset()
        if not keep_inputs:
            self.inputs.clear()
        self.inputs.robot_ok = False
        self.origin: tuple[float, float] | None = (
            None if cfg.scaling.origin_from_robot else (cfg.scaling.origin_x, cfg.scaling.origin_y)
        )
        self.stale = False
        self.standstill_requested = False
        self.ramp_left = 0.0  # the lean ramp after a standstill or an engage
        self.ramp_s = cfg.standstill.resume_ramp_s
        self.last_tick = -1

    def request_standstill(self, on: bool) -> None:
        self.standstill_requested = on

    @property
    def mode(self) -> Mode:
        return self.modes.mode

    @property
    def autonomous(self) -> bool:
        return self.modes.autonomous

    @property
    def nonfinite(self) -> int:
        return self.stamps.nonfinite

    def _origin(self) -> tuple[float, float]:
        return self.origin if self.origin is not None else self.default_origin

    # -- the tick ---------------------------------------------------------------------------
    def step(
        self,
        human: HumanState | None,
        robot: RobotState | None,
        tick: int,
        t: float,
        ticks: int = 1,
    ) -> ReferenceOutput:
        """One tick. ``t`` ages the inputs (the caller's clock); the outputs are stamped
        ``tick`` and ``tick * dt``, the robot's time (docs/architecture.md, "Time").

        ``ticks``: how many periods of dt this tick stands for. A realtime loop that missed
        periods steps them in one (the phase clocks and flows advance ``ticks * dt``), so
        the pilot's step times stay on the wall clock at no extra work."""
        self.tick_dt = self.dt if ticks == 1 else ticks * self.dt
        fresh = self.inputs.take(human, robot, t)
        if robot is not None and self.origin is None:
            self.origin = (self.inputs.r_com[0], self.inputs.r_com[1])
        eng = self.engagement
        events: list[tuple[str, dict]] = []
        if not eng.coupled:
            if not self._couple_now(fresh, t):
                return self.standby.output(self, tick, t)
            events.append(("engage", {"state": eng.state, "pilot_vel": self.inputs.h_vel}))
        out = self._walk(fresh, tick, t, events)
        if eng.state == DISENGAGING and out.reference.flags & ReferenceFlags.STANDSTILL:
            eng.at_rest()
            self.modes.disengaged()
            self.standby.hold_at(self._standing_point(out.reference.com_pos))
            out.events.append(("engage", {"state": eng.state}))
        return out

    def _walk(self, fresh: bool, tick: int, t: float, events: list) -> ReferenceOutput:
        """Coupled: Algorithm 1 from the pilot (or the autonomous standstill)."""
        transition, stance = self._mode_and_phase(fresh, t, events)
        self._gait_estimates(fresh, transition, stance)
        ev = self._algorithm1(transition, stance)
        if ev is not None:
            g = self.gait
            events.append(
                (
                    ev.kind,
                    {
                        "step_index": ev.step_index,
                        "stance": ev.stance,
                        "step_length": ev.step_length,
                        "t_ssp": g.t_ssp,
                        "z_cl": g.z_cl,
                        "autonomous": self.modes.autonomous,
                    },
                )
            )
        # -- frontal: the pilot's own lateral motion (or the autonomous model) --------------
        y_h, yd_h, f_h_y, width_h = self.lateral.step(
            self.inputs.human, transition, self._origin(), self.tick_dt
        )
        if self.lateral.jump_event:
            self.lateral.jump_event = False
            events.append(("info", {"pilot_jump": True, "jumps": self.lateral.pilot_jumps}))
        # -- scaling, bilateral law, foothold -----------------------------------------------
        at_rest = self.modes.autonomous and self.hwr.phase == Phase.DSP and self._at_rest()
        stamp = tick * self.dt  # the robot's time, whatever clock ages the inputs
        robot_ok = self.inputs.robot_ok
        out = self._outputs(tick, stamp, y_h, yd_h, f_h_y, width_h, robot_ok, transition, at_rest)
        if self.modes.autonomous:
            self.modes.rest(at_rest)
        if out.events:
            events += out.events
        out.events = events
        self.last_tick = tick
        return out

    def _mode_and_phase(self, fresh: bool, t: float, events: list) -> tuple[int, int]:
        """Staleness, the mode's transitions of this tick, and the phase transition that
        drives the HWR: the pilot's feet, or the autonomous clock."""
        inp, modes, dh = self.inputs, self.modes, self.cfg.dsp_hold
        h = inp.human
        stale_now = h is None or (t - inp.human_t) > self.stale_timeout
        robot_ok = inp.robot_fresh(t, self.stale_timeout)
        inp.robot_ok = robot_ok
        if stale_now and not self.stale and h is not None:
            events.append(("pilot_stale", {"age_s": t - inp.human_t}))
        if not stale_now and self.stale:
            events.append(("pilot_resumed", {"standstill": modes.autonomous}))
        self.stale = stale_now and h is not None
        capture = (
            dh.capture_outside is not None
            and modes.mode is Mode.HELD_DSP
            and robot_ok
            and dh.cop_bound == "polygon"
            and self.lateral.dcm_outside() > dh.capture_outside
        )
        if capture:
            events.append(("info", {"capture_step": True}))
        want_autonomous = capture or modes.want_autonomous(
            self.stale or h is None,
            self.standstill_requested,
            self.engagement.state == DISENGAGING,
        )
        upd: PhaseUpdate | None = self.gait.detect(inp.h_feet) if fresh else None
        if want_autonomous and not modes.autonomous:
            self._enter_autonomous(capture)
        hwr = self.hwr
        if modes.autonomous:
            if not want_autonomous and hwr.phase == Phase.DSP:
                self._leave_autonomous()
                if self.gait.detector.phase == Phase.SSP:  # the pilot is already mid-step
                    return D2S, self.gait.detector.stance
                return NONE, hwr.stance
            return self.standstill.phase(self.tick_dt)
        if upd is not None and upd.transition != NONE:
            return upd.transition, upd.stance
        return NONE, hwr.stance

    def _gait_estimates(self, fresh: bool, transition: int, stance: int) -> None:
        """Step timing (Eq. 14 fit) and the HWR's duration estimates; the DSP hold."""
        hwr, g, inp, auto = self.hwr, self.gait, self.inputs, self.modes.autonomous
        h = inp.human
        if transition == S2D:
            g.touchdown(hwr.t + self.tick_dt, auto)
        elif transition == D2S:
            z_swing = inp.h_feet[1 - stance][2] if h is not None else self.swing_on_z
            g.liftoff(hwr.t + self.tick_dt, hwr.holding, auto, z_swing)
        if ((hwr.phase == Phase.SSP and transition == NONE) or transition == D2S) and not (
            auto or not fresh or h is None
        ):
            t_phase = 0.0 if transition == D2S else hwr.t + self.tick_dt
            g.swing_sample(t_phase, inp.h_feet[1 - stance][2])
        hwr.t_ssp, hwr.t_dsp = g.t_ssp, g.t_dsp
        # a piloted DSP that outlasts the T_DSP Eq. 6 planned with is held (the autonomous
        # standstill has its own rest logic)
        hold = self.cfg.dsp_hold
        hwr.hold_after = g.t_dsp + hold.margin_s if hold.enabled and not auto else math.inf
        if (
            hold.early
            and hold.enabled
            and hold.cop_bound == "polygon"
            and not auto
            and inp.robot_ok
            and hwr.phase == Phase.DSP
            and transition == NONE
            and not hwr.holding
            and hwr.t + self.tick_dt >= hold.early_min_s
            and self.lateral.dcm_leaving_support()
        ):
            hwr.hold_after = hwr.t  # held from this tick on

    def _algorithm1(self, transition: int, stance: int) -> HwrEvent | None:
        """The HWR's tick (Algorithm 1) on the pilot's lean, ramped in after a standstill."""
        x_h = 0.0 if self.modes.autonomous or self.inputs.human is None else self.inputs.h_com[0]
        if self.ramp_left > 0.0:  # back from a standstill: the lean ramps in, no 2-step sprint
            x_h *= 1.0 - self.ramp_left / self.ramp_s
            self.ramp_left = max(0.0, self.ramp_left - self.tick_dt)
        ev = self.hwr.step(transition, stance, self.tick_dt, x_h)
        self.modes.after_hwr(self.hwr.holding)
        return ev

    # -- engagement ---------------------------------------------------------------------------
    def engage(self, on: bool = True) -> str:
        """An operator's engage (True) or disengage (False); returns the new state."""
        return self.engagement.request(on)

    def _couple_now(self, fresh: bool, t: float) -> bool:
        """Uncoupled tick: watch the pilot; couple it to the robot if now is a safe moment."""
        eng, inp = self.engagement, self.inputs
        if fresh:
            self.gait.detect(inp.h_feet)
        pilot_fresh = inp.pilot_fresh(t, self.stale_timeout)
        robot_known = inp.robot_fresh(t, self.stale_timeout)
        eng.watch(pilot_fresh and self.gait.detector.phase == Phase.DSP, self.tick_dt)
        if inp.human is None or not eng.safe_to_couple(pilot_fresh, robot_known, inp.h_vel):
            return False
        self._couple()
        eng.coupled_now()
        return True

    def _couple(self) -> None:
        """Start walking from where the robot stands: the HWR at rest over its stance (as at
        a lockstep start), the origin on the robot's CoM with the pilot's lateral offset
        taken out, the pilot's lean ramped in and its lateral velocity blended in."""
        step_index, stance = self.hwr.step_index, self.gait.detector.stance
        self.reset(keep_inputs=True)
        self.modes.couple()
        inp = self.inputs
        self.hwr.step_index = step_index  # step indices stay new for the controller
        self.hwr.stance = stance
        if inp.robot is not None:
            self.origin = (inp.r_com[0], inp.r_com[1] - self.scaling.pos(inp.h_com[1]))
        ec = self.cfg.engage
        self.ramp_left = ec.ramp_s  # the standstill's resume ramp, with its own length
        self.ramp_s = ec.ramp_s
        if ec.blend_s > 0.0:
            self.lateral.blend_from(0.0, -inp.h_vel[1], ec.blend_s)
            self.lateral.prev_y = (inp.h_com[1], 0.0)

    # -- the autonomous standstill ------------------------------------------------------------
    def _enter_autonomous(self, capture: bool) -> None:
        self.modes.enter_autonomous(capture)
        self.standstill.enter(self.inputs.robot if self.inputs.robot_ok else None)

    def _leave_autonomous(self) -> None:
        self.modes.leave_autonomous()
        self.gait.dsp_valid = False
        self.lateral.stop_model(self._origin())
        self.ramp_left = self.ramp_s = self.cfg.standstill.resume_ramp_s

    def _at_rest(self) -> bool:
        return self.standstill.at_rest()

    def _standing_point(self, com: np.ndarray) -> tuple[float, float]:
        """Where the robot is held standing once it has come to rest: where it stands (its
        CoM; ``com``, the last Reference's, without a robot state), moved into its feet's
        polygon shrunk by dsp_hold.polygon_margin, toward the polygon's centre. The last
        Reference of a disengage can lie 12 cm from the robot and outside its feet (two-host
        test: the robot, standing over its front foot, fell toward it)."""
        if self.inputs.robot is None:
            return float(com[0]), float(com[1])
        point = (float(self.inputs.r_com[0]), float(self.inputs.r_com[1]))
        support: SupportPolygon = self.lateral.support_now(self.cfg.dsp_hold.polygon_margin)
        return support.rest(point) if support.ok else point

    def _outputs(
        self,
        tick: int,
        t: float,
        y_h: float,
        yd_h: float,
        f_h_y: float,
        width_h: float,
        robot_ok: bool,
        transition: int,
        at_rest: bool,
    ) -> ReferenceOutput:
        """Scaling, the bilateral law, the foothold: this tick's Reference and haptics."""
        cfg = self.cfg
        hwr, sc, law, bl = self.hwr, self.scaling, self.law, cfg.bilateral
        ox, oy = self._origin()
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
            r_com, r_vel = self.inputs.r_com, self.inputs.r_vel
            ndcm_rx = sc.robot_ndcm(r_com[0] - ox, r_vel[0])
            ndcm_ry = sc.robot_ndcm(r_com[1] - oy, r_vel[1])
        fx_nom = law.force_scale * f_h_x
        fy_nom = law.force_scale * f_h_y
        fx = law.robot_force(f_h_x, ndcm_hx, ndcm_rx, bl.k_sagittal)
        fy = law.robot_force(f_h_y, ndcm_hy, ndcm_ry, bl.k_frontal)

        # haptic force on the pilot: sagittal against the HWR, frontal against the pilot
        hx = hy = 0.0
        hflags = 0
        if robot_ok and not self.modes.autonomous:
            r_vel = self.inputs.r_vel
            hx = self.haptic_gain_x * law.haptic_force(r_vel[0], xd_hx)
            hy = self.haptic_gain_y * law.haptic_force(r_vel[1], xd_hy)
        if self.stale or self.inputs.human is None:
            hflags |= HapticFlags.STALE
        hx, bad_x = saturate(hx, bl.haptic_limit_x)
        hy, bad_y = saturate(hy, bl.haptic_limit_y)
        if bad_x or bad_y:
            hflags |= HapticFlags.FAULT

        foot_x, foot_y = self.footholds.step(robot_ok, ox, oy, width_h, transition, t)
        if self.stale:
            flags |= ReferenceFlags.PILOT_STALE
        if at_rest:
            flags |= ReferenceFlags.STANDSTILL
        phase_len = self.gait.t_ssp if hwr.phase == Phase.SSP else self.gait.t_dsp
        s = min(max(hwr.t / phase_len, 0.0), 1.0) if phase_len > 0 else 1.0
        values = (com_x, com_y, vx, vy, fx, fy, foot_x, foot_y, hwr.x, xd)
        if not all(map(math.isfinite, values)):  # never let a NaN reach the robot
            return self._hold_last(tick, t, at_rest)
        self.stamps.n_out += 1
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
        return self.stamps.valid(ref, self.stamps.haptic(tick, t, hflags, force))

    def reference_from(
        self, v: np.ndarray, tick: int, t: float, phase: int, s: float, flags: int
    ) -> Reference:
        """A Reference whose vectors are read-only views of ``v``: hwr_state, hwr_target,
        com_pos, com_vel, cop, force_ff, foothold (16 values, in that order)."""
        v.flags.writeable = False
        hwr = self.hwr
        return Reference(
            seq=self.stamps.n_out,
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
            t_ssp=self.gait.t_ssp,
            t_dsp=self.gait.t_dsp,
            z_cl=self.gait.z_cl,
            flags=flags,
        )

    def _hold_last(self, tick: int, t: float, at_rest: bool) -> ReferenceOutput:
        return self.stamps.hold_last(
            tick, t, at_rest, lambda: self.standby.output(self, tick, t).reference
        )
