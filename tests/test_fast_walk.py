"""Walking beyond the paper's 0.3 m/s, and the drawn pilot that fell in velocity-tracking.

The one-process loop (deploy/closed_loop.py), with the option
`reference.foothold.next_dcm_cap = "robot_orbit"`. The default caps the robot's next-step
DCM at a fixed 0.03 m (`foothold.max_next_dcm`), below the robot's own P1 orbit at speed
(0.055 m at 0.4 m/s): every foot lands ahead of the orbit, the CoM starts each SSP 0.10 m
behind its stance foot, on the heel, and `fast` falls at 11.5 s walking 0.4 m/s; drawn
pilot 4 falls in velocity-tracking at 41.9 s, in the final stop. With the option the cap is
at least the robot's own orbit (docs/results.md, "Short steps, thirteenth session"); it is
not the default because in realtime it made drawn pilot 2's long-dsp fall (2 of 3 runs).
"""

from __future__ import annotations

import numpy as np
import pytest

from deploy.closed_loop import run_scenario
from services.pilot.variety import draw_pilot

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
ORBIT_CAP = 'foothold.next_dcm_cap="robot_orbit"'


def test_fast_walks_25_s_at_the_pilots_top_speed():
    res = run_scenario("fast", max_s=25.0, overrides={"reference": [ORBIT_CAP]})
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    t = np.asarray(res.trace.t)
    x = np.asarray(res.trace.robot_com)[:, 0]
    m = (t >= 15.0) & (t <= 25.0)
    speed = (x[m][-1] - x[m][0]) / (t[m][-1] - t[m][0])
    assert speed > 0.37  # the scenario's pilot asks for at most v_max = 0.4 m/s


def test_drawn_pilot_4_walks_velocity_tracking():
    overrides = draw_pilot(4).overrides()
    overrides["reference"] = [*overrides.get("reference", []), ORBIT_CAP]
    res = run_scenario("velocity-tracking", overrides=overrides)
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert res.max_x >= 5.9
