"""The virtual pilot drives the reference issue's HWR: it walks at the scenario's speeds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from common.config import load
from common.hmi_wire import Codec
from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.validate import InboundValidator
from services.pilot.config import PilotConfig
from services.pilot.node import make_core
from services.reference.config import ReferenceConfig
from tests.conftest import walking_core

DT = 0.001


def _drive(feedback: bool, seconds: float = 44.0):
    """Pilot -> tele-v1 -> gateway validation -> ReferenceCore, tick by tick.

    With ``feedback`` the pilot sees a perfect robot: the reference's desired robot CoM
    x two ticks old (as RobotState(k-2) would be), and feels the reference's haptic force.
    """
    pilot = make_core(load(PilotConfig, env={}))
    val = InboundValidator(load(HmiGatewayConfig, env={}))
    codec = Codec("tele-v1")
    ref = walking_core(load(ReferenceConfig, env={}))
    n = round(seconds / DT)
    robot_x = np.zeros(n)
    seen = [(None, None), (None, None)]
    force = np.zeros(2)
    events = []
    for k in range(n):
        out = pilot.step(k, force, *(seen[-2] if feedback else (None, None)))
        events += out.events
        v = val.check(codec.encode_state(out.sample), ("127.0.0.1", 1), k * DT)
        assert v.human is not None, v.reason
        r = ref.step(v.human, None, k, k * DT)
        robot_x[k] = r.reference.com_pos[0]
        if feedback:
            force = np.asarray(r.haptic.force)
        seen.append((float(robot_x[k]), float(r.reference.com_vel[0])))
    return robot_x, events


def _segments(events):
    """(speed, t0, t1, target x at t1) of each segment from the scenario events."""
    out = []
    for a, b in itertools.pairwise(events):
        out.append((a.target_mps, a.t0, b.t0, a.target_x + a.target_mps * (b.t0 - a.t0)))
    return out


@pytest.mark.slow
def test_hwr_driven_by_the_pilot_alone_walks_at_the_scenario_speeds() -> None:
    x, events = _drive(feedback=False)
    assert [e.state for e in events][-1] == "done"
    speeds = []
    for v, t0, t1, _x1 in _segments(events):
        i0, i1 = round((t0 + 0.5 * (t1 - t0)) / DT), round(t1 / DT) - 1
        measured = (x[i1] - x[i0]) / ((i1 - i0) * DT)  # second half: after the transition
        speeds.append(measured)
        assert measured == pytest.approx(v, abs=0.02 + 0.05 * abs(v)), (v, measured)
    assert speeds[1] < speeds[2] < speeds[3]


@pytest.mark.slow
def test_with_visual_feedback_the_pilot_keeps_the_robot_on_the_target() -> None:
    x, events = _drive(feedback=True)
    segments = _segments(events)
    for v, _t0, t1, x1 in segments:
        got = x[round(t1 / DT) - 1]
        assert got == pytest.approx(x1, abs=0.1), (v, got, x1)
    # the pilot sees the stop from 0.3 m/s coming (pilot.preview_s) and brakes for it: the
    # reference passes the target by about 0.1 m and ends on it (it overshot 0.3 m and
    # walked back before the preview)
    overshoot = x.max() - segments[-1][3]
    assert 0.0 <= overshoot < 0.15
    assert x[-1] == pytest.approx(segments[-1][3], abs=0.05)


@pytest.mark.slow
def test_with_the_robot_in_the_loop_the_pilot_feels_it_and_keeps_it_on_the_target() -> None:
    """The test above feeds the pilot a perfect robot and no RobotState, so the haptic force
    it feels is zero. Here the whole loop runs (deploy/closed_loop.py): the reference makes
    the haptic force from the real RobotState of the MuJoCo robot, and the pilot, feeling
    it and watching the robot, keeps the robot on the target."""
    from deploy.closed_loop import run_scenario
    from services.pilot.scenario import TargetTrajectory, load_scenario

    res = run_scenario("velocity-tracking")
    assert not res.fell
    felt = np.abs(np.asarray(res.trace.haptic))
    # the bilateral force is felt (it is 0 without a robot) and bounded (DESIGN section 6)
    assert felt[:, 0].max() > 2.0 and felt[:, 1].max() > 2.0
    assert felt[:, 0].max() <= 120.0 and felt[:, 1].max() <= 80.0
    target = TargetTrajectory(load_scenario("velocity-tracking"))
    t = np.asarray(res.trace.t)
    x = np.asarray(res.trace.robot_com)[:, 0] - res.x0
    for t0, _x0 in target.starts[1:]:  # at each change of the target's speed
        i = int(np.searchsorted(t, t0))
        assert x[i] == pytest.approx(target.at(t0)[0], abs=0.15), t0
    assert x[-1] == pytest.approx(target.end_x, abs=0.1)
