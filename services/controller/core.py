"""The whole-body controller's pure core: RobotState + Reference -> MotorCommand (Section III).

Per tick (lockstep: RobotState(k) and Reference(k-1)):
  1. kinematics of the measured state (own MjData);
  2. walking state machine (Reference phase + measured contact) -> per-leg stance/swing and
     blend weights, the QP's contact schedule;
  3. torso PD (Eq. 10) -> desired wrench; force-distribution QP (Eq. 11) -> toe/heel forces;
  4. stance torques (Eq. 12); swing foot trajectory (Eq. 13/14) -> IK -> joint PD (Eq. 15);
  5. sigmoid blend per leg, joint -> motor torques through the transmission, clipped to the
     torque-speed limits; anything non-finite -> the safe damping command.
No I/O, no clock: time is tick * dt. The QP's solve time is measured for the status only.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from common.messages import (
    LEFT,
    RIGHT,
    ControllerStatus,
    ControlMode,
    MotorCommand,
    Phase,
    Reference,
    ReferenceFlags,
    RobotState,
)
from common.robot import RobotModel, load_robot, torque_speed_limit
from services.controller.balance import CopLimiter
from services.controller.blend import sigmoid_blend
from services.controller.config import ControllerConfig
from services.controller.foothold import SafeFoothold
from services.controller.force_distribution_qp import (
    N_VARS,
    MotorMap,
    QPProblem,
    make_qp,
    wrench_map,
)
from services.controller.kinematics import RobotKinematics
from services.controller.leg_ik import LegIK
from services.controller.stance import stance_torque
from services.controller.state_machine import SWING, WalkingStateMachine
from services.controller.swing import swing_target
from services.controller.swing_pd import swing_pd
from services.controller.tick_info import QP_REUSED, QP_SOLVED, TickInfo, damping_command
from services.controller.torso_pd import TorsoPD

_NO_ROBOT_REFERENCE = ReferenceFlags.STANDBY | ReferenceFlags.ROBOT_STALE
FD_DT = 1e-3  # s, finite-difference step for the desired joint velocity through IK
# s, the average of the walking speed behind blend.fast_speed: over two to three steps, so
# a within-step LIP swing of the CoM speed does not switch the landing from step to step
WALK_SPEED_TAU_S = 1.0


class ControllerCore:
    def __init__(self, cfg: ControllerConfig, robot: RobotModel | None = None) -> None:
        self.cfg = cfg
        sw = cfg.swing
        self.width_limits = cfg.robot_model.foot_width_limits(sw.min_foot_width, sw.max_foot_width)
        self.robot = robot if robot is not None else load_robot()
        self.dt = cfg.timing.dt
        self.mass = self.robot.mass
        self.omega = cfg.omega_robot
        self.foothold = SafeFoothold(sw, self.omega, self.width_limits)
        self.kin = RobotKinematics(self.robot)
        self.ik = LegIK(self.robot.model, np.asarray(self.robot.joint_range[:5]))
        qp_kw = dict(
            w_wrench=cfg.qp.w_wrench,
            w_du=cfg.qp.w_du,
            mu=cfg.qp.mu,
            fz_max=cfg.qp.fz_max,
            axis_weights=cfg.qp.axis_weights,
            max_iter=cfg.qp.max_iter,
            tol=cfg.qp.tol,
        )
        self.qp = make_qp(cfg.qp.solver, **qp_kw)
        self.w_dsp = np.asarray(cfg.qp.axis_weights, dtype=float)
        self.w_ssp = np.asarray(cfg.qp.axis_weights_ssp, dtype=float)
        tg = cfg.torso
        self.torso_pd = TorsoPD(
            kp=np.array([*tg.kp_pos, *tg.kp_rot], dtype=float),
            kd=np.array([*tg.kd_pos, *tg.kd_rot], dtype=float),
            mass=self.mass,
            g=cfg.g,
            ff_gain=tg.ff_gain,
            max_pos_error=tg.max_pos_error,
            max_rot_error=tg.max_rot_error,
        )
        bc = cfg.balance
        self.balance = (
            CopLimiter(
                margin_toe=bc.margin_toe,
                margin_heel=bc.margin_heel,
                sagittal_force_share=bc.sagittal_force_share,
                frontal_force_share_ssp=bc.frontal_force_share_ssp,
                frontal_force_share_dsp=bc.frontal_force_share_dsp,
                mu=bc.mu,
                lateral_weight=bc.lateral_weight,
            )
            if tg.law == "cop_limited"
            else None
        )
        self.sm = WalkingStateMachine(
            touchdown_force=cfg.contact.touchdown_force,
            early_touchdown_s=cfg.contact.early_touchdown_s,
            late_timeout=cfg.contact.late_timeout_s,
        )
        self.J_MJ = np.asarray(self.robot.J_MJ)
        self.J_MJ_T = np.ascontiguousarray(self.J_MJ.T)
        self.J_MJ_inv = np.asarray(self.robot.J_MJ_inv)
        self.sw_kp = np.asarray(cfg.swing.kp, dtype=float)
        self.sw_kd = np.asarray(cfg.swing.kd, dtype=float)
        self.st_kp = np.asarray(cfg.stance.kp, dtype=float)
        self.st_kd = np.asarray(cfg.stance.kd, dtype=float)
        self.q_stand = np.asarray(self.robot.stand_leg_qpos, dtype=float)
        self.com_height = cfg.com_height if cfg.com_height > 0 else self._stand_com_height()
        self._G = np.zeros((6, N_VARS))
        self._r = np.zeros((4, 3))
        self._fz_ub = np.zeros(4)
        self._motor_map = MotorMap(self.kin.J_points, self.J_MJ)  # T and J^T, in place
        # one QP problem, its arrays bound to the buffers above; per tick the rest is set
        self._prob = QPProblem(
            r=self._r,
            wrench_desired=np.zeros(6),
            T=self._motor_map.T,
            motor_limit=np.zeros(10),
            fz_ub=self._fz_ub,
            f0=np.zeros(N_VARS),
            G=self._G,
        )
        self._swing_q_d = [self.q_stand[:5].copy(), self.q_stand[5:].copy()]
        # a landed leg under blend.landing = "contact": its loaded time since touchdown and
        # where its foot touched down (world), held until it is loaded
        self._landing = cfg.blend.landing == "contact"
        self._ground_at_lowest = cfg.blend.landing_ground == "lowest_point"
        self._loaded_s = [math.inf, math.inf]
        self._land_pos = [np.zeros(3), np.zeros(3)]
        self._land_z = [0.0, 0.0]  # its ground (blend.landing_ground), before the press
        self._sunk = [0.0, 0.0]  # how far its target has sunk below that while off the ground
        self._touching = [True, True]
        self._leg_js = [slice(0, 5), slice(5, 10)]
        # Eq. 12's posture targets and gains over both legs (stance_torque does both at once)
        self._q_post = self.q_stand.copy()
        self._q_post[[0, 5]] = 0.0  # stance hip yaw holds the foot heading
        self._st_kp = np.tile(self.st_kp, 2)
        self._st_kd = np.tile(self.st_kd, 2)
        self.info = TickInfo()
        self.reset()

    # ------------------------------------------------------------------------------
    def _stand_com_height(self) -> float:
        d = self.robot.new_data()
        sole = min(d.site_xpos[i][2] for i in self.robot.contact_site_ids)
        return float(d.subtree_com[self.robot.torso_body_id][2] - sole)

    def reset(self) -> None:
        self.sm.reset()
        self._loaded_s = [math.inf, math.inf]
        # per leg, chosen at its last contact change (blend.fast_speed): its blend window and
        # whether its landing's ground is the lowest sole point
        self._blend_s = [self.cfg.blend.duration, self.cfg.blend.duration]
        self._lowest = [self._ground_at_lowest, self._ground_at_lowest]
        self._walk_speed = 0.0  # m/s, the CoM's horizontal speed averaged over WALK_SPEED_TAU_S
        self.f_last = np.tile([0.0, 0.0, self.mass * self.cfg.g / 4.0], 4)
        self.fail_count = 0
        self.faulted = False
        self.fault_reason = ""
        self.stand_target: np.ndarray | None = None
        self.stand_yaw = 0.0
        self.n_ticks = 0
        self.n_qp_solved = 0
        self.n_qp_failed = 0
        self.n_safe = 0
        self.foothold.reset()

    def fault(self, reason: str) -> None:
        self.faulted = True
        self.fault_reason = reason
        self.sm.fault()

    # ------------------------------------------------------------------------------
    def step(
        self,
        robot: RobotState,
        ref: Reference | None,
        tick: int,
        seq: int = 0,
        with_status: bool = True,
    ) -> tuple[MotorCommand, ControllerStatus | None, list[tuple[str, dict]]]:
        """One control tick. Never raises on bad numbers: they give the safe command.

        ``with_status=False``: no ControllerStatus (None) on a normal tick, for a caller
        that would not send it; the safe command always comes with one.
        """
        self.n_ticks += 1
        events: list[tuple[str, dict]] = []
        t = tick * self.dt
        qpos, qvel = robot.qpos, robot.qvel
        if not (_finite(qpos) and _finite(qvel)):
            events.append(("fault", {"reason": "non-finite robot state"}))
            return self._damp(robot, tick, seq, events)
        if ref is not None and ref.flags & _NO_ROBOT_REFERENCE == _NO_ROBOT_REFERENCE:
            ref = None  # a standby Reference made before the robot was known: stand alone
        if ref is not None and not _ref_finite(ref):
            events.append(("fault", {"reason": "non-finite reference"}))
            ref = None
        if self.faulted:
            return self._damp(robot, tick, seq, events)
        kin = self.kin
        kin.update(qpos, qvel, with_bias=True)
        R = kin.R
        tilt = math.acos(max(-1.0, min(1.0, R[2, 2])))
        if tilt > self.cfg.safety.max_tilt or robot.fallen:
            self.fault("fall")
            events.append(("fall", {"tilt": tilt}))
            return self._damp(robot, tick, seq, events)

        # -- state machine -----------------------------------------------------------------
        fz = robot.contact_force[:, 2].tolist()
        foot_force = (fz[0] + fz[1], fz[2] + fz[3])
        sm = self.sm
        sm.update(t, ref, foot_force, kin.foot_pos)
        events.extend(sm.events)
        self._schedule_blend(robot.com_vel)
        if self._landing:
            self._update_landing(t, foot_force)

        # -- Eq. 10: desired wrench ---------------------------------------------------------
        if self.stand_target is None:
            self.stand_target = np.array(
                [*(0.5 * (kin.foot_pos[0, :2] + kin.foot_pos[1, :2])), self.com_height]
            )
            self.stand_target[2] += 0.5 * (kin.foot_pos[0, 2] + kin.foot_pos[1, 2])
            self.stand_yaw = float(kin.rpy[2])
        if ref is None:
            p_d = self.stand_target
            v_d = np.zeros(3)
            rpy_d = np.array([0.0, 0.0, self.stand_yaw])
            ff = np.zeros(2)
        else:
            p_d = ref.com_pos
            if p_d[2] <= 0.2:  # a reference without height: keep the standing height
                p_d = p_d.copy()
                p_d[2] = self.stand_target[2]
            v_d = ref.com_vel
            rpy_d = ref.torso_rpy
            ff = ref.force_ff
        Fd = self.torso_pd.wrench(
            kin.com, robot.com_vel, kin.rpy, kin.omega_world, p_d, v_d, rpy_d, ff
        )

        # -- contact schedule and blend weights ----------------------------------------------
        bl = self.cfg.blend
        mg = self.mass * self.cfg.g
        fz_max = self.cfg.qp.fz_max
        swing_w = [0.0, 0.0]
        fz_ub = self._fz_ub
        loaded_s = self._loaded_s
        for leg in (LEFT, RIGHT):
            if sm.leg_mode[leg] == SWING:
                sig = sigmoid_blend(t - sm.leg_changed[leg], self._blend_s[leg], bl.width)
                load = 1.0 - sig  # unloading after liftoff
                swing_w[leg] = sig
            else:
                since = loaded_s[leg] if self._landing else t - sm.leg_changed[leg]
                sig = sigmoid_blend(since, self._blend_s[leg], bl.width)
                load = sig  # loading after touchdown
                swing_w[leg] = 1.0 - sig
            ub = fz_max if load >= 1.0 else load * 0.5 * mg
            fz_ub[2 * leg] = fz_ub[2 * leg + 1] = ub

        # -- balance: the wrench projected onto what the loaded feet can produce -------------
        info = self.info
        info.wrench_pd = Fd
        if self.balance is not None:
            pts = kin.point_pos.tolist()
            ub = fz_ub.tolist()
            min_ub = self.cfg.balance.min_load * 0.5 * mg
            feet = [
                (pts[2 * leg + 1], pts[2 * leg]) for leg in (LEFT, RIGHT) if ub[2 * leg] >= min_ub
            ]
            br = self.balance.limit(
                Fd, kin.com.tolist(), feet, float(kin.rpy[2]), mg, one_foot=len(feet) == 1
            )
            Fd = np.array(br.wrench)
            info.cop_desired, info.cop = br.cop_desired, br.cop
            info.balance_saturated = br.saturated

        # -- Eq. 11: force distribution ------------------------------------------------------
        qd_m = np.dot(self.J_MJ_inv, kin.qd)
        limit = torque_speed_limit(qd_m, out=qd_m)  # in place: the speeds are not used again
        np.subtract(kin.point_pos, kin.com, out=self._r)
        G = wrench_map(self._r, self._G)
        self._motor_map.update()  # T = -J_MJ^T J^T
        prob = self._prob
        prob.wrench_desired = Fd
        prob.motor_limit = limit * self.cfg.qp.motor_limit_fraction
        prob.f0 = self.f_last
        prob.weights = self.w_ssp if sm.state == "ssp" else self.w_dsp
        res = self.qp.solve(prob)
        info.qp_iterations = res.iterations
        info.qp_solve_time = res.solve_time
        if res.ok:
            f = res.f
            self.f_last = f
            self.fail_count = 0
            info.qp_status = QP_SOLVED
            self.n_qp_solved += 1
        else:
            self.n_qp_failed += 1
            self.fail_count += 1
            if self.fail_count > self.cfg.qp.fail_ticks:
                self.fault(f"QP failed {self.fail_count} ticks ({res.status})")
                events.append(("fault", {"reason": self.fault_reason}))
                return self._damp(robot, tick, seq, events)
            f = self.f_last * (fz_ub.repeat(3) > 0)  # reuse, but never on a swing point
            info.qp_status = QP_REUSED

        # -- Eq. 12 / Eq. 13-15 and the blend -------------------------------------------------
        info.foothold_shift = (0.0, 0.0)  # set by a recovery step of a swinging leg
        q, qd, bias = kin.q, kin.qd, kin.bias
        # Eq. 12 for both legs, then Eq. 15 and the blend on the (partly) swinging ones
        tau = stance_torque(self._motor_map.JT, f, q, qd, self._q_post, self._st_kp, self._st_kd)
        if self.cfg.stance.gravity_compensation:
            tau += bias
        gc_sw = self.cfg.swing.gravity_compensation
        for leg in (LEFT, RIGHT):
            w = swing_w[leg]  # 0 (stance) or 1 (swing) outside the blend windows
            if w > 0.0:
                js = self._leg_js[leg]
                q_d, qd_d = self._swing_joint_targets(leg, ref, t, robot, float(rpy_d[2]))
                tau_sw = swing_pd(q_d, qd_d, q[js], qd[js], self.sw_kp, self.sw_kd)
                if gc_sw:
                    tau_sw += bias[js]
                tau[js] = tau_sw if w == 1.0 else (1.0 - w) * tau[js] + w * tau_sw

        if self.foothold.events:
            events.extend(self.foothold.events)
            self.foothold.events.clear()
        tau_m = np.dot(self.J_MJ_T, tau)
        # np.clip(tau_m, -limit, limit) as two ufuncs (np.clip dispatch costs more than the clip)
        np.maximum(tau_m, -limit, out=tau_m)
        np.minimum(tau_m, limit, out=tau_m)
        if not _finite(tau_m):
            events.append(("fault", {"reason": "non-finite torque"}))
            return self._damp(robot, tick, seq, events)

        info.f = f
        info.wrench_desired = Fd
        info.wrench_achieved = np.dot(G, f)
        info.tau_joint = tau
        info.tau_motor = tau_m
        info.motor_limit = limit
        info.fz_ub = fz_ub.copy()
        info.safe = False
        cmd = MotorCommand(
            seq=seq, tick=tick, t=t, torque=tau_m, state_tick=robot.tick, mode=ControlMode.TORQUE
        )
        if not with_status:
            return cmd, None, events
        status = ControllerStatus(
            seq=seq,
            tick=tick,
            t=t,
            qp_status=info.qp_status,
            qp_iterations=res.iterations,
            qp_solve_time=res.solve_time,
            wrench_desired=Fd,
            wrench_achieved=info.wrench_achieved,
            contact_schedule=fz_ub > 0.0,
            state=sm.state,
            cop_desired=np.array(info.cop_desired),
            cop=np.array(info.cop),
            balance_saturated=info.balance_saturated,
            foothold_shift=np.array(info.foothold_shift),
        )
        return cmd, status, events

    def _damp(
        self, robot: RobotState, tick: int, seq: int, events: list
    ) -> tuple[MotorCommand, ControllerStatus, list[tuple[str, dict]]]:
        self.n_safe += 1
        cmd, status = damping_command(
            robot, tick, self.dt, seq, self.J_MJ_inv, self.robot.dof_idx,
            self.cfg.safety.damping_kd, self.info,
        )  # fmt: skip
        return cmd, status, events

    def _schedule_blend(self, com_vel: np.ndarray) -> None:
        """blend.fast_speed: each contact change's blend window and landing ground."""
        bl = self.cfg.blend
        vx, vy = float(com_vel[0]), float(com_vel[1])
        self._walk_speed += self.dt / WALK_SPEED_TAU_S * (math.hypot(vx, vy) - self._walk_speed)
        for kind, payload in self.sm.events:
            if kind not in ("touchdown", "step_start"):
                continue
            leg = payload["side"] if kind == "touchdown" else payload["swing"]
            fast = bl.fast_speed is not None and self._walk_speed >= bl.fast_speed
            self._blend_s[leg] = bl.fast_duration if fast else bl.duration
            self._lowest[leg] = fast or self._ground_at_lowest

    def _update_landing(self, t: float, foot_force: tuple[float, float]) -> None:
        """blend.landing = "contact": a landed leg's load grows with its loaded time."""
        sm, bl = self.sm, self.cfg.blend
        for kind, payload in sm.events:
            if kind == "touchdown":
                leg = payload["side"]
                self._loaded_s[leg] = 0.0
                self._sunk[leg] = 0.0
                pos = self._land_pos[leg]
                pos[:] = self.kin.foot_pos[leg]
                if self._lowest[leg]:
                    pos[2] = self._foot_z(leg, min)
                self._land_z[leg] = float(pos[2])
                pos[2] -= self.cfg.blend.landing_press
            elif kind == "step_start":
                self._loaded_s[payload["swing"]] = math.inf
        sink = bl.landing_sink_speed * self.dt
        for leg in (LEFT, RIGHT):
            if sm.leg_mode[leg] == SWING or self._loaded_s[leg] >= self._blend_s[leg]:
                continue
            z = self._foot_z(leg, max) if self._lowest[leg] else self.kin.foot_pos[leg, 2]
            touching = foot_force[leg] > bl.landing_force or (
                float(z) - self._land_z[leg] <= bl.landing_lift
            )
            self._touching[leg] = touching
            if touching or t - sm.leg_changed[leg] >= bl.landing_timeout:  # then loads anyway
                self._loaded_s[leg] += self.dt
            if not touching:
                self._sunk[leg] += sink

    def _foot_z(self, leg: int, which: Callable[[float, float], float]) -> float:
        """``which`` (min or max) of the heights of the leg's toe and heel points."""
        pts = self.kin.point_pos
        return float(which(pts[2 * leg, 2], pts[2 * leg + 1, 2]))

    # ------------------------------------------------------------------------------
    def _swing_joint_targets(
        self, leg: int, ref: Reference | None, t: float, robot: RobotState, yaw_d: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Desired joint angles/velocities of a leg that is (partly) swinging."""
        st = self.sm.step
        kin = self.kin
        if st is None or st.swing != leg:
            if not self._landing:
                # blending out after touchdown: hold the last swing joint target
                return self._swing_q_d[leg], np.zeros(5)
            # landing: hold the foot where it touched down, pressed in; while it is off the
            # ground its target sinks at the late touchdown's speed (a foot left hovering, in
            # a double support the QP counts on, lets the robot roll over the other foot)
            pos = self._land_pos[leg].copy()
            pos[2] -= self._sunk[leg]
            v_rel = -np.dot(kin.J_feet_base[leg], robot.qvel[:6])
            if not self._touching[leg]:
                v_rel[2] -= self.cfg.blend.landing_sink_speed
            q_d, qd_d = self.ik.solve_with_rate(
                leg, pos, v_rel, FD_DT, robot.qpos[:3], kin.R, yaw_d
            )
            self._swing_q_d[leg] = q_d
            return q_d, qd_d
        sc = self.cfg.swing
        p_f = self.foothold.target(leg, st, ref, robot, self.kin, self.info)
        z_cl = ref.z_cl if ref is not None else self.cfg.gait.z_cl
        p_i = st.p_start
        pos, vel = swing_target(
            st.s, p_i, p_f, z_cl, st.s_rate, sc.touchdown_descent, sc.touchdown_speed
        )
        if st.late_since is not None:
            pos[2] -= sc.late_descent_speed * (t - st.late_since)
            vel[:] = 0.0
            vel[2] = -sc.late_descent_speed
        self.info.swing_target = pos
        # velocity of the target relative to the torso-fixed leg base
        v_rel = vel - np.dot(kin.J_feet_base[leg], robot.qvel[:6])
        q_d, qd_d = self.ik.solve_with_rate(leg, pos, v_rel, FD_DT, robot.qpos[:3], kin.R, yaw_d)
        self._swing_q_d[leg] = q_d
        return q_d, qd_d


def _finite(x: np.ndarray) -> bool:
    """np.isfinite(x).all() for a 1-D x; a finite sum (the cheap test) means all are finite."""
    return math.isfinite(sum(x.tolist())) or bool(np.isfinite(x).all())


def _ref_finite(ref: Reference) -> bool:
    # One sum over every checked value: a NaN or inf anywhere makes it non-finite, and only
    # then (or if finite values overflow it) are the fields tested one by one.
    total = (
        sum(ref.com_pos.tolist())
        + sum(ref.com_vel.tolist())
        + sum(ref.force_ff.tolist())
        + sum(ref.torso_rpy.tolist())
        + sum(ref.foothold.tolist())
        + ref.s
        + ref.t_ssp
        + ref.z_cl
    )
    return math.isfinite(total) or bool(
        _finite(ref.com_pos)
        and _finite(ref.com_vel)
        and _finite(ref.force_ff)
        and _finite(ref.torso_rpy)
        and _finite(ref.foothold)
        and math.isfinite(ref.s)
        and math.isfinite(ref.t_ssp)
        and math.isfinite(ref.z_cl)
    )


__all__ = ["ControllerCore", "Phase"]
