"""The frontal reference: the pilot's own lateral motion, blended where it jumps, held in a
long DSP (box or support-polygon hold, the polygon one for both planes), or the autonomous
frontal H-LIP (frontal_model.py) while the robot steps to rest on its own."""

from __future__ import annotations

from common import lip
from common.messages import HumanState, Phase

from .bilateral import BilateralLaw
from .config import ReferenceConfig
from .frontal_model import FrontalModel
from .gait import GaitEstimator
from .hwr import HumanWalkingReference
from .inputs import Inputs
from .phase import D2S
from .scaling import Scaling
from .support import SupportPolygon, foot_points, foot_yaw, inside

Origin = tuple[float, float]


class FrontalReference:
    def __init__(
        self,
        cfg: ReferenceConfig,
        inputs: Inputs,
        gait: GaitEstimator,
        hwr: HumanWalkingReference,
        scaling: Scaling,
        law: BilateralLaw,
        width_limits: tuple[float, float],
    ) -> None:
        self.cfg = cfg
        self.inputs, self.gait, self.hwr, self.scaling, self.law = inputs, gait, hwr, scaling, law
        self.width_limits = width_limits
        self.tick_dt = cfg.timing.dt  # this tick's length (step)
        self.omega_h, self.omega_r = cfg.omega_human, cfg.omega_robot
        self.lip_force_h = cfg.human.mass * self.omega_h**2  # m_H w_H^2: F = this (y - p)
        self.lip_force_r = cfg.robot_model.mass * self.omega_r**2
        self.model = FrontalModel()
        self.width_h = cfg.human.foot_width  # the pilot's stance width the model started with
        self.pilot_jumps = 0
        self.reset()

    def reset(self) -> None:
        self.model.active = False
        self.blend_left = 0.0
        self.blend_s = self.cfg.standstill.resume_blend_s  # length of the blend under way
        self.prev_y: tuple[float, float] | None = None  # last frontal output (pilot frame)
        self.pilot_jumps = 0
        self.jump_event = False
        self.blend_dy = 0.0
        self.blend_dyd = 0.0
        self.y_hold: tuple[float, float] | None = None  # held lateral CoM (robot world, y, yd)
        self._y_hold_target: tuple[float, tuple[float, float]] = (0.0, (0.0, 0.0))
        self.x_hold: tuple[float, float] | None = None  # held sagittal CoM (robot world, x, xd)
        self.support: SupportPolygon | None = None  # the held DSP's polygon (robot world)
        self._orbit_y: tuple[float, float] | None = None
        self.hold_cop: tuple[float, float] | None = None  # its CoP this tick (robot world)

    def blend_from(self, dy: float, dyd: float, seconds: float) -> None:
        """Blend out an offset (dy, dyd) from the pilot's lateral state over ``seconds``."""
        self.blend_dy, self.blend_dyd = dy, dyd
        self.blend_left = self.blend_s = seconds

    # -- the autonomous frontal H-LIP ---------------------------------------------------------
    def start_model(self, robot_ok: bool) -> None:
        """The autonomous frontal H-LIP: the robot's, from its measured state, or (without a
        robot state) the pilot's in the HMI frame, an exact model."""
        cfg, hwr, limits = self.cfg, self.hwr, self.width_limits
        h = self.inputs.human
        fc = cfg.foothold
        st = hwr.stance
        width_h = cfg.human.foot_width
        if h is not None:
            width_h = abs(float(h.foot_pos[0, 1] - h.foot_pos[1, 1])) or width_h
        robot = self.inputs.robot if robot_ok else None
        if robot is not None:
            width = cfg.robot_model.foot_width if fc.width_source == "robot" else width_h
            if fc.width_source != "robot":
                width *= self.scaling.length
            self.model.start(
                self.omega_r,
                True,
                float(robot.com_pos[1]),
                float(robot.com_vel[1]),
                float(robot.foot_pos[st, 1]),
                float(robot.foot_pos[1 - st, 1]),
                hwr.phase,
                min(max(width, limits[0]), limits[1]),
                limits,
            )
        elif h is not None:
            self.model.start(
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
            self.model.start(
                self.omega_h, False, 0.0, 0.0, 0.0, 0.0, hwr.phase, width_h, (0.0, 1.0)
            )
        self.width_h = width_h

    def stop_model(self, origin: Origin) -> None:
        """Back to the pilot: the model's offset from the pilot blended out."""
        h = self.inputs.human
        if h is not None and self.model.active:
            y_eq, yd_eq, _ = self.model_output(origin)
            self.blend_from(
                y_eq - float(h.com_pos[1]),
                yd_eq - float(h.com_vel[1]),
                self.cfg.standstill.resume_blend_s,
            )
        self.model.active = False

    def model_output(self, origin: Origin) -> tuple[float, float, float]:
        """The autonomous frontal model as pilot-frame (y, yd, F) (scaled back, if robot)."""
        fm = self.model
        ssp = self.hwr.phase == Phase.SSP and not fm.settled
        if not fm.robot_frame:
            f = self.lip_force_h * fm.y if ssp else 0.0
            return fm.world_y, fm.yd, f
        sc = self.scaling
        f_r = self.lip_force_r * fm.y if ssp else 0.0
        return (fm.world_y - origin[1]) / sc.length, fm.yd / sc.velocity, f_r / self.law.force_scale

    # -- the tick -------------------------------------------------------------------------------
    def step(
        self, h: HumanState | None, transition: int, origin: Origin, tick_dt: float
    ) -> tuple[float, float, float, float]:
        """This tick's pilot-frame lateral (y, yd, F_H, stance width); the tick lasts
        ``tick_dt`` (one dt, or the periods a realtime loop missed with it)."""
        self.tick_dt = tick_dt
        hwr, inp = self.hwr, self.inputs
        if self.model.active:
            fm = self.model
            fm.tick(hwr.phase, transition, tick_dt)
            if transition == D2S and fm.robot_frame and inp.robot_ok:
                # re-start each SSP from the robot as measured: plans stay closed loop
                feet = inp.r_feet
                fm.reset_state(inp.r_com[1], inp.r_vel[1], feet[hwr.stance][1], hwr.phase)
                fm.other_y = feet[1 - hwr.stance][1]
            if hwr.phase == Phase.SSP:
                g = self.gait
                fm.plan(hwr.stance, g.t_ssp - hwr.t, g.t_ssp, g.t_dsp)
            y_eq, yd_eq, f_eq = self.model_output(origin)
            self.prev_y = None  # the resume blend takes over from here
            self.y_hold = self.x_hold = self.support = None
            return y_eq, yd_eq, f_eq, self.width_h
        if h is None:
            return 0.0, 0.0, 0.0, self.cfg.human.foot_width
        feet = inp.h_feet
        width = abs(feet[0][1] - feet[1][1])
        if hwr.holding and inp.robot_ok and self.prev_y is not None:
            self._orbit_y = None  # the hold takes over (and blends back itself)
            return (*self._hold(origin), width)
        if (
            self.cfg.dsp_hold.walking_frontal == "orbit"
            and hwr.phase == Phase.DSP
            and inp.robot_ok
            and self.prev_y is not None
        ):
            return (*self._orbit_dsp(origin), width)
        if self._orbit_y is not None:  # that DSP is over: back to the pilot, blended
            self._orbit_y = None
            if self.prev_y is not None:
                self.blend_from(self.prev_y[0] - inp.h_com[1], self.prev_y[1] - inp.h_vel[1],
                                self.cfg.standstill.resume_blend_s)  # fmt: skip
        y_h, yd_h = inp.h_com[1], inp.h_vel[1]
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
            self.blend_from(prev[0] - y_h, prev[1] - yd_h, ss.resume_blend_s)
        elif prev is not None and self.blend_left <= 0.0 and abs(y_h - prev[0]) > ss.pilot_jump_m:
            # no body moves this far in a tick: a glitch or a reset of the pilot's data.
            # Count it and blend from where the reference was, as after a standstill.
            self.pilot_jumps += 1
            self.blend_from(prev[0] - y_h, prev[1] - yd_h, ss.resume_blend_s)
            self.jump_event = True
        if self.blend_left > 0.0:
            w = self.blend_left / self.blend_s
            y_h += w * self.blend_dy
            yd_h += w * self.blend_dyd
            self.blend_left = max(0.0, self.blend_left - tick_dt)
        self.prev_y = (y_h, yd_h)
        return y_h, yd_h, f_h, width

    # -- the held DSP -------------------------------------------------------------------------
    def p2_start_dcm(self) -> float:
        """World y of the lateral DCM with which the next SSP starts on the P2 orbit the
        footholds aim for (stance = the foot that landed last; Eq. 5 orbit, omega_R)."""
        fc, st, inp = self.cfg.foothold, self.hwr.stance, self.inputs
        if fc.width_source == "robot":
            width = self.cfg.robot_model.foot_width
        else:  # the scaled pilot's, as lateral_step plans the next footholds
            width = self.scaling.length * abs(inp.h_feet[0][1] - inp.h_feet[1][1])
        width = min(max(width, self.width_limits[0]), self.width_limits[1])
        g = self.gait
        y_star, yd_star = lip.p2_orbit(self.omega_r, g.t_ssp, g.t_dsp, width, st)
        # the symmetric orbit starts its SSP at (y*, -yd*)
        return inp.r_feet[st][1] + lip.dcm(y_star, -yd_star, self.omega_r)

    def _lateral_target(self) -> None:
        """The held lateral rest point and CoP range: set once per held DSP, since the feet
        stay down and the gait estimates stay fixed while it is held."""
        left, right = self.inputs.r_feet[0][1], self.inputs.r_feet[1][1]
        inset = self.cfg.dsp_hold.cop_inset_y
        lo, hi = min(left, right) + inset, max(left, right) - inset
        if lo > hi:
            lo = hi = 0.5 * (left + right)
        self._y_hold_target = (min(max(self.p2_start_dcm(), lo), hi), (lo, hi))

    def _hold(self, origin: Origin) -> tuple[float, float, float]:
        """A held DSP, frontal: the robot's lateral CoM brought to rest where its next SSP
        starts on the P2 orbit (`p2_start_dcm`: the weight shifted toward the foot that
        landed last), by lip.dsp_hold_flow with omega_R, the CoP inside its measured feet.

        The scaled pilot's lateral CoM is a position about the origin, not about the
        robot's feet (the robot's footholds follow its own lateral dynamics, wider than the
        scaled pilot's): held there, it pulls the robot's CoM toward a point that may be
        off its support or on the wrong side of its next stance foot, and the SSP after the
        long DSP then starts far inside the stance foot, at rest: the LIP falls outward
        faster than any step within the width limits can catch. Starts from the robot's
        measured lateral state; returned in the pilot's frame, like the scaled pilot.
        """
        if self.cfg.dsp_hold.cop_bound == "polygon":
            return self._polygon_hold(origin)
        self.y_hold, out = self._flow_to_rest(self.y_hold, origin)
        return out

    def _orbit_dsp(self, origin: Origin) -> tuple[float, float, float]:
        """A walking DSP, frontal (``dsp_hold.walking_frontal = "orbit"``): the robot's
        lateral DCM, from its state as measured at touchdown, brought toward the SSP-start
        DCM of its own P2 orbit over its feet (`p2_start_dcm`, the CoP inside its feet), the
        held DSP's law (lip.dsp_hold_flow, omega_R) over a DSP of normal length. With both
        feet down the robot can take any lateral path between them; the scaled pilot's is
        about the origin, not about the robot's feet, and it would hand the next SSP a state
        off the robot's orbit. Returned in the pilot's frame, like the scaled pilot."""
        self._orbit_y, out = self._flow_to_rest(self._orbit_y, origin)
        return out

    def _flow_to_rest(
        self, state: tuple[float, float] | None, origin: Origin
    ) -> tuple[tuple[float, float], tuple[float, float, float]]:
        """One tick of lip.dsp_hold_flow (omega_R) from the lateral ``state`` toward the
        rest point of `_lateral_target`. ``None``: from the robot as measured, the rest point
        set anew; the reference is then one it can follow (its own capture), not one that
        has left its feet already. Returns the new state and the pilot-frame (y, yd, F)."""
        sc, law, inp = self.scaling, self.law, self.inputs
        if state is None:
            state = (inp.r_com[1], inp.r_vel[1])
            self._lateral_target()
        rest, cop = self._y_hold_target
        y, yd, ydd = lip.dsp_hold_flow(*state, rest, cop, self.omega_r, self.tick_dt)
        out = ((y - origin[1]) / sc.length, yd / sc.velocity)
        self.prev_y = out
        return (y, yd), (out[0], out[1], self.cfg.robot_model.mass * ydd / law.force_scale)

    def support_now(self, margin: float) -> SupportPolygon:
        """The support polygon of the robot's two measured line feet, shrunk by ``margin``."""
        dh, feet, quat = self.cfg.dsp_hold, self.inputs.r_feet, self.inputs.robot.foot_quat
        pts = [
            foot_points((feet[i][0], feet[i][1]), foot_yaw(quat[i]), dh.foot_half_length)
            for i in (0, 1)
        ]
        return SupportPolygon(pts, margin)

    def dcm_outside(self) -> float:
        """How far the robot's DCM lies outside its feet's polygon (max over edges, m)."""
        poly = self.support_now(0.0)
        if not poly.ok:
            return 0.0
        w, c, v = self.omega_r, self.inputs.r_com, self.inputs.r_vel
        xi = (c[0] + v[0] / w, c[1] + v[1] / w)
        return max(nx * xi[0] + ny * xi[1] - cc for nx, ny, cc in poly.raw)

    def dcm_leaving_support(self) -> bool:
        """The robot's DCM is outside its feet's polygon shrunk by ``early_margin``."""
        poly = self.support_now(self.cfg.dsp_hold.early_margin)
        w, c, v = self.omega_r, self.inputs.r_com, self.inputs.r_vel
        return poly.ok and not inside(poly.shrunk, (c[0] + v[0] / w, c[1] + v[1] / w))

    def _polygon_hold(self, origin: Origin) -> tuple[float, float, float]:
        """A held DSP, both planes together in the robot frame: the robot's CoM (x, y) is
        brought to rest by the LIP of Eq. 1 (omega_R) with one CoP p inside the support
        polygon of its two measured line feet (support.SupportPolygon, shrunk by
        ``polygon_margin``), on the ray from its DCM away from the rest point (the DCM
        moves straight to it). The rest point is the per-plane one of the box hold (the
        P1 orbit's SSP-start DCM over the landed foot, sagittal; `p2_start_dcm`,
        frontal), moved into the polygon. The sagittal result is written back into the
        HWR (pilot scale), so the reset at lift-off (Eq. 2b) starts from it; the frontal
        one is returned in the pilot's frame, like the scaled pilot."""
        dh, hwr, sc, law, inp = self.cfg.dsp_hold, self.hwr, self.scaling, self.law, self.inputs
        ox, oy = origin
        feet = inp.r_feet
        land = hwr.stance
        if self.y_hold is None:
            self.support = self.support_now(dh.polygon_margin)
            self.support.band = dh.polygon_band
            self.y_hold = (inp.r_com[1], inp.r_vel[1])
            if dh.polygon_start_x == "robot":
                self.x_hold = (inp.r_com[0], inp.r_vel[0])
            else:
                self.x_hold = (ox + sc.pos(hwr.world_x), sc.vel(hwr.xd))
            self._lateral_target()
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
        x1, xd1 = lip.ssp_flow(x - p[0], xd, w, self.tick_dt)
        y1, yd1 = lip.ssp_flow(y - p[1], yd, w, self.tick_dt)
        xdd, ydd = w * w * x1, w * w * y1
        self.x_hold, self.y_hold = (p[0] + x1, xd1), (p[1] + y1, yd1)
        # back into the HWR (pilot scale): com_x = ox + s (stance_world + x_H)
        hwr.x = (self.x_hold[0] - ox) / sc.length - hwr.stance_world
        hwr.xd = xd1 / sc.velocity
        hwr._xdd_hold = self.cfg.robot_model.mass * xdd / (law.force_scale * self.cfg.human.mass)
        out = ((self.y_hold[0] - oy) / sc.length, yd1 / sc.velocity)
        self.prev_y = out
        return out[0], out[1], self.cfg.robot_model.mass * ydd / law.force_scale
