"""ControllerNode over real Zenoh: sim + controller + scripted reference in lockstep."""

from __future__ import annotations

import dataclasses
import time

import pytest

from common.config import TimingConfig
from common.keys import Keys
from common.messages import ControlMode, MotorCommand
from common.runtime.client import control
from common.runtime.session import open_session
from services.controller.config import ControllerConfig, NodeSettings
from services.controller.node import ControllerNode
from services.scripted_reference.config import ScriptedRefConfig
from services.scripted_reference.node import ScriptedReferenceNode
from services.sim.config import SimConfig, SimSettings
from services.sim.node import SimNode
from tests.conftest import xfail_if_host_starved

pytestmark = pytest.mark.alone

KEYS = Keys("tello")


def _timing(mode: str = "lockstep") -> TimingConfig:
    return dataclasses.replace(TimingConfig(), mode=mode, lockstep_timeout_s=1.0)


def _wait(pred, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


@pytest.mark.slow
def test_lockstep_stack_steps_in_place_over_zenoh(make_cfg, zenoh_cfg):
    session = open_session(zenoh_cfg)
    ticks = 1600  # 0.5 s stand, 0.5 s weight shift, then ~2 steps
    ctl = ControllerNode(
        dataclasses.replace(make_cfg(ControllerConfig), timing=_timing()), session=session
    )
    ref = ScriptedReferenceNode(
        dataclasses.replace(make_cfg(ScriptedRefConfig), timing=_timing()), session=session
    )
    sim = SimNode(
        dataclasses.replace(
            make_cfg(SimConfig),
            timing=_timing(),
            sim=dataclasses.replace(SimSettings(), max_ticks=ticks),
        ),
        session=session,
    )
    try:
        ctl.start()
        ref.start()
        time.sleep(0.2)
        sim.start()
        assert _wait(lambda: not sim._loop_thread.is_alive(), 120.0), "sim did not finish"
        assert sim.core.tick == ticks
        assert not sim.core.fallen, sim.core.fall_reason
        assert ctl.core.n_ticks == ticks
        assert ctl.core.sm.last_step_index is not None and ctl.core.sm.last_step_index >= 2
        assert ctl.counters.get("reference_timeouts", 0) == 0
        assert ctl.core.n_qp_failed == 0
        p50, p99 = ctl.stats.percentiles_us()
        print(f"controller node tick p50 {p50:.0f} us p99 {p99:.0f} us")
    finally:
        for node in (sim, ref, ctl):
            node.stop()
        for node in (sim, ref, ctl):
            node.join()
        session.close()


def test_controller_node_stands_without_reference_and_estops(make_cfg, zenoh_cfg):
    session = open_session(zenoh_cfg)
    ccfg = dataclasses.replace(
        make_cfg(ControllerConfig),
        timing=_timing(),
        node=dataclasses.replace(NodeSettings(), reference_input="latest"),
    )
    ctl = ControllerNode(ccfg, session=session)
    sim = SimNode(dataclasses.replace(make_cfg(SimConfig), timing=_timing()), session=session)
    commands: list[MotorCommand] = []
    sub = session.declare_subscriber(
        KEYS.motor_command, lambda s: commands.append(MotorCommand.from_bytes(s.payload.to_bytes()))
    )
    try:
        ctl.start()
        time.sleep(0.2)
        sim.start()
        assert _wait(lambda: sim.core.tick >= 300, 60.0)
        assert not sim.core.fallen
        assert commands and commands[-1].mode == ControlMode.TORQUE
        reply = control(session, KEYS, "controller", "estop")
        assert reply["ok"] and reply["estop"]
        assert control(session, KEYS, "controller", "info")["faulted"]
        n = len(commands)
        assert _wait(lambda: len(commands) > n + 20, 30.0)
        assert commands[-1].mode == ControlMode.DAMPING
        reply = control(session, KEYS, "controller", "reset")
        assert reply["ok"] and not reply["faulted"]
        bad = control(session, KEYS, "controller", "dance")
        assert not bad["ok"] and "unknown op" in bad["error"]
    finally:
        sub.undeclare()
        for node in (sim, ctl):
            node.stop()
        for node in (sim, ctl):
            node.join()
        session.close()


def test_realtime_controller_holds_the_realtime_sim(make_cfg, zenoh_cfg):
    """realtime: the sim paced at 1 kHz, the controller answering the newest state."""
    session = open_session(zenoh_cfg)
    timing = _timing("realtime")
    ctl = ControllerNode(
        dataclasses.replace(make_cfg(ControllerConfig), timing=timing), session=session
    )
    sim = SimNode(dataclasses.replace(make_cfg(SimConfig), timing=timing), session=session)
    try:
        ctl.start()
        time.sleep(0.2)
        sim.start()
        assert _wait(lambda: sim.core.tick >= 1500, 30.0)
        missed = sim.counters.get("overruns", 0) / max(sim.core.tick, 1)
        xfail_if_host_starved(sim.core.fallen or ctl.core.n_ticks <= 1000, missed)
        assert not sim.core.fallen, sim.core.fall_reason
        assert ctl.core.n_ticks > 1000  # answered most states (some are skipped when late)
        assert ctl.core.n_qp_failed == 0
    finally:
        for node in (sim, ctl):
            node.stop()
        for node in (sim, ctl):
            node.join()
        session.close()
