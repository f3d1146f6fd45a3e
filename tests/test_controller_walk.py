"""Closed-loop acceptance of the whole-body controller (issue 5), in lockstep, in process.

Real parts: the simulator core (MuJoCo + motor model), the controller core (Clarabel QP),
the scripted H-LIP reference. Lockstep order per tick k (DESIGN section 5): the sim has
RobotState(k); the controller answers it with Reference(k-1); the reference makes
Reference(k) from RobotState(k-1); the sim steps with MotorCommand(k).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from common.config import load
from common.robot import load_robot, torque_speed_limit
from services.controller.config import ControllerConfig
from services.controller.core import ControllerCore
from services.scripted_reference.core import ScriptedConfig, ScriptedReference
from services.sim.config import SimConfig
from services.sim.core import SimCore

OMEGA = math.sqrt(9.81 / 0.58)
H = 0.58


@dataclass
class LoopRecord:
    ticks: int = 0
    fell: bool = False
    fall_tick: int = -1
    faulted: bool = False
    t: list[float] = field(default_factory=list)
    com: list[np.ndarray] = field(default_factory=list)
    com_vel: list[np.ndarray] = field(default_factory=list)
    ref_dcm: list[np.ndarray] = field(default_factory=list)
    walking: list[bool] = field(default_factory=list)
    max_torque_excess: float = 0.0  # max(|tau_m| - limit) over the run (<= 0 is fine)
    qp_solved: int = 0
    qp_total: int = 0
    touchdowns: int = 0
    late_or_timeout: int = 0
    early: int = 0

    def arrays(self):
        return np.array(self.t), np.array(self.com), np.array(self.com_vel)

    def dcm_error_rms(self) -> np.ndarray:
        """RMS of (xi_robot - xi_ref) / h over the walking ticks, (sagittal, frontal)."""
        com = np.array(self.com)[:, :2]
        vel = np.array(self.com_vel)[:, :2]
        xi = com + vel / OMEGA
        ref = np.array(self.ref_dcm)
        mask = np.array(self.walking)
        err = (xi[mask] - ref[mask]) / H
        return np.sqrt(np.mean(err**2, axis=0))


def run_closed_loop(
    seconds: float,
    scripted: ScriptedConfig,
    overrides: tuple[str, ...] = (),
    push: tuple[float, list[float], float] | None = None,
    record_every: int = 10,
) -> LoopRecord:
    cfg = load(ControllerConfig, overrides=list(overrides), env={})
    sim = SimCore(load(SimConfig, env={}))
    ctl = ControllerCore(cfg)
    robot = load_robot()
    dof = np.asarray(robot.dof_idx)
    sref = ScriptedReference(scripted, sim.state())
    rec = LoopRecord()
    prev_state = None
    ref_prev = None
    n = round(seconds / cfg.timing.dt)
    push_tick = round(push[0] / cfg.timing.dt) if push else -1
    for k in range(n):
        st = sim.state()
        cmd, status, events = ctl.step(st, ref_prev, k)
        # torque-speed limits, checked independently of the controller's own clip
        lim = torque_speed_limit(robot.motor_velocity(st.qvel[dof]))
        rec.max_torque_excess = max(rec.max_torque_excess, float(np.max(np.abs(cmd.torque) - lim)))
        if not ctl.info.safe:
            rec.qp_total += 1
            rec.qp_solved += int(status.qp_status == 0)
        for kind, payload in events:
            if kind == "touchdown":
                rec.touchdowns += 1
                rec.late_or_timeout += int(payload["timing"] in ("late", "timeout"))
                rec.early += int(payload["timing"] == "early")
        ref = sref.step(k, prev_state)
        if k % record_every == 0:
            rec.t.append(k * cfg.timing.dt)
            rec.com.append(st.com_pos.copy())
            rec.com_vel.append(st.com_vel.copy())
            if ref_prev is not None:
                rec.ref_dcm.append(ref_prev.com_pos[:2] + ref_prev.com_vel[:2] / OMEGA)
            else:
                rec.ref_dcm.append(st.com_pos[:2].copy())
            rec.walking.append(sref.mode == "walk")
        ref_prev = ref
        prev_state = st
        if k == push_tick:
            sim.push(force=push[1], duration=push[2])
        sim.step(cmd)
        rec.ticks = k + 1
        if sim.fallen:
            rec.fell = True
            rec.fall_tick = k
            break
        if ctl.faulted:
            rec.faulted = True
            break
    return rec


def _assert_ok(rec: LoopRecord, seconds: float) -> None:
    assert not rec.fell, f"fell at t={rec.fall_tick / 1000:.3f} s"
    assert not rec.faulted
    assert rec.ticks == round(seconds * 1000)
    assert rec.max_torque_excess <= 1e-9, f"motor torque over its limit by {rec.max_torque_excess}"
    assert rec.qp_solved / rec.qp_total > 0.999, f"QP solved {rec.qp_solved}/{rec.qp_total}"
    print(
        f"QP solved {rec.qp_solved}/{rec.qp_total} ticks; max |tau_m| - limit "
        f"{rec.max_torque_excess:+.3f} N m"
    )


# ----------------------------------------------------------------------------------------
@pytest.mark.slow
def test_stands_10_s():
    rec = run_closed_loop(10.0, ScriptedConfig(walk=False))
    _assert_ok(rec, 10.0)
    _, com, vel = rec.arrays()
    # standing still: the CoM stays put and at height
    assert np.max(np.abs(com[:, :2] - com[0, :2])) < 0.01
    assert np.max(np.abs(com[:, 2] - H)) < 0.01
    assert np.max(np.abs(vel[-100:])) < 0.01


@pytest.mark.slow
def test_steps_in_place_20_s():
    rec = run_closed_loop(21.0, ScriptedConfig(walk=True))
    _assert_ok(rec, 21.0)
    _, com, _ = rec.arrays()
    assert rec.touchdowns >= 55  # ~61 steps of 0.325 s in 20 s
    # in place: the CoM stays within a few centimetres of where it started
    assert np.max(np.abs(com[:, 0] - com[0, 0])) < 0.05
    assert np.max(np.abs(com[:, 1] - com[0, 1])) < 0.05
    rms = rec.dcm_error_rms()
    print(
        f"stepping in place: normalised DCM error RMS sagittal {rms[0]:.4f}, frontal {rms[1]:.4f}"
    )
    assert rms[0] < 0.05 and rms[1] < 0.05


@pytest.mark.slow
@pytest.mark.parametrize(
    ("t_push", "force_y"),
    [(3.0, 20.0), (3.16, 20.0), (3.0, -20.0), (3.16, -20.0)],  # SSP start / mid-SSP, both sides
)
def test_lateral_push_20N_for_0_1_s_while_stepping_in_place(t_push, force_y):
    rec = run_closed_loop(5.5, ScriptedConfig(walk=True), push=(t_push, [0.0, force_y, 0.0], 0.1))
    _assert_ok(rec, 5.5)
    _, com, _ = rec.arrays()
    deviation = np.max(np.abs(com[:, 1] - com[0, 1]))
    print(f"push {force_y:+.0f} N at t={t_push} s: max lateral CoM excursion {deviation:.3f} m")
    assert deviation < 0.2
    # recovered: back on the P2 stepping orbit (lateral sway of the last second as before the
    # push; the orbit has no lateral position anchor, so the robot may stay where it was pushed)
    t, _, _ = rec.arrays()
    sway_before = np.ptp(com[(t > 2.0) & (t < t_push), 1])
    sway_after = np.ptp(com[t > 4.5, 1])
    print(f"  lateral sway before {sway_before:.3f} m, in the last second {sway_after:.3f} m")
    assert sway_after < 1.5 * sway_before
    assert rec.touchdowns >= 12  # kept stepping


@pytest.mark.slow
def test_pilot_like_step_timing_with_early_and_late_touchdowns():
    """T_SSP varies +-15 % per step and the Reference only knows the previous step's."""
    cfg = ScriptedConfig(walk=True, t_ssp_jitter=0.15, seed=1, profile=[(0, 0), (1, 0), (3, 0.2)])
    rec = run_closed_loop(8.0, cfg)
    _assert_ok(rec, 8.0)
    assert rec.early >= 1 and rec.late_or_timeout >= 1, (rec.early, rec.late_or_timeout)
    _, com, _ = rec.arrays()
    assert com[-1, 0] - com[0, 0] > 0.6  # it kept walking


def walk_profile() -> tuple[list[tuple[float, float]], list[tuple[float, float, float, float]]]:
    """Speed profile (t, v) and the hold segments (t0, t1, v, distance) for the walk test.

    Forward at 0.1, 0.2, 0.3 m/s (6.2 m in all), back 2.0 m at 0.2 m/s, then forward 2.0 m
    at 0.2 m/s to where the backward walk started. Ramps of 1-2 s between holds.
    """
    pts: list[tuple[float, float]] = [(0.0, 0.0), (1.0, 0.0)]
    holds = []
    t = 1.0
    for v, dist, ramp in (
        (0.1, 1.6, 1.0),
        (0.2, 1.8, 1.0),
        (0.3, 2.4, 1.0),
        (-0.2, 2.0, 2.0),
        (0.2, 2.0, 2.0),
    ):
        t += ramp
        pts.append((t, v))
        t0 = t
        t += abs(dist / v)
        pts.append((t, v))
        holds.append((t0, t, v, dist))
    pts.append((t + 1.0, 0.0))
    return pts, holds


@pytest.mark.slow
def test_walks_forward_back_and_forward():
    profile, holds = walk_profile()
    t_end = profile[-1][0] + 2.0
    cfg = ScriptedConfig(walk=True, profile=profile)
    walk_start = cfg.t_stand + cfg.t_init
    seconds = walk_start + t_end
    rec = run_closed_loop(seconds, cfg)
    _assert_ok(rec, seconds)
    t, com, _ = rec.arrays()
    x = com[:, 0]
    forward = 0.0
    for t0, t1, v, _ in holds:
        i0 = np.searchsorted(t, walk_start + t0 + 1.0)  # skip the first second of each hold
        i1 = np.searchsorted(t, walk_start + t1)
        mean_v = (x[i1] - x[i0]) / (t[i1] - t[i0])
        print(f"segment v={v:+.1f} m/s: mean {mean_v:+.3f} m/s")
        assert abs(mean_v - v) < 0.05
    # distance: forward through the three speeds, then back 2 m and forward to the start
    i_turn = int(np.argmax(np.where(t < walk_start + holds[3][0], x, -np.inf)))
    forward = x[i_turn] - x[0]
    i_min = i_turn + int(np.argmin(x[i_turn:]))
    back = x[i_turn] - x[i_min]
    print(f"forward {forward:.2f} m, backward {back:.2f} m, then forward {x[-1] - x[i_min]:.2f} m")
    assert forward >= 6.0
    assert back >= 2.0
    assert x[-1] >= x[i_turn] - 0.1  # back at (or beyond) where the backward walk began
    rms = rec.dcm_error_rms()
    print(f"walking: normalised DCM error RMS sagittal {rms[0]:.4f}, frontal {rms[1]:.4f}")
    assert rms[0] < 0.05 and rms[1] < 0.05
