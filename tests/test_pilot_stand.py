"""Stand segments of a scenario: the pilot stands still on both feet, then steps again."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError, load
from common.hmi_wire import Codec
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.validate import InboundValidator
from services.pilot.config import PilotConfig
from services.pilot.node import make_core
from services.pilot.scenario import TargetTrajectory, load_scenario

DT = 0.001
LIFT = 0.007  # the reference's swing detection [m] (DESIGN section 7)


def _run(scenario: str, seconds: float, seed: int = 0):
    """The pilot alone (no robot), through the wire and the gateway's validator."""
    core = make_core(
        load(PilotConfig, overrides=[f'pilot.scenario="{scenario}"', f"seed={seed}"], env={})
    )
    codec = Codec("tele-v1")
    val = InboundValidator(load(HmiGatewayConfig, env={}))
    rows = []  # (t, max foot z, com y, com vx, com vy, mid y of the feet)
    for k in range(round(seconds / DT)):
        out = core.step(k, np.zeros(2), None)
        v = val.check(codec.encode_state(out.sample), ("127.0.0.1", 9), k * DT)
        assert v.human is not None, v.reason
        h = v.human
        fp = h.foot_pos.reshape(2, 3)
        rows.append(
            (k * DT, fp[:, 2].max(), h.com_pos[1], h.com_vel[0], h.com_vel[1], fp[:, 1].mean())
        )
    return core, np.array(rows)


def _lifts(rows: np.ndarray) -> np.ndarray:
    """Times at which a foot goes above the swing threshold."""
    up = rows[:, 1] > LIFT
    return rows[1:, 0][up[1:] & ~up[:-1]]


def test_stand_segments_load(tmp_path) -> None:
    sc = load_scenario("stand-then-walk")
    assert [(s.stand, s.speed, s.length_s) for s in sc.segments] == [
        (True, 0.0, 5.0),
        (False, 0.2, 20.0),
        (True, 0.0, 5.0),
    ]
    tr = TargetTrajectory(sc)
    assert tr.standing(1.0) and not tr.standing(5.5) and tr.standing(26.0)
    assert not tr.standing(31.0)  # after the end: the scenario's stop, not a segment
    assert tr.at(25.0)[0] == pytest.approx(4.0)
    pause = load_scenario("pause")
    assert [s.stand for s in pause.segments] == [False, True, False, True]
    # every other scenario has no stand segment (their behaviour is unchanged)
    for name in ("velocity-tracking", "backward", "stand", "step-in-place", "stop", "long-dsp"):
        assert not any(s.stand for s in load_scenario(name).segments)
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[segments]]\nstand = true\nspeed = 0.1\nduration_s = 1\n')
    with pytest.raises(ConfigError, match="a stand segment has speed 0"):
        load_scenario(str(bad))
    bad.write_text('name = "x"\n[[segments]]\nduration_s = 1\n')
    with pytest.raises(ConfigError, match="no speed"):
        load_scenario(str(bad))
    bad.write_text('name = "x"\n[[segments]]\nstand = 1\nduration_s = 1\n')
    with pytest.raises(ConfigError, match="expected true/false"):
        load_scenario(str(bad))


def test_stand_then_walk_stands_still_then_steps() -> None:
    core, rows = _run("stand-then-walk", 8.0)
    t0 = core.t_start  # scenario time 0 on the pilot's clock
    lifts = _lifts(rows)
    # no step while the first segment stands ...
    assert not any(lifts < t0 + 5.0)
    # ... and steps once the walk begins: the first after the weight shift of a first step
    first = lifts[lifts >= t0 + 5.0][0]
    assert t0 + 5.0 + 0.4 < first < t0 + 5.0 + 0.9
    assert len(lifts) >= 6
    stand = rows[(rows[:, 0] > t0 + 1.0) & (rows[:, 0] < t0 + 5.0)]
    # standing still between the feet: what the reference's engagement waits for
    # (|vx| <= 0.1, |vy| <= 0.05 m/s in DSP)
    assert np.abs(stand[:, 3]).max() < 0.05
    assert np.abs(stand[:, 4]).max() < 0.02
    assert np.abs(stand[:, 2] - stand[:, 5]).max() < 0.01
    assert core.body.recoveries == 0


def test_pause_finishes_its_step_stands_then_walks() -> None:
    core, rows = _run("pause", 9.0)
    t0 = core.t_start
    lifts = _lifts(rows)
    assert len(lifts[lifts < t0 + 3.0]) >= 6  # stepping in place
    stand_from, stand_to = t0 + 3.0, t0 + 4.5
    # the step in progress (at most one more, <= 1.6 T_SSP + a DSP) is finished ...
    late = lifts[(lifts >= stand_from) & (lifts < stand_to)]
    assert len(late) <= 1 and all(late < stand_from + 0.1)
    quiet = rows[(rows[:, 0] > stand_from + 0.6) & (rows[:, 0] < stand_to)]
    assert quiet[:, 1].max() < 0.004  # both feet down
    # ... the CoM settles between the feet, near still
    assert np.abs(quiet[:, 2] - quiet[:, 5]).max() < 0.02
    assert np.abs(quiet[-300:, 4]).max() < 0.05
    # then stepping again, after the weight shift, and it leans to walk
    again = lifts[lifts >= stand_to]
    assert stand_to + 0.4 < again[0] < stand_to + 0.9 and len(again) >= 8
    assert core.body.recoveries == 0
    assert core.body.x > 0.05  # leaning forward for the 0.15 m/s walk


def test_stand_segment_then_end_stands_to_the_finish() -> None:
    core, rows = _run("pause", 21.0)
    lifts = _lifts(rows)
    assert not any(lifts > core.t_start + 14.5 + 0.1)
    assert core.done and core.body.recoveries == 0
