"""The reference in closed loop with the real MuJoCo sim and the controller (cores, no Zenoh).

The scripted pilot steps in place, then leans for a robot speed of 0.2 m/s; the robot
must walk it without falling. This checks the Reference the controller gets (foothold,
force feedforward, timing) is one a simulated Tello can follow.
"""

from __future__ import annotations

import numpy as np
import pytest

from common import lip
from common.messages import ReferenceFlags
from tests.conftest import walking_core
from tests.test_reference_core import ScriptedPilot

pytestmark = pytest.mark.slow


def test_robot_walks_the_reference_without_falling():
    from services.controller.config import ControllerConfig
    from services.controller.core import ControllerCore
    from services.sim.config import SimConfig
    from services.sim.core import SimCore

    sim, ctl, ref = (
        SimCore(SimConfig()),
        ControllerCore(ControllerConfig()),
        walking_core(),
    )
    s = 0.58 / 1.05
    t_s, t_d = lip.detected_gait(0.25, 0.075, 0.06, 0.007, 0.004)
    lean = lip.p1_xh_for_speed(0.2 / s, lip.lip_omega(9.81, 1.05), t_s, t_d)
    pilot = ScriptedPilot(x_h=lambda t: 0.0 if t < 2.0 else lean, noise=0.0005, seed=4)
    robot_prev = ref_prev = None
    xs = []
    for k in range(8000):
        robot = sim.state()
        out = ref.step(pilot.state(k), robot_prev, k, k * 0.001)  # RobotState(k - 1)
        cmd, _status, events = ctl.step(robot, ref_prev, k)  # Reference(k - 1)
        assert not any(e[0] in ("fall", "fault") for e in events), (k, events)
        assert not robot.fallen, k
        sim.step(cmd)
        robot_prev, ref_prev = robot, out.reference
        xs.append((robot.com_pos[0], out.reference.com_pos[0]))
    xs = np.array(xs)
    robot_speed = (xs[-1, 0] - xs[5000, 0]) / 3.0
    assert robot_speed == pytest.approx(0.2, abs=0.02)
    assert abs(xs[-1, 0] - xs[-1, 1]) < 0.05  # the robot is where the reference is


def test_stale_pilot_brings_the_simulated_robot_to_rest_and_back():
    from services.controller.config import ControllerConfig
    from services.controller.core import ControllerCore
    from services.sim.config import SimConfig
    from services.sim.core import SimCore

    sim, ctl, ref = (
        SimCore(SimConfig()),
        ControllerCore(ControllerConfig()),
        walking_core(),
    )
    s = 0.58 / 1.05
    t_s, t_d = lip.detected_gait(0.25, 0.075, 0.06, 0.007, 0.004)
    lean = lip.p1_xh_for_speed(0.2 / s, lip.lip_omega(9.81, 1.05), t_s, t_d)
    pilot = ScriptedPilot(x_h=lambda t: 0.0 if t < 1.0 else lean)
    robot_prev = ref_prev = None
    kinds = []
    at_rest = None
    for k in range(9000):
        robot = sim.state()
        human = None if 4000 <= k < 7000 else pilot.state(k)  # 3 s without the pilot
        out = ref.step(human, robot_prev, k, k * 0.001)
        cmd, _status, events = ctl.step(robot, ref_prev, k)
        assert not any(e[0] in ("fall", "fault") for e in events), (k, events)
        sim.step(cmd)
        robot_prev, ref_prev = robot, out.reference
        kinds += [e[0] for e in out.events]
        if k == 6900:
            at_rest = (robot.com_vel[:2].copy(), out.reference.flags)
    assert kinds.count("pilot_stale") == 1 and kinds.count("pilot_resumed") == 1
    v, flags = at_rest
    assert np.all(np.abs(v) < 0.03), v  # standing still before the pilot returns
    assert flags & ReferenceFlags.STANDSTILL
    assert robot_prev.com_vel[0] > 0.1  # walking again at the end
