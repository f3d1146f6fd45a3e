"""The long-DSP fall: a pilot who lingers in double support, or stands after a scenario.

The whole stack in one process (tests/closed_loop.py: virtual pilot -> gateway -> reference
-> controller -> sim, lockstep delays as `telelocomotion run`). Before the DSP hold
(docs/reference.md, "Long DSP") long-dsp fell at 2.4 s, and velocity-tracking 1.6 s after
its end with the pilot standing; here the robot walks and then stands for 10 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from deploy.closed_loop import run_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]

STAND_S = 10.0  # standing in double support after the walk


def _standing_still(res, seconds: float = 2.0) -> float:
    """The robot's largest CoM speed over the last ``seconds`` [m/s]."""
    vel = np.asarray(res.trace.robot_vel[-round(seconds / res.dt) :])
    return float(np.max(np.hypot(vel[:, 0], vel[:, 1])))


def test_long_dsp_walks_then_stands_without_falling():
    res = run_scenario("long-dsp", stand_after_s=STAND_S)
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert res.done_t is not None
    assert res.final_x > 2.7  # the 3 m walk, within the pilot's own tracking error
    assert res.trace.t[-1] >= res.done_t + STAND_S - 1e-9
    assert _standing_still(res) < 0.05


# Pilot seeds of long-dsp the robot does not survive (docs/reference.md, "Long DSP"): none
# since the twelfth session. The held DSP's CoP is kept inside the feet's support polygon
# and the footholds keep the DCM near the landed foot (seeds 3, 4, 5 since the eleventh
# session), the pilot previews the target and the robot does not overstep its capture
# point (2 and 6), and a landed leg loads only on the ground (`blend.landing = "contact"`,
# docs/controller.md, "Landing": 1, a fall from the fifth to the eleventh session).
LONG_DSP_FALLS: set[int] = set()


@pytest.mark.parametrize(
    "seed",
    [
        pytest.param(
            s,
            marks=pytest.mark.xfail(
                reason="falls in a held DSP (docs/reference.md, Long DSP)", strict=False
            ),
        )
        if s in LONG_DSP_FALLS
        else s
        for s in range(10)
    ],
)
def test_long_dsp_pilot_seeds(seed):
    res = run_scenario("long-dsp", seed=seed, stand_after_s=2.0)
    assert not res.fell, f"seed {seed} fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert res.final_x > 2.7


def test_robot_stands_after_velocity_tracking():
    res = run_scenario("velocity-tracking", stand_after_s=STAND_S)
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert res.max_x >= 6.0
    assert _standing_still(res) < 0.05


def test_robot_stands_after_backward():
    res = run_scenario("backward", stand_after_s=STAND_S)
    assert not res.fell, f"fell at {res.fall_t:.2f} s: {res.fall_reason}"
    assert res.min_x <= -2.0
    assert abs(res.final_x) < 0.3
    assert _standing_still(res) < 0.05
