"""The simulator's pure core: MuJoCo physics, the motor model, pushes, fall detection.

No I/O, no clocks, no Zenoh. ``SimCore.state()`` is RobotState(k); ``step(command)`` applies
MotorCommand(k) for one physics step and returns RobotState(k + 1) (DESIGN section 5).

Stepping is split as MuJoCo allows (``mj_step1`` / ``mj_step2``): after ``mj_step1`` the data
holds the kinematics, CoM and contacts of the current state, which is what RobotState(k)
reports; the command goes into ``ctrl``; ``mj_step2`` computes forces and integrates. So a tick
costs one ``mj_step``. What RobotState(k + 1) reports about the interval [k, k + 1] (motor
torques and contact forces) is what acted during that step.

The tick counter is the lockstep clock: ``reset`` restores the physics to a keyframe but the
tick keeps counting, so consumers waiting for tick k + 1 are never confused by a reset.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from common.messages import ControlMode, MotorCommand, RobotState
from common.robot import RobotModel, load_robot
from services.sim.config import SimConfig
from services.sim.motor_model import MotorModel


@dataclass
class SimEvent:
    kind: str  # an EVENT_KINDS name: fall, push, estop, reset, fault
    tick: int
    payload: dict = field(default_factory=dict)


class SimCore:
    def __init__(self, cfg: SimConfig | None = None, robot: RobotModel | None = None) -> None:
        self.cfg = cfg or SimConfig()
        self.robot = robot or load_robot()
        # Own copy: the cached RobotModel is shared (controller, renderer) and must stay intact.
        self.model: mujoco.MjModel = copy.copy(self.robot.model)
        self.model.opt.timestep = self.cfg.timing.dt
        self.data = mujoco.MjData(self.model)
        self._warn_count = self.data.warning.number
        r = self.robot
        self.dt = float(self.model.opt.timestep)
        self._dof = np.asarray(r.dof_idx)
        self._torso = r.torso_body_id
        self._floor = r.floor_geom_id
        self._foot_sites = np.asarray(r.foot_site_ids)
        self._foot_bodies = np.asarray(r.foot_body_ids)
        # geom id -> contact point index (CONTACT_POINTS order), -1 for every other geom
        self._geom_cp = np.full(self.model.ngeom, -1, dtype=int)
        self._geom_cp[np.asarray(r.contact_geom_ids)] = np.arange(4)
        self.motors = MotorModel(len(r.actuator_ids))
        self._motor_vel = np.zeros(len(r.actuator_ids))
        self._joint_vel = np.zeros(len(r.dof_idx))
        self._cf = np.zeros((4, 3))
        self._f6 = np.zeros(6)
        self._cf_rows = np.zeros((16, 4))  # force (contact frame) and sign per foot contact
        self._cf_idx = np.zeros(16, dtype=int)
        self._cf_cp = np.zeros(16, dtype=int)
        self._push_force = np.zeros(6)
        self._push_ticks = 0
        self._state: RobotState | None = None
        self._warnings = 0
        self.tick = 0
        self.estopped = False
        self.fallen = False
        self.fall_reason = ""
        self.events: list[SimEvent] = []
        self.counters: dict[str, int] = {
            "nonfinite_commands": 0,
            "saturated_ticks": 0,
            "damping_ticks": 0,
            "physics_warnings": 0,
            "bad_mode": 0,
        }
        self._reset_physics(self.cfg.sim.keyframe)

    # -- state --------------------------------------------------------------------------
    def state(self) -> RobotState:
        """RobotState of the current tick (built once per tick)."""
        if self._state is None:
            d = self.data
            self._state = RobotState(
                tick=self.tick,
                t=self.tick * self.dt,
                qpos=d.qpos.copy(),
                qvel=d.qvel.copy(),
                motor_torque=self.motors.torque.copy(),
                contact_force=self._cf.copy(),
                com_pos=d.subtree_com[self._torso].copy(),
                com_vel=d.subtree_linvel[self._torso].copy(),
                foot_pos=d.site_xpos[self._foot_sites],
                foot_quat=d.xquat[self._foot_bodies],
                fallen=self.fallen,
            )
        return self._state

    # -- stepping -----------------------------------------------------------------------
    def step(self, command: MotorCommand | None) -> RobotState:
        """Apply ``command`` (None: no valid command -> joint damping) for one step."""
        m, d = self.model, self.data
        np.copyto(self._motor_vel, d.actuator_velocity)  # tendon velocity = motor velocity
        np.take(d.qvel, self._dof, out=self._joint_vel)
        if self.estopped:
            tau = self._damp(self.cfg.sim.estop_damping)
        elif command is None:
            tau = self._damp(self.cfg.sim.stale_damping)
        elif command.mode == ControlMode.TORQUE:
            tau = self.motors.apply(command.torque, self._motor_vel)
        elif command.mode == ControlMode.DAMPING:
            tau = self._damp(self.cfg.sim.estop_damping)
        elif command.mode == ControlMode.ZERO:
            tau = self.motors.zero()
        else:
            self.counters["bad_mode"] += 1
            tau = self._damp(self.cfg.sim.estop_damping)
        d.ctrl[:] = tau
        if self._push_ticks > 0:
            d.xfrc_applied[self._torso] = self._push_force
            self._push_ticks -= 1
        else:
            d.xfrc_applied[self._torso] = 0.0
        mujoco.mj_step2(m, d)
        self._contact_forces()  # contacts of state k, forces of the step k -> k + 1
        mujoco.mj_step1(m, d)
        mujoco.mj_subtreeVel(m, d)
        self.tick += 1
        self._state = None
        self.counters["nonfinite_commands"] = self.motors.nonfinite
        self.counters["saturated_ticks"] = self.motors.saturated
        self._check_warnings()
        self._check_fall()
        return self.state()

    def _damp(self, c: float) -> np.ndarray:
        self.counters["damping_ticks"] += 1
        return self.motors.damping(self._joint_vel, self._motor_vel, c)

    def _contact_forces(self) -> None:
        """World-frame force of the floor on each toe/heel sphere (CONTACT_POINTS order)."""
        cf = self._cf
        cf[:] = 0.0
        d = self.data
        if d.ncon == 0:
            return
        rows = self._cf_rows
        k = 0
        for i, (g1, g2) in enumerate(d.contact.geom.tolist()):
            if g1 == self._floor:
                cp, sign = self._geom_cp[g2], 1.0  # the normal points from geom1 to geom2
            elif g2 == self._floor:
                cp, sign = self._geom_cp[g1], -1.0
            else:
                continue
            if cp < 0 or k == rows.shape[0]:
                continue
            mujoco.mj_contactForce(self.model, d, i, self._f6)
            rows[k, :3] = self._f6[:3]
            rows[k, 3] = sign
            self._cf_idx[k] = i
            self._cf_cp[k] = cp
            k += 1
        if k:
            frames = d.contact.frame[self._cf_idx[:k]].reshape(k, 3, 3)
            # contact frame rows are the axes (normal first): world force = frame^T f
            world = np.einsum("ni,nij->nj", rows[:k, :3] * rows[:k, 3:4], frames)
            np.add.at(cf, self._cf_cp[:k], world)

    def _check_warnings(self) -> None:
        total = int(self._warn_count.sum())  # a view into mjData.warning (no Python loop)
        if total > self._warnings:
            names = [mujoco.mjtWarning(i).name for i, c in enumerate(self._warn_count) if c]
            self.counters["physics_warnings"] += total - self._warnings
            self._warnings = total
            self.events.append(
                SimEvent("fault", self.tick, {"reason": "physics_warning", "warnings": names})
            )

    def _check_fall(self) -> None:
        if self.fallen:
            return
        f = self.cfg.sim.fall
        d = self.data
        reason = ""
        height = float(d.qpos[2])
        tilt = math.acos(max(-1.0, min(1.0, float(d.xmat[self._torso][8]))))
        if height < f.min_torso_height:
            reason = "torso_height"
        elif tilt > f.max_tilt:
            reason = "tilt"
        elif f.non_foot_contact:
            for i in range(d.ncon):
                g1, g2 = d.contact.geom[i]
                other = g2 if g1 == self._floor else g1 if g2 == self._floor else -1
                if other >= 0 and self._geom_cp[other] < 0:
                    reason = "contact:" + (
                        mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, other)
                        or f"geom{other}"
                    )
                    break
        if reason:
            self.fallen = True
            self.fall_reason = reason
            self._state = None
            self.events.append(
                SimEvent("fall", self.tick, {"reason": reason, "height": height, "tilt": tilt})
            )

    # -- operations (the node's ctl ops) ----------------------------------------------
    def reset(self, keyframe: str | None = None) -> RobotState:
        """Physics back to ``keyframe`` (default cfg.sim.keyframe); the tick keeps counting."""
        name = keyframe or self.cfg.sim.keyframe
        self._reset_physics(name)
        self.events.append(SimEvent("reset", self.tick, {"keyframe": name}))
        return self.state()

    def _reset_physics(self, keyframe: str) -> None:
        m, d = self.model, self.data
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if key < 0:
            raise ValueError(f"sim: no keyframe {keyframe!r} in {self.robot.xml_path.name}")
        mujoco.mj_resetDataKeyframe(m, d, key)
        self._push_ticks = 0
        self._push_force[:] = 0.0
        self.motors.zero()
        mujoco.mj_forward(m, d)  # contact forces of the keyframe at zero torque
        self._contact_forces()
        mujoco.mj_subtreeVel(m, d)
        self._warnings = int(self._warn_count.sum())
        self.fallen = False
        self.fall_reason = ""
        self._state = None

    def push(
        self,
        force: list[float] | np.ndarray | None = None,
        duration: float | None = None,
        torque: list[float] | np.ndarray | None = None,
    ) -> dict:
        """External force [N] (and torque [N m]) on the torso CoM, world frame, for a duration."""
        p = self.cfg.sim.push
        f = np.asarray(p.force if force is None else force, dtype=float)
        tq = np.zeros(3) if torque is None else np.asarray(torque, dtype=float)
        dur = float(p.duration if duration is None else duration)
        if f.shape != (3,) or tq.shape != (3,):
            raise ValueError("push: force and torque must be 3 numbers")
        if not (np.isfinite(f).all() and np.isfinite(tq).all() and math.isfinite(dur)):
            raise ValueError("push: non-finite force, torque or duration")
        if np.linalg.norm(f) > p.max_force:
            raise ValueError(f"push: |force| {np.linalg.norm(f):.1f} N > max {p.max_force} N")
        if not 0.0 < dur <= p.max_duration:
            raise ValueError(f"push: duration {dur} s outside (0, {p.max_duration}]")
        self._push_force[:3] = f
        self._push_force[3:] = tq
        self._push_ticks = max(1, round(dur / self.dt))
        payload = {
            "force": f.tolist(),
            "torque": tq.tolist(),
            "duration": dur,
            "ticks": self._push_ticks,
        }
        self.events.append(SimEvent("push", self.tick, payload))
        return payload

    def estop(self) -> None:
        if not self.estopped:
            self.estopped = True
            self.events.append(SimEvent("estop", self.tick, {"active": True}))

    def clear_estop(self) -> None:
        if self.estopped:
            self.estopped = False
            self.events.append(SimEvent("estop", self.tick, {"active": False}))

    def pop_events(self) -> list[SimEvent]:
        out, self.events = self.events, []
        return out

    @property
    def pushing(self) -> bool:
        return self._push_ticks > 0
