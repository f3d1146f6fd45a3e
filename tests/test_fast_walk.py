"""Walking beyond the paper's 0.3 m/s and beyond its 6 m, and the drawn pilot that fell in
velocity-tracking: the one-process loop (deploy/closed_loop.py), defaults.

The reference caps the robot's next-step DCM at max(0.03 m, the robot's own P1 orbit's at
its own averaged speed) (`reference.foothold.next_dcm_cap = "robot_speed"`). With the
fixed 0.03 m alone (`"fixed"`, the twelfth session's default) every foot lands ahead of
the orbit at 0.4 m/s, the CoM starts each SSP 0.10 m behind its stance foot, on the heel:
`fast` falls at 11.5 s, `long-walk` at 11.7 s, drawn pilot 4 in velocity-tracking at 41.9 s
(docs/results.md, "Short steps").
"""

from __future__ import annotations

import numpy as np
import pytest

from deploy.closed_loop import run_scenario
from services.pilot.variety import draw_pilot

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]


def _speed(res, t0: float, t1: float) -> float:
    t = np.asarray(res.trace.t)
    x = np.asarray(res.trace.robot_com)[:, 0]
    m = (t >= t0) & (t <= t1)
    return float((x[m][-1] - x[m][0]) / (t[m][-1] - t[m][0]))


def test_fast_walks_25_s_at_the_pilots_top_speed():
    res = run_scenario("fast", max_s=25.0)
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert _speed(res, 15.0, 25.0) > 0.37  # the scenario's pilot asks for at most 0.4 m/s


def test_sprint_walks_20_s_at_0_5_m_s():
    # the default pilot (seed 0). Its seeds 1 and 3 and four of six drawn pilots fall at this
    # speed, 8.6-15.2 s (docs/results.md, "0.5 m/s"): a guard of what walks, not a claim
    # for every pilot. blend.fast_speed gives these landings a 30 ms ramp on the heel's ground
    res = run_scenario("sprint")
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert _speed(res, 7.0, 26.0) > 0.47


def test_long_walk_a_minute_and_over_20_m():
    res = run_scenario("long-walk")
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert len(res.trace.t) * res.dt >= 60.0
    assert res.max_x > 20.0


def test_drawn_pilot_4_walks_velocity_tracking():
    res = run_scenario("velocity-tracking", overrides=draw_pilot(4).overrides())
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert res.max_x >= 5.9
