"""The reference core (Algorithm 1 and around it) driven by a scripted pilot, no Zenoh."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from common import lip
from common.messages import LEFT, RIGHT, HumanState, Phase, ReferenceFlags, RobotState
from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore
from tests.conftest import walking_core

G = 9.81


@dataclass
class ScriptedPilot:
    """A pilot stepping in place: Eq. 14 swings, alternating feet, frontal P2 orbit.

    The schedule is periodic from t = 0: DSP, SSP (right foot swings), DSP, SSP (left
    swings), ... Sagittal: the CoM is held at ``x_h(t)`` (the lean). Frontal: the pilot's
    own H-LIP on its P2 orbit, with the CoP on the stance foot in SSP and under the CoM in
    DSP (so the measured force is the LIP's).
    """

    x_h: object = 0.0  # float or callable t -> float
    t_ssp: float = 0.25
    t_dsp: float = 0.075
    z_cl: float = 0.06
    width: float = 0.175
    h: float = 1.05
    noise: float = 0.0
    seed: int = 0
    omega: float = field(init=False)

    def __post_init__(self) -> None:
        self.omega = lip.lip_omega(G, self.h)
        self.rng = np.random.default_rng(self.seed)
        self.period = 2.0 * (self.t_ssp + self.t_dsp)

    def _xh(self, t: float) -> float:
        return self.x_h(t) if callable(self.x_h) else float(self.x_h)

    def phase_at(self, t: float) -> tuple[int, int, float]:
        """(phase, stance, time in phase); stance = newest stance foot in DSP."""
        tc = t % self.period
        half = self.t_ssp + self.t_dsp
        first = tc < half
        tp = tc if first else tc - half
        stance = LEFT if first else RIGHT  # first half: right foot swings
        if tp < self.t_dsp:
            return Phase.DSP, stance, tp
        return Phase.SSP, stance, tp - self.t_dsp

    def lateral(self, t: float) -> tuple[float, float, float]:
        """Frontal P2 orbit: (y, yd, cop_y) in the HMI frame, feet at +-width/2."""
        phase, stance, tp = self.phase_at(t)
        foot = {LEFT: 0.5 * self.width, RIGHT: -0.5 * self.width}
        # DSP: the previous stance foot is 1 - stance; state from its pre-impact state
        prev = 1 - stance
        y_m, yd_m = lip.p2_orbit(self.omega, self.t_ssp, self.t_dsp, self.width, prev)
        if phase == Phase.DSP:
            y, yd = lip.dsp_flow(y_m, yd_m, tp)
            return foot[prev] + y, yd, foot[prev] + y
        y_d, yd_d = lip.dsp_flow(y_m, yd_m, self.t_dsp)
        y0 = foot[prev] + y_d - foot[stance]
        y, yd = lip.ssp_flow(y0, yd_d, self.omega, tp)
        return foot[stance] + y, yd, foot[stance]

    def state(self, tick: int, dt: float = 0.001) -> HumanState:
        t = tick * dt
        phase, stance, tp = self.phase_at(t)
        feet = np.zeros((2, 3))
        feet[LEFT, 1], feet[RIGHT, 1] = 0.5 * self.width, -0.5 * self.width
        if phase == Phase.SSP:
            feet[1 - stance, 2] = lip.swing_z(tp, self.t_ssp, self.z_cl)
        if self.noise:
            feet[:, 2] += self.rng.normal(0.0, self.noise, 2)
        y, yd, cop_y = self.lateral(t)
        x_h = self._xh(t)
        return HumanState(
            tick=tick,
            t=t,
            com_pos=np.array([x_h, y]),
            com_vel=np.array([0.0, yd]),
            cop=np.array([x_h, cop_y]),
            foot_pos=feet,
            contact=feet[:, 2] < 0.004,
        )


def detected(pilot: ScriptedPilot) -> tuple[float, float]:
    return lip.detected_gait(pilot.t_ssp, pilot.t_dsp, pilot.z_cl, 0.007, 0.004)


def run(core: ReferenceCore, pilot: ScriptedPilot, ticks: int, robot=None, start: int = 0):
    outs = []
    for k in range(start, start + ticks):
        outs.append(core.step(pilot.state(k), robot(k) if robot else None, k, k * 0.001))
    return outs


def robot_following(ref):
    """A RobotState exactly at the Reference's CoM state (a perfectly tracking robot)."""
    feet = np.zeros((2, 3))
    feet[:, :2] = ref.foothold  # unused by the tests below beyond being finite
    return RobotState(
        tick=ref.tick,
        com_pos=ref.com_pos.copy(),
        com_vel=ref.com_vel.copy(),
        foot_pos=feet,
    )


# ------------------------------------------------------------------------------------------
def test_phase_and_step_events_follow_the_pilot():
    pilot = ScriptedPilot()
    core = walking_core()
    outs = run(core, pilot, 2000)
    kinds = [(k, e[0]) for k, o in enumerate(outs) for e in o.events]
    starts = [k for k, e in kinds if e == "step_start"]
    downs = [k for k, e in kinds if e == "touchdown"]
    assert len(starts) == 6 and len(downs) == 6
    t_up, t_down = lip.swing_crossing_times(0.25, 0.06, 0.007, 0.004)
    for i, k in enumerate(starts):
        expected = 0.075 + t_up + i * 0.325
        assert abs(k * 0.001 - expected) <= 0.0015
    # stance alternates and SSP lasts the detected duration
    stances = [outs[k].reference.stance for k in starts]
    assert stances == [LEFT, RIGHT] * 3
    ssp = [(d - s) * 0.001 for s, d in zip(starts, downs, strict=True)]
    assert np.allclose(ssp, t_down - t_up, atol=0.0015)


def test_phase_detection_hysteresis_ignores_noise_between_thresholds():
    from services.reference.phase import HumanPhaseDetector

    det = HumanPhaseDetector(0.007, 0.004)
    seq = [0.0, 0.006, 0.0069, 0.0071, 0.005, 0.0045, 0.0041, 0.0039, 0.006]
    phases = [det.update(z, 0.0).phase for z in seq]
    assert phases == [Phase.DSP] * 3 + [Phase.SSP] * 4 + [Phase.DSP] * 2


@pytest.mark.parametrize("v", [0.1, 0.2, 0.3, -0.15])
def test_hwr_settles_on_the_p1_orbit_of_the_pilot_lean(v):
    pilot = ScriptedPilot()
    t_s, t_d = detected(pilot)
    x_h = lip.p1_xh_for_speed(v, lip.lip_omega(G, 1.05), t_s, t_d)
    pilot.x_h = x_h
    core = walking_core()
    run(core, pilot, 3000)
    x_star, xd_star = lip.p1_target_hlip(x_h, core.omega_h, t_s, t_d)
    hwr = core.hwr
    assert abs(hwr.x_minus - x_star) < 2e-3 and abs(hwr.xd_minus - xd_star) < 1e-2
    assert lip.p1_speed(hwr.x_minus, hwr.xd_minus, core.omega_h, t_s, t_d) == pytest.approx(
        v, abs=0.01
    )


def _per_step_speeds(outs):
    """HWR world CoM speed over each step (touchdown to touchdown), by step index."""
    scale = 1.05 / 0.58
    downs = [k for k, o in enumerate(outs) if any(e[0] == "touchdown" for e in o.events)]
    speeds = []
    for a, b in itertools.pairwise(downs):
        dx = (outs[b].reference.com_pos[0] - outs[a].reference.com_pos[0]) * scale
        speeds.append((b, dx / ((b - a) * 0.001)))
    return speeds


def test_algorithm1_speed_schedule_reaches_each_p1_speed_within_two_steps():
    """Acceptance: x_H held for 0.1, 0.2, 0.3 m/s then 0; each speed within two steps."""
    pilot = ScriptedPilot()
    t_s, t_d = detected(pilot)
    omega_h = lip.lip_omega(G, 1.05)
    seg = 8 * 0.325  # eight steps per segment, changes in mid-DSP
    speeds = [0.1, 0.2, 0.3, 0.0]
    lean = [lip.p1_xh_for_speed(v, omega_h, t_s, t_d) for v in speeds]

    def x_h(t):
        i = min(int(t / seg - 0.5), len(speeds) - 1) if t >= 0.5 * seg else -1
        return 0.0 if i < 0 else lean[i]

    pilot.x_h = x_h
    core = walking_core()
    n = int((0.5 + len(speeds)) * seg / 0.001)
    outs = run(core, pilot, n)
    per_step = _per_step_speeds(outs)
    for i, v in enumerate(speeds):
        t_change = (0.5 + i) * seg
        after = [s for k, s in per_step if k * 0.001 > t_change]
        # after[0] is the step in progress at the change (its foot was already placed);
        # the deadbeat needs two more steps: from after[2] on, the speed is the P1 speed
        settled = after[2:7]
        assert np.max(np.abs(np.array(settled) - v)) < 0.002, (v, after[:8])
        assert abs(after[1] - v) > 0.005 or v == speeds[0]  # it does take two steps
    # no discontinuity in the HWR world position or the robot reference
    x = np.array([o.reference.com_pos[0] for o in outs])
    vx = np.array([o.reference.com_vel[0] for o in outs])
    assert np.max(np.abs(np.diff(x))) < 0.001 * (np.max(np.abs(vx)) + 1e-3) * 1.5
    hwr_x = np.array([o.reference.hwr_state[0] for o in outs])
    jumps = np.flatnonzero(np.abs(np.diff(hwr_x)) > 0.002)
    step_starts = [k for k, o in enumerate(outs) if any(e[0] == "step_start" for e in o.events)]
    assert set(jumps + 1) <= set(step_starts)  # the relative state only jumps at Eq. 2b


@pytest.mark.parametrize("velocity", ["kinematic", "dcm"])
def test_reference_fields_are_consistent_with_the_scaling(velocity):
    pilot = ScriptedPilot(x_h=lip.p1_xh_for_speed(0.2, lip.lip_omega(G, 1.05), 0.2, 0.12))
    cfg = ReferenceConfig()
    cfg.scaling.velocity = velocity
    core = walking_core(cfg)
    outs = run(core, pilot, 1500)
    ref = outs[-1].reference
    s = 0.58 / 1.05
    assert ref.com_pos[0] == pytest.approx(s * core.hwr.world_x)
    if velocity == "dcm":
        # the reference's DCM is h_R times the HWR's normalised DCM
        xi_r = (ref.com_pos[0] + ref.com_vel[0] / core.omega_r) / 0.58
        xi_h = (core.hwr.world_x + core.hwr.xd / core.omega_h) / 1.05
        assert xi_r == pytest.approx(xi_h, abs=1e-12)
    else:
        # com_vel is the time derivative of com_pos (central difference, 1 ms ticks)
        x = np.array([o.reference.com_pos[:2] for o in outs[-40:]])
        v = np.array([o.reference.com_vel[:2] for o in outs[-40:]])
        np.testing.assert_allclose((x[2:] - x[:-2]) / 0.002, v[1:-1], atol=2e-3)
    assert ref.com_pos[2] == pytest.approx(0.58)
    assert np.all(ref.torso_rpy == 0.0)
    assert 0.0 <= ref.s <= 1.0
    assert ref.t_ssp == pytest.approx(detected(pilot)[0], abs=0.003)
    assert ref.z_cl == pytest.approx(0.06, rel=0.03)
    assert ref.flags & ReferenceFlags.ROBOT_STALE  # no robot state was given


def test_robot_force_feedforward_is_the_scaled_hwr_force_when_synchronised():
    pilot = ScriptedPilot(x_h=0.1)
    core = walking_core()
    prev = None
    peak = 0.0
    for k in range(1500):
        robot = robot_following(prev.reference) if prev is not None else None
        prev = core.step(pilot.state(k), robot, k, k * 0.001)
        peak = max(peak, abs(prev.reference.force_ff[0]))
    ref = prev.reference
    hwr = core.hwr
    expected = (15.8 * 0.58 * core.omega_r**2) / (76 * 1.05 * core.omega_h**2) * 76 * hwr.xdd
    # the robot lags one tick (it is at the previous reference), so the DCM term is small
    assert ref.force_ff[0] == pytest.approx(expected, abs=0.5)
    assert peak > 2.0  # and the feedforward itself is not trivially zero


def test_stale_pilot_brings_the_robot_to_rest_and_resumes_without_a_jump():
    pilot = ScriptedPilot(x_h=lip.p1_xh_for_speed(0.2, lip.lip_omega(G, 1.05), 0.2, 0.12))
    core = walking_core()
    outs = run(core, pilot, 2100)  # walking at 0.2 m/s, mid-step at the end
    events = []
    refs = []
    for k in range(2100, 4100):  # 2 s without pilot data
        o = core.step(None, None, k, k * 0.001)
        events += [e[0] for e in o.events]
        refs.append(o.reference)
    assert events.count("pilot_stale") == 1
    assert refs[0].flags & ReferenceFlags.PILOT_STALE == 0  # not yet stale: under 100 ms
    assert refs[110].flags & ReferenceFlags.PILOT_STALE
    end = refs[-1]
    assert end.phase == Phase.DSP and end.flags & ReferenceFlags.STANDSTILL
    assert abs(end.com_vel[0]) < 1e-6 and abs(end.com_vel[1]) < 1e-6
    assert abs(core.hwr.xd) < 1e-6
    # at most three autonomous touchdowns to rest
    assert events.count("touchdown") <= 3
    x = np.array([outs[-1].reference.com_pos[0]] + [r.com_pos[0] for r in refs])
    assert np.max(np.abs(np.diff(x))) < 1e-3
    # the pilot comes back (standing still, in DSP): no jump, a resumed event, tracking again
    back = []
    for k in range(4100, 6100):
        back.append(core.step(pilot.state(k), None, k, k * 0.001))
    assert [e[0] for e in back[0].events].count("pilot_resumed") == 1
    xs = np.array([refs[-1].com_pos[:2]] + [o.reference.com_pos[:2] for o in back])
    assert np.max(np.abs(np.diff(xs, axis=0))) < 2e-3
    assert not back[-1].reference.flags & ReferenceFlags.STANDSTILL
    assert any(e[0] == "step_start" for o in back for e in o.events)


def test_outputs_stay_finite_and_bounded_with_noisy_feet():
    pilot = ScriptedPilot(x_h=0.12, noise=0.001, seed=3)
    core = walking_core()
    outs = run(core, pilot, 3000)
    for o in outs:
        r = o.reference
        assert all(math.isfinite(v) for v in (*r.com_pos, *r.com_vel, *r.force_ff, *r.foothold))
        assert abs(r.foothold[0] - r.com_pos[0]) < 1.0
    assert sum(e[0] == "touchdown" for o in outs for e in o.events) >= 8


def test_a_jump_in_the_pilot_lateral_data_is_blended_out():
    pilot = ScriptedPilot()
    core = walking_core()
    ys, infos = [], 0
    for k in range(1200):
        h = pilot.state(k)
        if k >= 800:  # the pilot's lateral data jumps by 15 cm (a reset, a glitch)
            h = h.replace(com_pos=h.com_pos + np.array([0.0, 0.15]))
        out = core.step(h, None, k, k * 0.001)
        ys.append(out.reference.com_pos[1])
        infos += sum(e[0] == "info" and e[1].get("pilot_jump") for e in out.events)
    assert infos == 1 and core.lateral.pilot_jumps == 1
    assert np.max(np.abs(np.diff(ys))) < 0.001  # continuous (the raw jump is 83 mm scaled)
    assert ys[-1] == pytest.approx(ys[799] + 0.15 * 0.58 / 1.05, abs=0.02)  # then follows


def test_a_lingering_dsp_brings_the_hwr_to_rest_on_its_feet():
    # walking at 0.2 m/s, then the pilot stays in the next DSP: Eq. 3b alone would coast on
    pilot = ScriptedPilot(x_h=lip.p1_xh_for_speed(0.2, lip.lip_omega(G, 1.05), 0.2, 0.12))
    core = walking_core()
    run(core, pilot, 2000)
    k0 = next(k for k in range(2000, 3000) if pilot.phase_at(k * 0.001)[0] == Phase.DSP)
    run(core, pilot, k0 - 2000, start=2000)
    hwr = core.hwr
    xd_touchdown = hwr.xd
    assert hwr.phase == Phase.DSP and xd_touchdown > 0.1
    xs = []
    for k in range(k0, k0 + 3000):  # 3 s standing in that DSP
        h = pilot.state(k0).replace(tick=k, t=k * 0.001)
        xs.append(core.step(h, None, k, k * 0.001).reference.com_pos[0])
    assert hwr.phase == Phase.DSP and hwr.holding
    assert abs(hwr.xd) < 1e-3
    feet = sorted((0.0, hwr.step_length))
    assert feet[0] - 1e-3 <= hwr.x <= feet[1] + 1e-3  # at rest over its feet
    assert np.max(np.abs(np.diff(xs))) < 1e-3  # no jump into the hold


def test_a_pilot_that_goes_quiet_while_standing_gives_no_steps():
    """Standing (DSP, at rest) when the pilot's data stops: the standstill takes no steps."""
    from tests.test_reference_engagement import PausingPilot

    pilot = PausingPilot()
    pilot.pauses = ((0.0, 100.0),)
    core = walking_core()
    run(core, pilot, 1000)
    events = []
    for k in range(1000, 3000):
        events += [e[0] for e in core.step(None, None, k, k * 0.001).events]
    assert "pilot_stale" in events
    assert "step_start" not in events and "touchdown" not in events
    assert core.autonomous and core._at_rest()


def test_a_held_dsp_keeps_its_cop_in_the_support_polygon_of_the_robot_feet():
    # as above, with a robot that tracks the reference exactly on two straight line feet:
    # the landed foot 5 cm ahead of the DCM at touchdown, the other 0.2 m behind it, 0.2 m
    # apart laterally
    from services.reference.support import SupportPolygon, foot_points, inside

    pilot = ScriptedPilot(x_h=lip.p1_xh_for_speed(0.2, lip.lip_omega(G, 1.05), 0.2, 0.12))
    cfg = ReferenceConfig()
    cfg.scaling.origin_from_robot = False  # the robot appears mid-walk: no origin jump
    cfg.dsp_hold.cop_bound = "polygon"  # the long-DSP option (off by default)
    core = walking_core(cfg)
    outs = run(core, pilot, 2000)
    k0 = next(k for k in range(2000, 3000) if pilot.phase_at(k * 0.001)[0] == Phase.DSP)
    outs += run(core, pilot, k0 - 2000, start=2000)
    ref = outs[-1].reference
    w = core.omega_r
    xi = ref.com_pos[0] + ref.com_vel[0] / w
    land = core.hwr.stance
    side = 1.0 if land == LEFT else -1.0
    feet = np.zeros((2, 3))
    feet[land] = (xi + 0.05, ref.com_pos[1] + 0.1 * side, 0.0)
    feet[1 - land] = (xi - 0.15, ref.com_pos[1] - 0.1 * side, 0.0)
    quat = np.array([[1.0, 0.0, 0.0, 0.0]] * 2)
    poly = SupportPolygon([foot_points(tuple(f[:2]), 0.0, 0.075) for f in feet], 0.02 - 1e-9)
    held = in_margin = 0
    for k in range(k0, k0 + 3000):  # 3 s standing in that DSP
        robot = RobotState(
            tick=k, com_pos=ref.com_pos.copy(), com_vel=ref.com_vel.copy(), foot_pos=feet,
            foot_quat=quat,
        )  # fmt: skip
        h = pilot.state(k0).replace(tick=k, t=k * 0.001)
        ref = core.step(h, robot, k, k * 0.001).reference
        if core.hwr.holding and core.lateral.hold_cop is not None:
            held += 1
            # the Reference's LIP CoP is the hold's, inside the feet (the shrunk polygon
            # once the DCM is inside it; the DCM has coasted toward its edge by the hold)
            assert tuple(ref.cop) == pytest.approx(core.lateral.hold_cop, abs=1e-9)
            assert inside(poly.raw, tuple(ref.cop), eps=1e-9)
            in_margin += inside(poly.shrunk, tuple(ref.cop), eps=1e-9)
    assert held > 2500 and in_margin > held - 200 and core.hwr.phase == Phase.DSP
    # near rest over the feet, both planes (a DCM that reaches the shrunk edge on the far
    # side from the rest point stops there, k = 0, and creeps on: docs/reference.md)
    assert np.hypot(*ref.com_vel[:2]) < 0.01
    assert inside(poly.shrunk, tuple(ref.com_pos[:2]), eps=1e-6)


@pytest.mark.parametrize("walking_frontal", ["orbit", "pilot"])
def test_a_walking_dsp_brings_the_robot_dcm_toward_its_own_orbit(walking_frontal):
    """dsp_hold.walking_frontal = "orbit": over a walking DSP the frontal reference is the
    robot's lateral DCM, from its state at touchdown, moved toward the SSP-start DCM of its
    own P2 orbit between its feet; "pilot": the scaled pilot's lateral CoM throughout."""
    from tests.test_reference_golden import robot_at

    pilot = ScriptedPilot(x_h=lip.p1_xh_for_speed(0.2, lip.lip_omega(G, 1.05), 0.2, 0.12))
    cfg = ReferenceConfig()
    cfg.dsp_hold.walking_frontal = walking_frontal
    core = walking_core(cfg)
    w = cfg.omega_robot
    out = core.step(pilot.state(0), None, 0, 0.0)
    dsp: list[tuple[float, float, float, float]] = []  # reference DCM, rest, y, scaled pilot y
    ys = []
    for k in range(1, 4000):
        robot = robot_at(out.reference)
        # the robot lags the reference laterally: a state the pilot's path would not give
        robot = robot.replace(com_vel=robot.com_vel + np.array([0.0, 0.05, 0.0]))
        out = core.step(pilot.state(k), robot, k, k * 0.001)
        ref = out.reference
        ys.append(ref.com_pos[1])
        if k > 2000 and ref.phase == Phase.DSP and not core.hwr.holding:
            xi = ref.com_pos[1] + ref.com_vel[1] / w
            y_p = core.scaling.pos(pilot.state(k).com_pos[1])
            dsp.append((xi, core.lateral._y_hold_target[0], ref.com_pos[1], y_p))
    assert len(dsp) > 100
    assert np.max(np.abs(np.diff(ys))) < 2e-3  # into and out of each DSP without a jump
    oy = core._origin()[1]
    off_pilot = max(abs(y_ref - (oy + y_p)) for _, _, y_ref, y_p in dsp)
    if walking_frontal == "pilot":
        assert off_pilot < 1e-12
        return
    # each DSP: the reference DCM ends nearer the rest point than it started
    starts = [0] + [i for i in range(1, len(dsp)) if abs(dsp[i][1] - dsp[i - 1][1]) > 1e-9]
    ends = [*starts[1:], len(dsp)]
    for a, b in zip(starts, ends, strict=True):
        if b - a > 20:
            assert abs(dsp[b - 1][0] - dsp[b - 1][1]) < abs(dsp[a][0] - dsp[a][1]) + 1e-9
    assert off_pilot > 1e-3  # not the pilot's path (4 mm off it here)
