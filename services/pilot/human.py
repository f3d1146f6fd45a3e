"""The pilot's body: a human LIP stepping in place on the HMI (pure, seeded).

- Gait: alternating steps; each step is a DSP (both feet down) then an SSP whose swing
  foot height follows Eq. 14 with a height z_cl drawn per step, plus sensor noise.
  Durations are drawn per step around the scenario's T_SSP / T_DSP (jitter), with an
  optional chance of a long, lingering DSP.
- Sagittal: the CoM along the HMI x_H follows the lean the pilot chooses through a
  first-order lag, plus a slow random drift (human imprecision), plus the compliance of
  the body to the sagittal haptic force. The feet land under the CoM (the pilot moves
  along the HMI), the CoP is the LIP's, x - xdd / omega^2, kept near the feet.
- Frontal: the lateral CoM obeys the H-LIP (Eq. 1) *with the haptic force added*:
  SSP ydd = omega^2 (y - p_stance) + F_y / m, DSP ydd = F_y / m. The pilot keeps its
  balance the way people do, by where it puts the swing foot: the P2 in-place orbit
  (foot-width rule) plus a fraction of the deadbeat correction on the predicted
  pre-impact error (common.lip.p2_step), so a haptic push changes the next footholds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from common import lip
from common.hmi_wire import HmiSample
from common.messages import LEFT, RIGHT
from services.pilot.scenario import GaitSpec

DSP, SSP = 0, 1
_SHIFT_S = 0.25  # weight shift before a step from standing [s]


@dataclass(frozen=True)
class HumanParams:
    mass: float = 76.0  # m_H [kg] (DESIGN section 7)
    lip_height: float = 1.05  # h_H [m]
    g: float = 9.81
    foot_width: float = 0.175  # nominal distance between the feet [m]
    lateral_gain: float = 1.0  # multiplies the LQR foot-placement gain (stable 0.75-1.25)
    placement_noise: float = 0.005  # std of each foothold, x and y [m]
    z_noise: float = 0.0005  # std of the foot-z sensor noise in swing [m]
    stance_z_noise: float = 0.0003  # std of foot z on the ground [m] (|.|, < 2 mm)
    com_noise: float = 0.0003  # std of the CoM position sensor noise [m]
    lean_drift: float = 0.004  # std of the slow lean error (Ornstein-Uhlenbeck) [m]
    lean_drift_tau: float = 0.8  # its correlation time [s]
    sagittal_stiffness: float = 4000.0  # CoM give per N of sagittal haptic force [N/m]
    max_lean: float = 0.45  # [m], within the HMI's travel
    ankle_gain: float = 0.8  # SSP CoP shift per m of lateral DCM error [-]
    ankle_range: float = 0.03  # half-width of the foot's CoP range [m]
    max_lean_rate: float = 0.5  # how fast the intended lean may change [m/s]
    body_tau_s: float = 0.08  # the body's lag behind the intended lean [s]
    start_dsp_s: float = 0.6  # standing before the first step [s]


def lateral_lqr_gain(omega: float, t_ssp: float, t_dsp: float) -> np.ndarray:
    """The pilot's lateral foot-placement gain F (delta_u = -F z).

    z = (pre-impact error to the P2 orbit e_y, e_yd, offset of the stance foot from its
    home on the HMI). The S2S dynamics (Eq. 5) e' = A e + B du, augmented with the foot
    offset d' = d + du, are stabilised by discrete LQR (Q = diag(1, 0.1, 5), R = 1):
    like the deadbeat gain of Eq. 6 on the error, plus a small term that brings the feet
    back home, so the pilot neither falls nor drifts sideways across the HMI.
    """
    A, B = lip.s2s_matrices(omega, t_ssp, t_dsp)
    Az = np.eye(3)
    Az[:2, :2] = A
    Bz = np.array([[B[0]], [B[1]], [1.0]])
    Q = np.diag([1.0, 0.1, 5.0])
    R = np.array([[1.0]])
    P = scipy.linalg.solve_discrete_are(Az, Bz, Q, R)
    return np.linalg.solve(R + Bz.T @ P @ Bz, Bz.T @ P @ Az).ravel()


@dataclass(slots=True)
class StepPlan:
    t_ssp: float
    t_dsp: float
    z_cl: float
    noise_x: float
    noise_y: float


class HumanModel:
    def __init__(
        self,
        params: HumanParams,
        gait: GaitSpec,
        rng: np.random.Generator,
        lean_tau_s: float = 0.15,
    ) -> None:
        self.p = params
        self.lean_tau_s = lean_tau_s
        self.gait = gait
        self.rng = rng
        self.omega = lip.lip_omega(params.g, params.lip_height)
        self._lateral_gain = lateral_lqr_gain(self.omega, gait.t_ssp, gait.t_dsp)
        self._f = self._lateral_gain.tolist()
        # constants of the tick: omega^2, the force that moves the LIP pivot by 1 m
        # (m omega^2), the P2 orbit of each stance side (Eq. 5, the nominal gait)
        self._w2 = self.omega**2
        self._m_w2 = params.mass * self._w2
        self._p2 = tuple(
            lip.p2_orbit(self.omega, gait.t_ssp, gait.t_dsp, params.foot_width, side)
            for side in (LEFT, RIGHT)
        )
        self._dt = math.nan  # the dt the lag factors below were computed for
        self.t = 0.0
        w = params.foot_width
        # rows LEFT, RIGHT of (x, y, z): plain floats, the tick does scalar work on them
        self.foot = [[0.0, w / 2, 0.0], [0.0, -w / 2, 0.0]]
        self.foot_vel = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        self._swing_from = [0.0, 0.0, 0.0]
        self._swing_to = [0.0, 0.0, 0.0]
        # sagittal
        self.x_lag = 0.0
        self.x_body = 0.0
        self._intent = 0.0
        self.x = 0.0
        self.xd = 0.0
        self.xdd = 0.0
        self._drift = 0.0
        # frontal (world y of the CoM)
        self.y = 0.0
        self.yd = 0.0
        self._fy = 0.0  # the last lateral haptic force [N]
        self._ankle = 0.0  # SSP CoP offset from the stance foot centre [m]
        self.recoveries = 0  # times the pilot lost its balance and stood up again
        # gait state
        self.stepping = gait.stepping
        self.phase = DSP
        self.phase_t = 0.0
        self.stance = RIGHT  # the first SSP stands on LEFT (swaps at each SSP start)
        self.plan = self._draw_plan(first=True)
        self.step_count = 0
        self.stop_requested = False
        self.standing = False  # a stand segment holds the pilot (see set_standing)
        self.z_cl_log: list[float] = []  # per step, for tests and docs
        self.t_ssp_log: list[float] = []
        self.t_dsp_log: list[float] = []

    # -- random gait ----------------------------------------------------------------
    def _draw_plan(self, first: bool = False) -> StepPlan:
        g, r = self.gait, self.rng
        t_ssp = float(np.clip(r.normal(g.t_ssp, g.t_ssp_jitter), 0.6 * g.t_ssp, 1.6 * g.t_ssp))
        if first:
            t_dsp = self.p.start_dsp_s
        elif g.long_dsp_prob > 0 and r.random() < g.long_dsp_prob:
            t_dsp = float(r.uniform(*g.long_dsp_s))
        else:
            t_dsp = float(max(0.02, r.normal(g.t_dsp, g.t_dsp_jitter)))
        z_cl = float(r.uniform(*g.swing_height))
        return StepPlan(
            t_ssp,
            t_dsp,
            z_cl,
            float(r.normal(0.0, self.p.placement_noise)),
            float(r.normal(0.0, self.p.placement_noise)),
        )

    def set_standing(self, on: bool) -> None:
        """A scenario's stand segment: finish the step in progress, then stand on both
        feet with the CoM held between them (as after the scenario); when it ends, start
        stepping again from standing: a first-step DSP (``start_dsp_s``) whose last
        0.25 s shifts the weight toward the next stance foot. Only a stepping gait."""
        if on == self.standing or not self.gait.stepping:
            return
        self.standing = on
        if on:
            self.stop_requested = True
            return
        self.stop_requested = False
        if self.phase == DSP:  # standing: step initiation, as from the start
            self.phase_t = 0.0
            self.step_count = 0
            self.plan = self._draw_plan(first=True)
        # (still in the swing it was finishing: that step goes on as usual)

    def _lags(self, dt: float) -> None:
        """The per-tick factors of the drift and of the two lags (once per dt)."""
        p = self.p
        self._dt = dt
        self._drift_a = math.exp(-dt / p.lean_drift_tau)
        self._drift_b = math.sqrt(1 - self._drift_a * self._drift_a) * p.lean_drift
        self._lean_k = 1.0 - math.exp(-dt / max(self.lean_tau_s, 1e-6))
        self._body_k = 1.0 - math.exp(-dt / p.body_tau_s)

    # -- one tick -------------------------------------------------------------------
    def step(self, dt: float, lean: float, force: Sequence[float]) -> None:
        p = self.p
        self.t += dt
        if dt != self._dt:
            self._lags(dt)
        fx = float(force[0]) if math.isfinite(force[0]) else 0.0
        fy = float(force[1]) if math.isfinite(force[1]) else 0.0
        self._fy = fy
        # sagittal: lag + drift + compliance to the haptic force
        self._drift = self._drift_a * self._drift + self._drift_b * self.rng.standard_normal()
        target = min(max(lean + (self._drift if self.stepping else 0.0), -p.max_lean), p.max_lean)
        # the intention: rate-limited, then the pilot's first-order lag
        step = p.max_lean_rate * dt
        self._intent += min(max(target - self._intent, -step), step)
        self.x_lag += (self._intent - self.x_lag) * self._lean_k
        # the body's own (second, short) lag keeps the CoM acceleration physical, for
        # the lean and for the give to the sagittal haptic force alike
        body_target = self.x_lag + fx / p.sagittal_stiffness
        self.x_body += (body_target - self.x_body) * self._body_k
        x_new = self.x_body
        xd_new = (x_new - self.x) / dt
        self.xdd = (xd_new - self.xd) / dt
        self.x, self.xd = x_new, xd_new
        # gait and frontal dynamics
        if self.stepping:
            self._gait(dt, fy)
        else:
            self._stand(dt, fy)

    def _stand(self, dt: float, fy: float) -> None:
        # Quiet standing: the CoM sways slightly around the middle (postural control as a
        # stiff spring with damping), both feet stay down under the CoM.
        left, right = self.foot
        mid = 0.5 * (left[1] + right[1])
        ydd = -25.0 * (self.y - mid) - 10.0 * self.yd + fy / self.p.mass
        ydd += 0.05 * self.rng.standard_normal()  # postural sway
        self.yd += ydd * dt
        self.y += self.yd * dt
        self._feet_still()
        left[0] = right[0] = self.x

    def _feet_still(self, side: int | None = None) -> None:
        for s in (LEFT, RIGHT) if side is None else (side,):
            self.foot_vel[s][:] = (0.0, 0.0, 0.0)

    def _gait(self, dt: float, fy: float) -> None:
        self.phase_t += dt
        plan = self.plan
        w2 = self._w2
        m = self.p.mass
        if self.phase == DSP:
            # In DSP the pilot counters the haptic force with its CoP between the feet
            # (what the H-LIP DSP, ydd = 0, assumes); only what the feet cannot take
            # remains.
            ydd = self._dsp_lateral() + w2 * (self.y - self._dsp_cop(fy)) + fy / m
            self.yd += ydd * dt
            self.y += self.yd * dt
            self._feet_still()
            if self.phase_t >= plan.t_dsp and not self.stop_requested:
                self._start_ssp()
        else:
            st = self.stance
            self._ankle = self._ankle_shift(fy)
            p_y = self.foot[st][1] + self._ankle
            ydd = w2 * (self.y - p_y) + fy / m  # Eq. 1 with the haptic force
            self.yd += ydd * dt
            self.y += self.yd * dt
            self._swing(dt)
            if self.phase_t >= plan.t_ssp:
                self._touchdown()
        self._check_balance()

    def _ankle_shift(self, fy: float) -> float:
        """SSP: the CoP moves within the stance foot (ankle strategy, +-ankle_range) to
        hold the lateral DCM on the P2 orbit's; stepping does the rest.

        With CoP shift p = k (xi - xi_orbit) the DCM error grows at omega (1 - k) instead
        of omega; k = ankle_gain. The orbit is the one planned about the pivot shifted by
        the felt force, so a steady push is still met by leaning into it.
        """
        st = self.stance
        shift = fy / self._m_w2
        y_star, yd_star = self._p2[st]
        # the symmetric P2 orbit starts its SSP at (y*, -yd*)
        y_o, yd_o = lip.ssp_flow(y_star, -yd_star, self.omega, min(self.phase_t, self.gait.t_ssp))
        xi = (self.y - self.foot[st][1] + shift) + self.yd / self.omega
        xi_o = y_o + yd_o / self.omega
        r = self.p.ankle_range
        return min(max(self.p.ankle_gain * (xi - xi_o), -r), r)

    def _check_balance(self) -> None:
        """Last resort: a pilot whose CoM leaves its feet by more than 12 cm (or whose feet
        go 25 cm off centre) grabs the handrails and stands up again, centred."""
        ly, ry = self.foot[LEFT][1], self.foot[RIGHT][1]
        lo, hi = min(ly, ry), max(ly, ry)
        if self.y < lo - 0.12 or self.y > hi + 0.12 or lo < -0.25 or hi > 0.25:
            self.recoveries += 1
            w = self.p.foot_width
            self.foot[LEFT][:] = (self.x, w / 2, 0.0)
            self.foot[RIGHT][:] = (self.x, -w / 2, 0.0)
            self._feet_still()
            self.y = self.yd = 0.0
            self.phase = DSP
            self.phase_t = 0.0
            self.step_count = 0  # step initiation again, from standing
            self.stance = RIGHT
            self.plan = self._draw_plan(first=True)

    def _dsp_cop(self, fy: float) -> float:
        """CoP y in DSP: where it cancels the haptic force, kept between the feet."""
        ly, ry = self.foot[LEFT][1], self.foot[RIGHT][1]
        p = self.y + fy / self._m_w2
        return min(max(p, min(ly, ry)), max(ly, ry))

    def _dsp_lateral(self) -> float:
        """Lateral CoM acceleration in DSP, without the haptic force.

        A nominal DSP is the H-LIP's (Eq. 1: ydd = 0, the CoP moves with the CoM). A long
        one (the first, or a lingering DSP) is what people do: hold the CoM between the
        feet, then in the last 0.25 s shift the weight toward the next stance foot up to
        the P2 orbit's velocity, so the next SSP starts near the orbit. A pilot who has
        stopped (the scenario is over) stands: it holds the CoM between the feet for as
        long as it stands (with the H-LIP's ydd = 0 its lateral velocity at touchdown
        would carry it off its feet, to a `_check_balance` reset).
        """
        plan = self.plan
        remaining = plan.t_dsp - self.phase_t
        if self.stop_requested or (remaining > _SHIFT_S and not self._nominal_dsp()):
            # hold the CoM between the feet, leaning into a steady haptic push
            mid = 0.5 * (self.foot[LEFT][1] + self.foot[RIGHT][1])
            mid -= self._fy / self._m_w2
            return -25.0 * (self.y - mid) - 10.0 * self.yd
        if self._nominal_dsp():
            return 0.0
        nxt = 1 - self.stance  # the foot that landed last is the next stance foot
        _y, yd_pre = self._p2[nxt]
        yd_want = -yd_pre * (1.0 - max(remaining, 0.0) / _SHIFT_S)  # SSP starts at -yd*
        return (yd_want - self.yd) / 0.05

    def _nominal_dsp(self) -> bool:
        """This DSP is a walking one (not the first, not a lingering one)."""
        return self.step_count > 0 and self.plan.t_dsp <= self.gait.t_dsp + 0.05

    def _start_ssp(self) -> None:
        self.phase = SSP
        self.phase_t = 0.0
        self.stance = LEFT if self.stance == RIGHT else RIGHT
        sw = 1 - self.stance
        self._swing_from[:] = self.foot[sw]
        self._swing_from[2] = 0.0
        self._swing_to[:] = self.foot[sw]
        self.t_ssp_log.append(self.plan.t_ssp)
        self.z_cl_log.append(self.plan.z_cl)

    def _touchdown(self) -> None:
        sw = 1 - self.stance
        self.foot[sw][:] = self._swing_to
        self.foot[sw][2] = 0.0
        self._feet_still(sw)
        self.phase = DSP
        self.phase_t = 0.0
        self.step_count += 1
        self.plan = self._draw_plan()
        self.t_dsp_log.append(self.plan.t_dsp)

    def _swing(self, dt: float) -> None:
        plan = self.plan
        st, sw = self.stance, 1 - self.stance
        stance_y = self.foot[st][1]
        s = min(self.phase_t / plan.t_ssp, 1.0)
        if s < 0.8:  # the foothold is chosen during the swing, then committed
            remaining = max(plan.t_ssp - self.phase_t, 0.0)
            # The pilot feels the haptic force: under a force F the SSP is a LIP about a
            # pivot shifted by F / (m omega^2), so it predicts and plans about that pivot
            # (and, pushed steadily, ends up leaning into the push with its feet home).
            shift = self._fy / self._m_w2
            y_rel = self.y - stance_y + shift
            y_pre, yd_pre = lip.ssp_flow(y_rel, self.yd, self.omega, remaining)
            y_star, yd_star = self._p2[st]
            home_st = self.p.foot_width / 2 if st == LEFT else -self.p.foot_width / 2
            f = self._f
            delta = -self.p.lateral_gain * (
                f[0] * (y_pre - y_star) + f[1] * (yd_pre - yd_star) + f[2] * (stance_y - home_st)
            )
            delta = min(max(delta, -0.12), 0.12)
            u_nominal = -self.p.foot_width if st == LEFT else self.p.foot_width
            y_land = stance_y + u_nominal + delta + plan.noise_y
            gap = (stance_y - y_land) if st == LEFT else (y_land - stance_y)
            if gap < 0.07:  # never cross or touch the other foot
                y_land = stance_y + (-0.07 if st == LEFT else 0.07)
            self._swing_to[1] = y_land
            x_land = self.x + self.xd * remaining
            self._swing_to[0] = x_land + plan.noise_x
        # Eq. 13 in x, y and Eq. 14 in z, with their time derivatives
        c1, s1 = math.cos(math.pi * s), math.sin(math.pi * s)
        frm, to = self._swing_from, self._swing_to
        foot, vel = self.foot[sw], self.foot_vel[sw]
        for i in (0, 1):
            foot[i] = 0.5 * ((1 + c1) * frm[i] + (1 - c1) * to[i])  # Eq. 13
            vel[i] = 0.5 * (to[i] - frm[i]) * math.pi * s1 / plan.t_ssp
        foot[2] = lip.swing_z(self.phase_t, plan.t_ssp, plan.z_cl)  # Eq. 14
        vel[2] = 0.5 * plan.z_cl * 2 * math.pi / plan.t_ssp * math.sin(2 * math.pi * s)
        self._feet_still(st)

    # -- what the HMI measures ----------------------------------------------------------
    def cop(self) -> tuple[float, float]:
        px = self.x - self.xdd / self._w2
        left, right = self.foot
        lo = min(left[0], right[0]) - 0.05
        hi = max(left[0], right[0]) + 0.10
        if self.stepping and self.phase == SSP:
            stance = self.foot[self.stance]
            py = stance[1] + self._ankle
            lo = stance[0] - 0.05
            hi = stance[0] + 0.10
        else:
            py = self._dsp_cop(self._fy)
        return min(max(px, lo), hi), py

    def sample(self, t: float, seq: int, force: Sequence[float]) -> HmiSample:
        p = self.p
        # sensor noise: foot z (left, right), then the CoM (x, y), in this order
        z_l, z_r, n_x, n_y = self.rng.standard_normal(4).tolist()
        feet_z = []
        for z, n in ((self.foot[LEFT][2], z_l), (self.foot[RIGHT][2], z_r)):
            if z > 0.0:
                feet_z.append(max(0.0, z + p.z_noise * n))
            else:
                feet_z.append(min(abs(p.stance_z_noise * n), 0.002))
        px, py = self.cop()
        fx = float(force[0]) if math.isfinite(force[0]) else 0.0
        fy = float(force[1]) if math.isfinite(force[1]) else 0.0
        ydd = self._w2 * (self.y - py) + fy / p.mass if self.stepping else fy / p.mass
        (lx, ly, _), (rx, ry, _) = self.foot
        # every vector of the sample as a view of one array (TELE_STATE_FIELDS order)
        v = np.array(
            (
                *(self.x + p.com_noise * n_x, self.y + p.com_noise * n_y),  # com_pos
                *(self.xd, self.yd),  # com_vel
                *(px, py),  # cop
                *(0.3 * self.yd * 0.1, 0.05 * self.x, 0.0),  # torso_rpy
                *(lx, ly, feet_z[LEFT], rx, ry, feet_z[RIGHT]),  # foot_pos
                *self.foot_vel[LEFT],
                *self.foot_vel[RIGHT],  # foot_vel
                # force plate: the ground reaction = m a - (haptic force), fz = weight
                *(p.mass * self.xdd - fx, p.mass * ydd - fy, p.mass * p.g, 0.0, 0.0, 0.0),
            )
        )
        # contact stays None: the gateway derives it from foot z, as for tello-hmi
        return HmiSample.from_values(t, seq, v)
