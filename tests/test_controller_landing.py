"""Landing (`blend.landing`): a landed leg is loaded only once its foot is on the ground.

The controller stepping in place in the MuJoCo sim with the scripted reference; at the
first touchdown the foot's measured contact is taken away for a while and the robot shown
to the controller 2 cm higher than it is (as when a fast foot bounces off the ground), and
the controller's response is compared for the two landings (docs/controller.md, "Landing").
"""

from __future__ import annotations

import numpy as np
import pytest

from common.config import load
from common.messages import LEFT, RIGHT, RobotState
from services.controller.config import ControllerConfig
from services.controller.core import ControllerCore
from services.scripted_reference.core import ScriptedConfig, ScriptedReference
from services.sim.config import SimConfig
from services.sim.core import SimCore

pytestmark = pytest.mark.timeout(120)

BOUNCE_TICKS = 40  # the foot measured off the ground after its touchdown [ms]
BOUNCE_HEIGHT = 0.02  # m the robot is shown above where it is while the foot "bounces"


def _without_contact(st: RobotState, leg: int, lift: float) -> RobotState:
    force = st.contact_force.copy()
    force[2 * leg : 2 * leg + 2] = 0.0
    qpos = st.qpos.copy()
    qpos[2] += lift
    return RobotState(
        tick=st.tick,
        qpos=qpos,
        qvel=st.qvel,
        contact_force=force,
        com_pos=st.com_pos,
        com_vel=st.com_vel,
        foot_pos=st.foot_pos,
    )


def _stepping_in_place(setting: str):
    """A controller with one setting, the sim, and the scripted reference stepping in place."""
    cfg = load(ControllerConfig, overrides=[setting], env={})
    sim = SimCore(load(SimConfig, env={}))
    ref = ScriptedReference(ScriptedConfig(t_stand=0.3), sim.state())
    return cfg, ControllerCore(cfg), sim, ref


def _first_landing(landing: str, lift: float = BOUNCE_HEIGHT):
    """Step in place until the first touchdown, then hide that foot's contact from the
    controller for BOUNCE_TICKS and show it the robot ``lift`` higher; per hidden tick: the
    QP's normal-force bound on the landed foot and the landed foot's world position."""
    _, ctl, sim, ref = _stepping_in_place(f'blend.landing="{landing}"')
    prev = None
    landed: int | None = None
    ub, feet = [], []
    for k in range(3000):
        st = sim.state()
        shown = st if landed is None else _without_contact(st, landed, lift)
        cmd, _, events = ctl.step(shown, prev, k)
        if landed is not None:
            ub.append(float(ctl.info.fz_ub[2 * landed]))
            feet.append(st.foot_pos[landed].copy())
            if len(ub) == BOUNCE_TICKS:
                return landed, np.asarray(ub), np.asarray(feet)
        for kind, payload in events:
            if kind == "touchdown" and landed is None:
                landed = int(payload["side"])
        prev = ref.step(k, st)
        sim.step(cmd)
        assert not sim.fallen
    raise AssertionError("no touchdown in 3 s of stepping")


def test_a_foot_off_the_ground_after_touchdown_is_not_loaded():
    leg, ub, _ = _first_landing("contact")
    assert leg in (LEFT, RIGHT)
    # the landing's first tick counted (contact at touchdown), then no more: the QP may
    # ask the foot for at most the load of a few milliseconds of its 60 ms ramp
    assert ub.max() < 0.02 * 15.8 * 9.81
    # the timed blend loads it regardless: 40 ms into its 60 ms ramp, over half of the
    # 0.5 m g it bounds a landed foot by until the ramp ends
    _, ub_timed, _ = _first_landing("timed")
    assert ub_timed[-1] > 0.25 * 15.8 * 9.81


def test_a_landed_foot_off_the_ground_is_held_where_it_touched_down():
    _, _, feet = _first_landing("contact")
    assert np.linalg.norm(feet[-1, :2] - feet[0, :2]) < 0.01


def test_a_foot_resting_where_it_landed_is_loaded_at_any_force():
    # on the ground at the height it touched down at, a foot measured at 0 N loads on time
    # (a light touch is not a bounce: the reference's closed-loop test fell without this)
    _, ub, _ = _first_landing("contact", lift=0.0)
    assert ub[-1] > 0.25 * 15.8 * 9.81


TOE_UP = 0.15  # rad the foot is shown pitched toe-up from its touchdown on (a heel strike)
ANKLE_QPOS = (11, 16)  # left_ankle, right_ankle in RobotState.qpos


def _heel_strike(setting: str):
    """Step in place until a swing foot's force first passes the touchdown threshold; from
    that tick on show the controller that foot pitched toe-up by TOE_UP about its ankle (its
    heel down, its centre ~5 mm and its toe ~15 mm up), its contact hidden after the first
    tick: as a heel strike that bounced. Per hidden tick: the QP's bound on that foot, and the
    shown foot's lowest and highest sole point and its centre (controller kinematics)."""
    cfg, ctl, sim, ref = _stepping_in_place(setting)
    prev = None
    struck: int | None = None
    ub, heights = [], []
    for k in range(3000):
        st = sim.state()
        step = ctl.sm.step
        fz = st.contact_force[:, 2]
        if (
            struck is None
            and step is not None
            and step.s >= cfg.contact.early_touchdown_s
            and fz[2 * step.swing] + fz[2 * step.swing + 1] > cfg.contact.touchdown_force
        ):
            struck = step.swing
        shown = st
        if struck is not None:
            qpos = st.qpos.copy()
            qpos[ANKLE_QPOS[struck]] -= TOE_UP
            force = st.contact_force.copy()
            if ub or heights:  # the strike's own tick shows its force; then it has bounced
                force[2 * struck : 2 * struck + 2] = 0.0
            shown = RobotState(
                tick=st.tick, qpos=qpos, qvel=st.qvel, contact_force=force,
                com_pos=st.com_pos, com_vel=st.com_vel, foot_pos=st.foot_pos,
            )  # fmt: skip
        cmd, _, _ = ctl.step(shown, prev, k)
        if struck is not None:
            pts = ctl.kin.point_pos[2 * struck : 2 * struck + 2, 2]
            heights.append((pts.min(), pts.max(), ctl.kin.foot_pos[struck, 2]))
            ub.append(float(ctl.info.fz_ub[2 * struck]))
            if len(ub) == BOUNCE_TICKS:
                return np.asarray(ub), np.asarray(heights)
        prev = ref.step(k, st)
        sim.step(cmd)
        assert not sim.fallen
    raise AssertionError("no touchdown in 3 s of stepping")


LOWEST = 'blend.landing_ground="lowest_point"'
CENTRE = 'blend.landing_ground="centre"'
# stepping in place the CoM sways at a few cm/s: over this, every landing is a fast one
FAST_ALWAYS = "blend.fast_speed=0.001"


@pytest.mark.parametrize("setting", [LOWEST, FAST_ALWAYS])
def test_a_heel_strike_waits_for_the_toe_with_the_ground_at_the_lowest_point(setting):
    ub, h = _heel_strike(setting)
    low, high, centre = h[0]
    assert high - low > 0.01 and low < centre < high  # the fiction is a toe-up foot
    # counted as touching by its centre (no higher than at the strike, on most ticks), the
    # foot is loaded though its toe is 15 mm up (27 N of its ramp in 25 ms, measured)
    ub_centre, _ = _heel_strike(CENTRE)
    assert ub_centre.max() > 0.1 * 15.8 * 9.81
    # with the ground at the heel, the toe is not down: the foot waits at its first tick's load
    assert ub.max() < 0.02 * 15.8 * 9.81


def _full_load_after_touchdown(setting: str) -> float:
    """Seconds from the first touchdown until the landed foot's QP bound is fz_max."""
    cfg, ctl, sim, ref = _stepping_in_place(setting)
    prev = None
    landed: int | None = None
    t_td = 0.0
    for k in range(3000):
        st = sim.state()
        cmd, _, events = ctl.step(st, prev, k)
        if landed is not None and ctl.info.fz_ub[2 * landed] >= cfg.qp.fz_max:
            return k * ctl.dt - t_td
        for kind, payload in events:
            if kind == "touchdown" and landed is None:
                landed, t_td = int(payload["side"]), k * ctl.dt
        prev = ref.step(k, st)
        sim.step(cmd)
        assert not sim.fallen
    raise AssertionError("no loaded touchdown in 3 s of stepping")


def test_a_landing_at_speed_loads_over_the_fast_window():
    # stepping in place is slower than blend.fast_speed: the landing blends over `duration`
    slow = _full_load_after_touchdown(CENTRE)
    fast = _full_load_after_touchdown(FAST_ALWAYS)
    cfg = load(ControllerConfig, env={})
    assert cfg.blend.fast_duration < cfg.blend.duration
    assert slow == pytest.approx(cfg.blend.duration, abs=0.006)
    assert fast == pytest.approx(cfg.blend.fast_duration, abs=0.006)
