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
from typing import NamedTuple

import mujoco
import numpy as np

from common.messages import ControlMode, MotorCommand, RobotState
from common.robot import RobotModel, load_robot
from services.sim.config import SimConfig
from services.sim.motor_model import MotorModel

_TORQUE, _DAMPING, _ZERO = ControlMode.TORQUE, ControlMode.DAMPING, ControlMode.ZERO
_MAX_FOOT_CONTACTS = 16  # contacts of the floor with the toe/heel spheres taken per step
_MAX_CONTACT_SETS = 1024  # distinct contact lists remembered (a bound, never reached standing)


@dataclass
class SimEvent:
    kind: str  # an EVENT_KINDS name: fall, push, estop, reset, fault
    tick: int
    payload: dict = field(default_factory=dict)


class _Contacts(NamedTuple):
    """What a list of contacts means for the sim, from its geom pairs alone."""

    # (contact index, contact point, sign) of the first _MAX_FOOT_CONTACTS floor-sphere
    # contacts; sign -1.0 when the floor is geom2 (the normal points from geom1 to geom2)
    feet: tuple[tuple[int, int, float], ...]
    other: int  # the first other geom touching the floor (a fall), -1 if none


def _rows(arr: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """A view of the rows ``ids`` (two distinct indices) of ``arr``: ``arr[ids]`` without
    the copy, so a RobotState can be built from it every tick at no cost."""
    i0, i1 = (int(i) for i in ids)
    if i0 == i1:
        raise ValueError(f"sim: rows {i0} and {i1} must differ")
    return arr[i0 :: i1 - i0][:2]  # a strided view: rows i0 and i1, either order


class SimCore:
    def __init__(self, cfg: SimConfig | None = None, robot: RobotModel | None = None) -> None:
        self.cfg = cfg or SimConfig()
        self.robot = robot or load_robot()
        # Own copy: the cached RobotModel is shared (controller, renderer) and must stay intact.
        self.model: mujoco.MjModel = copy.copy(self.robot.model)
        self.model.opt.timestep = self.cfg.timing.dt
        self.data = mujoco.MjData(self.model)
        d = self.data
        r = self.robot
        self.dt = float(self.model.opt.timestep)
        self._dof = np.asarray(r.dof_idx)
        self._torso = r.torso_body_id
        self._floor = r.floor_geom_id
        # geom id -> contact point index (CONTACT_POINTS order), -1 for every other geom
        geom_cp = np.full(self.model.ngeom, -1, dtype=int)
        geom_cp[np.asarray(r.contact_geom_ids)] = np.arange(4)
        self._geom_cp: list[int] = geom_cp.tolist()
        self._contact_sets: dict[bytes, _Contacts] = {}
        # Views into mjData, made once: an mjData attribute builds a new array object on
        # every access, and its buffers never move (mj_resetData* rewrites them in place).
        self._qpos = d.qpos
        self._qvel = d.qvel
        self._ctrl = d.ctrl
        self._motor_vel = d.actuator_velocity  # tendon velocity = motor velocity
        self._torso_xfrc = d.xfrc_applied[self._torso]
        self._torso_zz = d.xmat[self._torso, 8:9]  # z component of the torso z axis
        self._com_pos = d.subtree_com[self._torso]
        self._com_vel = d.subtree_linvel[self._torso]
        self._foot_pos = _rows(d.site_xpos, r.foot_site_ids)
        self._foot_quat = _rows(d.xquat, r.foot_body_ids)
        self._warn_count = d.warning.number
        self.motors = MotorModel(len(r.actuator_ids))
        self._joint_vel = np.zeros(len(r.dof_idx))
        self._cf = np.zeros((4, 3))
        self._cf_flat = self._cf.reshape(12)  # a view
        self._f6 = np.zeros(6)
        self._push_force = np.zeros(6)
        self._push_ticks = 0
        # sim.push.schedule as (tick, force, duration), by time
        self._schedule = sorted(
            (round(t / self.dt), [fx, fy, fz], dur)
            for t, fx, fy, fz, dur in self.cfg.sim.push.schedule
        )
        self._next_push = 0
        self._state: RobotState | None = None
        self._warnings = 0
        self._warn_seen = b""  # warning counts at the last check (bytes: a cheap compare)
        self._damping_ticks = 0
        self._physics_warnings = 0
        self._bad_mode = 0
        self.tick = 0
        self.estopped = False
        self.fallen = False
        self.fall_reason = ""
        self.events: list[SimEvent] = []
        self._reset_physics(self.cfg.sim.keyframe)

    @property
    def counters(self) -> dict[str, int]:
        """Health counters, gathered when asked (Health runs at a few Hz, the tick at 1 kHz)."""
        return {
            "nonfinite_commands": self.motors.nonfinite,
            "saturated_ticks": self.motors.saturated,
            "damping_ticks": self._damping_ticks,
            "physics_warnings": self._physics_warnings,
            "bad_mode": self._bad_mode,
        }

    # -- state --------------------------------------------------------------------------
    def state(self) -> RobotState:
        """RobotState of the current tick (built once per tick)."""
        if self._state is None:
            # No copies: a RobotState copies its arrays into its own read-only block.
            self._state = RobotState(
                tick=self.tick,
                t=self.tick * self.dt,
                qpos=self._qpos,
                qvel=self._qvel,
                motor_torque=self.motors.torque,
                contact_force=self._cf,
                com_pos=self._com_pos,
                com_vel=self._com_vel,
                foot_pos=self._foot_pos,
                foot_quat=self._foot_quat,
                fallen=self.fallen,
            )
        return self._state

    # -- stepping -----------------------------------------------------------------------
    def step(self, command: MotorCommand | None) -> RobotState:
        """Apply ``command`` (None: no valid command -> joint damping) for one step."""
        m, d = self.model, self.data
        motor_vel = self._motor_vel
        if self.estopped:
            tau = self._damp(self.cfg.sim.estop_damping)
        elif command is None:
            tau = self._damp(self.cfg.sim.stale_damping)
        else:
            mode = command.mode
            if mode == _TORQUE:
                tau = self.motors.apply(command.torque, motor_vel)
            elif mode == _DAMPING:
                tau = self._damp(self.cfg.sim.estop_damping)
            elif mode == _ZERO:
                tau = self.motors.zero()
            else:
                self._bad_mode += 1
                tau = self._damp(self.cfg.sim.estop_damping)
        np.copyto(self._ctrl, tau)
        if (
            self._next_push < len(self._schedule)
            and self.tick >= self._schedule[self._next_push][0]
        ):
            _, f, dur = self._schedule[self._next_push]
            self._next_push += 1
            self.push(f, dur)
        if self._push_ticks > 0:
            np.copyto(self._torso_xfrc, self._push_force)
            self._push_ticks -= 1
        else:
            self._torso_xfrc.fill(0.0)
        mujoco.mj_step2(m, d)
        self._contact_forces()  # contacts of state k, forces of the step k -> k + 1
        mujoco.mj_step1(m, d)
        mujoco.mj_subtreeVel(m, d)
        self.tick += 1
        self._state = None
        self._check_warnings()
        self._check_fall()
        return self.state()

    def _damp(self, c: float) -> np.ndarray:
        self._damping_ticks += 1
        np.take(self._qvel, self._dof, out=self._joint_vel)
        return self.motors.damping(self._joint_vel, self._motor_vel, c)

    def _contacts(self) -> _Contacts:
        """The meaning of the current contact list, remembered by its geom pairs.

        A standing or walking robot cycles through a handful of contact lists, so the
        classification (a Python loop over the contacts) runs once per distinct list.
        """
        key = self.data.contact.geom.tobytes()  # (ncon, 2) geom ids: the whole input
        found = self._contact_sets.get(key)
        if found is None:
            if len(self._contact_sets) >= _MAX_CONTACT_SETS:
                self._contact_sets.clear()
            found = self._contact_sets[key] = self._classify(self.data.contact.geom.tolist())
        return found

    def _classify(self, pairs: list[list[int]]) -> _Contacts:
        floor, geom_cp = self._floor, self._geom_cp
        feet: list[tuple[int, int, float]] = []
        other = -1
        for i, (g1, g2) in enumerate(pairs):
            if g1 == floor:
                g, sign = g2, 1.0  # the normal points from geom1 to geom2
            elif g2 == floor:
                g, sign = g1, -1.0
            else:
                continue
            cp = geom_cp[g]
            if cp >= 0:
                if len(feet) < _MAX_FOOT_CONTACTS:
                    feet.append((i, cp, sign))
            elif other < 0:
                other = g
        return _Contacts(tuple(feet), other)

    def _contact_forces(self) -> None:
        """World-frame force of the floor on each toe/heel sphere (CONTACT_POINTS order).

        Plain float arithmetic: with four contacts the numpy version spent its time in
        call overhead. The sums run in the order einsum and np.add.at ran them (each
        component f0 r0 + f1 r1 + f2 r2, then the contacts of a sphere in contact order), so
        the forces are the same to the bit.
        """
        feet = self._contacts().feet if self.data.ncon else ()
        if not feet:
            self._cf.fill(0.0)
            return
        m, d, f6 = self.model, self.data, self._f6
        frames = d.contact.frame
        acc = [0.0] * 12
        for i, cp, sign in feet:
            mujoco.mj_contactForce(m, d, i, f6)
            f0, f1, f2 = f6.item(0) * sign, f6.item(1) * sign, f6.item(2) * sign
            # contact frame rows are the axes (normal first): world force = frame^T f
            r = frames[i].tolist()
            j = 3 * cp
            acc[j] += f0 * r[0] + f1 * r[3] + f2 * r[6]
            acc[j + 1] += f0 * r[1] + f1 * r[4] + f2 * r[7]
            acc[j + 2] += f0 * r[2] + f1 * r[5] + f2 * r[8]
        self._cf_flat[:] = acc

    def _check_warnings(self) -> None:
        # Counts only change when MuJoCo warns: compare bytes (cheap) before summing.
        seen = self._warn_count.tobytes()  # a view into mjData.warning
        if seen == self._warn_seen:
            return
        self._warn_seen = seen
        total = int(self._warn_count.sum())
        if total > self._warnings:
            names = [mujoco.mjtWarning(i).name for i, c in enumerate(self._warn_count) if c]
            self._physics_warnings += total - self._warnings
            self._warnings = total
            self.events.append(
                SimEvent("fault", self.tick, {"reason": "physics_warning", "warnings": names})
            )

    def _check_fall(self) -> None:
        if self.fallen:
            return
        f = self.cfg.sim.fall
        reason = ""
        height = self._qpos.item(2)
        tilt = math.acos(max(-1.0, min(1.0, self._torso_zz.item(0))))
        if height < f.min_torso_height:
            reason = "torso_height"
        elif tilt > f.max_tilt:
            reason = "tilt"
        elif f.non_foot_contact and self.data.ncon:
            other = self._contacts().other
            if other >= 0:
                reason = "contact:" + (
                    mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, other) or f"geom{other}"
                )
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
        self._warn_seen = self._warn_count.tobytes()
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
