"""The controller behind the real reference service: pilot -> reference -> controller -> sim.

In process, lockstep order of DESIGN section 5, the cores only (no UDP, no Zenoh): the
virtual pilot's cRIO sample becomes a HumanState as the gateway would make it (contact from
foot height), ReferenceCore makes Reference(k) from HumanState(k) and RobotState(k-1), the
controller answers RobotState(k) with Reference(k-1). The haptic force is NOT fed back to
the pilot here: this checks that the controller tracks the reference service's output
(footholds, CoM targets, force feedforward, adaptive T_SSP), not the bilateral loop.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.config import load
from common.messages import HumanState
from services.controller.config import ControllerConfig
from services.controller.core import ControllerCore
from services.pilot.config import PilotConfig
from services.pilot.node import make_core
from services.reference.config import ReferenceConfig
from services.sim.config import SimConfig
from services.sim.core import SimCore
from tests.conftest import walking_core


@pytest.mark.slow
def test_controller_steps_with_the_reference_service_and_virtual_pilot():
    pcfg = load(PilotConfig, overrides=['pilot.scenario="step-in-place"'], env={})
    pilot = make_core(pcfg)
    ref = walking_core(load(ReferenceConfig, env={}))
    ctl = ControllerCore(load(ControllerConfig, env={}))
    sim = SimCore(load(SimConfig, env={}))
    contact_z = pcfg.human.contact_z
    states = []
    ref_prev = None
    touchdowns = 0
    seconds = 8.0
    for k in range(round(seconds * 1000)):
        st = sim.state()
        states.append(st)
        seen = states[k - 2] if k >= 2 else None  # the pilot sees RobotState(k-2)
        if seen is None:
            out = pilot.step(k, None, None, None)
        else:
            out = pilot.step(k, None, float(seen.com_pos[0]), float(seen.com_vel[0]))
        s = out.sample
        contact = (
            np.array(s.contact)
            if s.contact is not None
            else np.array([s.foot_pos[0, 2] < contact_z, s.foot_pos[1, 2] < contact_z])
        )
        human = HumanState(
            tick=k, t=k * 0.001, com_pos=s.com_pos, com_vel=s.com_vel, cop=s.cop,
            torso_rpy=s.torso_rpy, foot_pos=s.foot_pos, foot_vel=s.foot_vel, wrench=s.wrench,
            contact=contact,
        )  # fmt: skip
        ro = ref.step(human, states[k - 1] if k >= 1 else None, k, k * 0.001)
        cmd, status, events = ctl.step(st, ref_prev, k)
        touchdowns += sum(kind == "touchdown" for kind, _ in events)
        assert status.qp_status == 0
        ref_prev = ro.reference
        sim.step(cmd)
        assert not sim.fallen, f"fell at {k / 1000:.2f} s: {sim.fall_reason}"
        assert not ctl.faulted, ctl.fault_reason
    assert touchdowns >= 15  # the pilot steps at ~0.38 s per step after 0.5 s
    assert abs(sim.state().com_pos[0] - 0.01) < 0.1  # stepping in place
