"""The virtual pilot alone: scenarios, gait statistics, lean, haptic reaction, repeatability."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from common.config import ConfigError, load
from common.hmi_wire import Codec
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.validate import InboundValidator
from services.pilot.config import PilotConfig
from services.pilot.core import PilotCore
from services.pilot.node import make_core
from services.pilot.scenario import SCENARIO_DIR, TargetTrajectory, load_scenario

DT = 0.001
NAMES = (
    "velocity-tracking",
    "backward",
    "stand",
    "step-in-place",
    "stop",
    "long-dsp",
    "stand-then-walk",
    "pause",
    # beyond the paper (docs/results.md)
    "fast",
    "sprint",
    "long-walk",
    "reversals",
    "push-walk",
)


def _core(scenario: str = "velocity-tracking", seed: int = 0, **body) -> PilotCore:
    sets = [f'pilot.scenario="{scenario}"', f"seed={seed}"]
    sets += [f"body.{k}={v}" for k, v in body.items()]
    return make_core(load(PilotConfig, overrides=sets, env={}))


def _run(core: PilotCore, seconds: float, force=(0.0, 0.0), robot=None):
    """Run through the wire and the gateway's validator: HumanState as the stack sees it."""
    codec = Codec("tele-v1")
    val = InboundValidator(load(HmiGatewayConfig, env={}))
    states, outs = [], []
    for k in range(round(seconds / DT)):
        out = core.step(k, np.asarray(force, dtype=float), robot)
        v = val.check(codec.encode_state(out.sample), ("127.0.0.1", 9), k * DT)
        assert v.human is not None, v.reason
        states.append(v.human)
        outs.append(out)
    return states, outs


# -- scenario files ---------------------------------------------------------------------
def test_every_scenario_file_loads() -> None:
    assert {p.stem for p in SCENARIO_DIR.glob("*.toml")} == set(NAMES)
    for name in NAMES:
        sc = load_scenario(name)
        assert sc.name == name and sc.segments


def test_velocity_tracking_is_the_papers_first_experiment() -> None:
    sc = load_scenario("velocity-tracking")
    moving = [s for s in sc.segments if s.speed != 0.0]
    assert [s.speed for s in moving] == [0.1, 0.2, 0.3]
    assert sum(s.speed * s.length_s for s in moving) == pytest.approx(6.0)


def test_backward_goes_2m_back_then_returns() -> None:
    tr = TargetTrajectory(load_scenario("backward"))
    xs = [tr.at(t)[0] for t in np.arange(0, tr.end_t, 0.05)]
    assert min(xs) == pytest.approx(-2.0) and tr.end_x == pytest.approx(0.0, abs=1e-9)


def test_scenario_errors_name_the_key(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[segments]]\nspeed = 0.1\ndistance = 1.0\nduration_s = 2.0\n')
    with pytest.raises(ConfigError, match="exactly one of distance, duration_s"):
        load_scenario(str(bad))
    bad.write_text('name = "x"\n[gait]\nperiod = 1.0\n[[segments]]\nspeed = 0.0\nduration_s = 1\n')
    with pytest.raises(ConfigError, match=r"\[gait\]\.period: unknown key"):
        load_scenario(str(bad))
    with pytest.raises(ConfigError, match=r"known: .*velocity-tracking"):
        load_scenario("no-such-scenario")


def test_target_events_give_t0_speed_and_start() -> None:
    sc = load_scenario("velocity-tracking")
    tr = TargetTrajectory(sc, x0=0.5, t_offset=0.1)
    seen = []
    for t in np.arange(0.0, sc.duration_s, 0.001):
        seen += tr.events(t)
    assert [e.state for e in seen] == ["start"] + ["segment"] * 4 + ["done"]
    assert [e.target_mps for e in seen[:5]] == [0.0, 0.1, 0.2, 0.3, 0.0]
    # each segment's start is the previous one's start plus its speed x duration
    for a, b in itertools.pairwise(seen):
        assert b.target_x == pytest.approx(a.target_x + a.target_mps * (b.t0 - a.t0))
    assert seen[-1].target_x == pytest.approx(6.5)
    assert seen[0].t0 == pytest.approx(0.1)


# -- the pilot alone ------------------------------------------------------------------
def _steps(states, side: int):
    """(lift-off time, touchdown time, peak z) of each swing of one foot, thresholds 7/4 mm."""
    z = np.array([s.foot_pos[side, 2] for s in states])
    t = np.arange(z.size) * DT
    up = np.array([not s.contact[side] for s in states])
    out = []
    i = 0
    while i < z.size:
        if up[i]:
            j = i
            while j < z.size and up[j]:
                j += 1
            out.append((t[i], t[j - 1], z[i:j].max()))
            i = j
        i += 1
    return out


def test_velocity_tracking_alone_period_swing_height_and_lean_match_settings() -> None:
    core = _core()
    sc = core.scenario
    states, outs = _run(core, 42.0)
    g = sc.gait
    for side in (0, 1):
        swings = _steps(states, side)
        assert len(swings) > 40
        lift = np.array([s[0] for s in swings])
        period = np.diff(lift)  # one stride: two steps of (SSP + DSP)
        assert np.median(period) == pytest.approx(2 * (g.t_ssp + g.t_dsp), rel=0.05)
        peaks = np.array([s[2] for s in swings])
        assert peaks.min() >= g.swing_height[0] - 0.003
        assert peaks.max() <= g.swing_height[1] + 0.003
        assert peaks.mean() == pytest.approx(np.mean(g.swing_height), abs=0.006)
        assert peaks.std() > 0.005  # the height varies step to step
    # lean: mean x_H over the second half of each segment = the mapping for its speed, up to
    # the preview before the next segment (the pilot starts leaning for it then)
    x_h = np.array([s.com_pos[0] for s in states])
    events = [e for o in outs for e in o.events]
    preview = sc.pilot.preview_s
    for a, b in itertools.pairwise(events):
        i0, i1 = round((a.t0 + b.t0) / 2 / DT), round((b.t0 - preview) / DT)
        if i1 - i0 < 500:
            continue
        want = core.mapping.lean_for(a.target_mps)
        assert x_h[i0:i1].mean() == pytest.approx(want, abs=0.012), a
    # it sees the speed change from 0.1 to 0.2 m/s coming: over the last half preview before
    # it the pilot has gone more than half way from the 0.1 m/s lean to the 0.2 m/s one
    slow, fast = events[1], events[2]
    i0, i1 = round((fast.t0 - preview / 2) / DT), round(fast.t0 / DT)
    lean_slow, lean_fast = (core.mapping.lean_for(e.target_mps) for e in (slow, fast))
    assert x_h[i0:i1].mean() - lean_slow > 0.5 * (lean_fast - lean_slow)
    # 0.1, 0.2, 0.3 m/s need leans about 8, 16, 25 cm
    assert core.mapping.lean_for(0.3) == pytest.approx(3 * core.mapping.lean_for(0.1))
    assert 0.2 < core.mapping.lean_for(0.3) < 0.3


def test_pilot_stays_on_the_hmi_and_balanced() -> None:
    core = _core("step-in-place")
    states, _ = _run(core, 15.0)
    assert core.body.recoveries == 0
    y = np.array([s.com_pos[1] for s in states])
    feet_y = np.array([s.foot_pos[:, 1] for s in states])
    assert np.abs(y).max() < 0.12  # the CoM stays between the joysticks
    assert (feet_y[:, 0] > feet_y[:, 1] + 0.05).all()  # left stays left of right
    assert np.abs(feet_y).max() < 0.3
    # the lateral CoM oscillates from foot to foot every step (a P2 gait)
    assert y.max() - y.min() > 0.01


def test_dsp_durations_and_cop_between_the_feet() -> None:
    core = _core("velocity-tracking")
    states, _ = _run(core, 20.0)
    dsp = np.array(core.body.t_dsp_log)
    assert np.median(dsp) == pytest.approx(core.scenario.gait.t_dsp, abs=0.01)
    ankle = core.body.p.ankle_range  # the CoP may use the width of the stance foot
    for s in states[1000:]:
        lo, hi = s.foot_pos[:, 1].min(), s.foot_pos[:, 1].max()
        assert lo - ankle - 1e-9 <= s.cop[1] <= hi + ankle + 1e-9
    assert core.body.recoveries == 0


def test_long_dsp_scenario_lingers() -> None:
    core = _core("long-dsp")
    _run(core, 20.0)
    dsp = np.array(core.body.t_dsp_log)
    long = dsp > 0.25
    assert 0.15 < long.mean() < 0.55
    assert dsp[~long].max() < 0.2


def test_stand_never_lifts_a_foot() -> None:
    states, _ = _run(_core("stand"), 5.0)
    assert all(s.contact.all() for s in states)
    assert max(abs(s.com_pos[0]) for s in states) < 0.01


def test_frontal_haptic_force_changes_the_pilots_motion() -> None:
    free, _ = _run(_core("step-in-place", seed=3), 8.0)
    pushed, _ = _run(_core("step-in-place", seed=3), 8.0, force=(0.0, 20.0))
    y0 = np.array([s.com_pos[1] for s in free])
    y1 = np.array([s.com_pos[1] for s in pushed])
    # a steady 20 N push to the left (the bilateral force is rarely above that): the pilot
    # leans into it (its CoM ends up right of where it was, by about F / (m omega^2) =
    # 2.8 cm) and re-places its feet ...
    assert (y1 - y0)[4000:].mean() == pytest.approx(-20.0 / (76.0 * 9.81 / 1.05), abs=0.012)
    f0 = np.array([s.foot_pos[:, 1] for s in free])
    f1 = np.array([s.foot_pos[:, 1] for s in pushed])
    assert np.abs(f1 - f0).max() > 0.005
    # ... and keeps its balance while doing so
    assert np.abs(y1).max() < 0.15


def test_same_seed_same_packets_other_seed_other_packets() -> None:
    codec = Codec("tele-v1")

    def packets(seed: int) -> list[bytes]:
        core = _core(seed=seed)
        return [
            codec.encode_state(core.step(k, np.array([5.0, -3.0]), 0.001 * k).sample)
            for k in range(3000)
        ]

    a, b, c = packets(7), packets(7), packets(8)
    assert a == b
    assert a != c


def test_any_admissible_haptic_force_keeps_every_packet_valid() -> None:
    """The gateway's output (<= 120/80 N, <= 2000 N/s) never makes the pilot send a packet
    the gateway would refuse: in lockstep one refused packet would stall the stack."""
    codec = Codec("tele-v1")
    recoveries = {}
    for lateral, seconds in ((80.0, 20.0), (20.0, 10.0)):
        val = InboundValidator(load(HmiGatewayConfig, env={}))
        rng = np.random.default_rng(11)
        core = _core("velocity-tracking")
        force = np.zeros(2)
        target = np.zeros(2)
        for k in range(round(seconds / DT)):
            if k % 150 == 0:  # a new random force every 150 ms
                target = rng.uniform([-120, -lateral], [120, lateral])
            force += np.clip(target - force, -2.0, 2.0)  # 2000 N/s at 1 kHz
            out = core.step(k, force, 0.0005 * k)
            v = val.check(codec.encode_state(out.sample), ("127.0.0.1", 9), k * DT)
            assert v.human is not None, (k, v.reason, out.sample)
        recoveries[lateral] = core.body.recoveries
    # random +-80 N pushes throw it now and then (it stands up again), +-20 N do not
    assert recoveries[20.0] == 0
    assert recoveries[80.0] < 20
