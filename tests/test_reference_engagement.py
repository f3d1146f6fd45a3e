"""Engagement: the robot stands until an operator engages; coupling only at a safe moment."""

from __future__ import annotations

import numpy as np
import pytest

from common.config import ConfigError, load
from common.messages import HumanState, Phase, ReferenceFlags, RobotState
from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore
from services.reference.engagement import DISENGAGING, ENGAGED, ENGAGING, STANDBY
from tests.test_reference_core import ScriptedPilot

FEET = np.array([[0.02, 0.13, 0.0], [0.00, -0.11, 0.0]])


class PausingPilot(ScriptedPilot):
    """The scripted pilot stepping in place, standing still (centred, both feet down)
    during the ``pauses`` (start, end) in seconds."""

    pauses: tuple = ()

    def state(self, tick, dt=0.001):
        t = tick * dt
        if any(a <= t < b for a, b in self.pauses):
            return HumanState(tick=tick, t=t, foot_pos=np.array([[0, 0.0875, 0], [0, -0.0875, 0]]))
        return super().state(tick, dt)


def standing_robot(tick: int) -> RobotState:
    return RobotState(
        tick=tick,
        com_pos=np.array([0.01, 0.01, 0.6]),
        com_vel=np.zeros(3),
        foot_pos=FEET.copy(),
    )


def drive(core: ReferenceCore, pilot: ScriptedPilot, ticks, robot=standing_robot):
    outs = []
    for k in ticks:
        seen = robot(k - 1) if robot and k > 0 else None
        outs.append(core.step(pilot.state(k), seen, k, k * 0.001))
    return outs


def step_starts(outs) -> list[int]:
    return [o.reference.tick for o in outs if any(e[0] == "step_start" for e in o.events)]


def test_standby_holds_the_robot_standing_while_the_pilot_steps():
    core = ReferenceCore(ReferenceConfig())
    outs = drive(core, ScriptedPilot(x_h=0.05), range(3000))
    # no robot state yet: a Reference that says so, which the controller stands alone on
    assert outs[0].reference.flags & ReferenceFlags.ROBOT_STALE
    refs = [o.reference for o in outs[1:]]
    assert all(r.phase == Phase.DSP for r in refs)
    assert {r.step_index for r in refs} == {0}
    assert all(r.flags & ReferenceFlags.STANDBY for r in refs)
    assert not step_starts(outs[1:])
    # held over the midpoint of the robot's feet, at rest, no force; the pilot feels nothing
    assert refs[-1].com_pos[:2] == pytest.approx(FEET[:, :2].mean(axis=0))
    assert np.all(refs[-1].com_vel == 0.0) and np.all(refs[-1].force_ff == 0.0)
    assert all(np.all(o.haptic.force == 0.0) for o in outs)
    assert core.engagement.state == STANDBY


def test_engage_mid_stride_couples_when_the_pilot_stands_then_follows_its_steps():
    pilot = PausingPilot()
    pilot.pauses = ((1.3, 1.8),)
    core = ReferenceCore(ReferenceConfig())
    drive(core, pilot, range(100))  # pilot at t = 0.1 s: in its first SSP (DSP is 75 ms)
    assert pilot.phase_at(0.1)[0] == Phase.SSP
    assert core.engage() == ENGAGING
    outs = drive(core, pilot, range(100, 5000))
    coupled = next(o for o in outs if any(e[0] == "engage" for e in o.events))
    # not while it steps: once its DSP has lasted min_dsp_s (0.2 s) into its pause (the
    # DSP is detected ~20 ms before the pause, as the swing foot comes below 4 mm)
    assert 1470 <= coupled.reference.tick <= 1502
    assert core.engagement.state == ENGAGED
    starts = step_starts(outs)
    assert starts and starts[0] >= 1800
    assert len(starts) >= 8  # then one step per pilot step (period 0.65 s, two steps each)
    assert not any(o.reference.flags & ReferenceFlags.STANDBY for o in outs[-100:])


def test_coupling_is_continuous_for_the_robot():
    pilot = PausingPilot()
    pilot.pauses = ((0.0, 0.5),)
    core = ReferenceCore(ReferenceConfig())
    core.engage()
    outs = drive(core, pilot, range(1500))
    i = next(i for i, o in enumerate(outs) if any(e[0] == "engage" for e in o.events))
    before, after = outs[i - 1].reference, outs[i].reference
    assert np.abs(after.com_pos[:2] - before.com_pos[:2]).max() < 0.01
    assert np.abs(after.com_vel[:2]).max() < 0.01


def test_no_coupling_without_pilot_data_or_without_the_robot():
    core = ReferenceCore(ReferenceConfig())
    core.engage()
    for k in range(500):
        out = core.step(None, standing_robot(k), k, k * 0.001)
        assert out.reference.flags & ReferenceFlags.STANDBY
    assert core.engagement.state == ENGAGING
    core2 = ReferenceCore(ReferenceConfig())
    core2.engage()
    outs = drive(core2, ScriptedPilot(), range(500), robot=None)
    assert all(o.reference.flags & ReferenceFlags.ROBOT_STALE for o in outs)
    assert core2.engagement.state == ENGAGING


def test_a_fast_pilot_is_not_coupled():
    cfg = load(ReferenceConfig, overrides=["engage.max_pilot_speed=0.0"], env={})
    core = ReferenceCore(cfg)
    core.engage()

    class Moving(PausingPilot):
        def state(self, tick, dt=0.001):
            s = super().state(tick, dt)
            return s.replace(com_vel=np.array([0.2, s.com_vel[1]]))

    pilot = Moving()
    pilot.pauses = ((0.0, 1.0),)
    drive(core, pilot, range(1000))
    assert core.engagement.state == ENGAGING


def test_disengage_returns_to_standing_within_three_footfalls():
    pilot = PausingPilot(x_h=0.03)
    pilot.pauses = ((0.0, 0.5),)
    core = ReferenceCore(ReferenceConfig())
    core.engage()
    drive(core, pilot, range(4000))
    assert core.engagement.state == ENGAGED
    core.engage(False)
    assert core.engagement.state == DISENGAGING
    outs = drive(core, pilot, range(4000, 8000))
    rest = next(i for i, o in enumerate(outs) if o.reference.flags & ReferenceFlags.STANDBY)
    touchdowns = sum(e[0] == "touchdown" for o in outs[:rest] for e in o.events)
    assert touchdowns <= 3
    assert core.engagement.state == STANDBY
    assert not step_starts(outs[rest:])  # the pilot steps on; the robot stands
    # held where the robot stands (inside its feet), not where the walking Reference went:
    # this scripted robot never moves, and the Reference has walked away from its feet
    held = outs[-1].reference.com_pos[:2]
    assert held == pytest.approx(standing_robot(0).com_pos[:2], abs=1e-9)


def test_engage_config_is_validated():
    with pytest.raises(ConfigError, match=r"engage\.min_dsp_s"):
        load(ReferenceConfig, overrides=["engage.min_dsp_s=-1"], env={})


def test_the_held_standing_point_is_where_the_robot_stands_inside_its_feet():
    # the two-host run that fell: standing over its front (left) foot, feet staggered 15 cm,
    # disengaged; the last Reference's CoM, 12 cm behind, lay outside the feet's polygon
    from services.reference.support import SupportPolygon, foot_points, inside

    feet = np.array([[4.093, 0.124, 0.0], [3.944, -0.096, 0.0]])
    dh = ReferenceConfig().dsp_hold
    polygon = SupportPolygon(
        [foot_points((f[0], f[1]), 0.0, dh.foot_half_length) for f in feet], dh.polygon_margin
    )
    last = (3.979, 0.091)
    assert not inside(polygon.raw, last)

    def held_for(com_xy) -> tuple[float, float]:
        core = ReferenceCore(ReferenceConfig())
        robot = RobotState(tick=0, com_pos=np.array([*com_xy, 0.585]), com_vel=np.zeros(3),
                           foot_pos=feet)  # fmt: skip
        core.step(ScriptedPilot(x_h=0.0).state(0), robot, 0, 0.0)
        return core._standing_point(last)

    # standing inside its shrunk polygon: held right there (no shift on disengage)
    assert held_for((4.05, 0.02)) == pytest.approx((4.05, 0.02))
    # over the front foot, past the shrunk edge: moved just inside it, toward the centre
    held = held_for((4.098, 0.091))
    assert inside(polygon.shrunk, held, 1e-9)
    assert np.hypot(held[0] - 4.098, held[1] - 0.091) < 0.05
