"""Placements (deploy/placement.py, deploy/group.py) and the LocalBus between the nodes of
one process (common/local_bus.py), over a real Zenoh router."""

from __future__ import annotations

import shlex
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common.config import ServiceConfig
from common.local_bus import LocalBus, key_matches
from common.messages import MotorCommand
from common.runtime.client import Subscription
from common.runtime.node import Node
from common.runtime.session import open_session
from deploy.placement import PlacementError, place
from deploy.plan import compose_env, plan_stack
from deploy.settings import SettingsError

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]
ENV = {"TL_OUT": "runs/test", "TL_WAIT_FOR_START": "true", "TL_HMI_PORT": "50000"}


# -- key matching -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("pattern", "key", "match"),
    [
        ("tele/tello/robot/state", "tele/tello/robot/state", True),
        ("tele/tello/robot/state", "tele/tello/robot/command", False),
        ("tele/tello/health/*", "tele/tello/health/sim", True),
        ("tele/tello/health/*", "tele/tello/health/sim/x", False),
        ("tele/tello/rec/**", "tele/tello/rec/robot/state", True),
        ("tele/tello/rec/**", "tele/tello/rec", True),
        ("tele/tello/rec/**", "tele/tello/robot/state", False),
        ("tele/*/events", "tele/tello/events", True),
    ],
)
def test_key_matches_like_zenoh(pattern: str, key: str, match: bool) -> None:
    import zenoh

    assert key_matches(pattern, key) is match
    assert zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key)) is match


# -- the plan -----------------------------------------------------------------------------
def test_sides_puts_each_side_in_one_group_process_and_keeps_every_service() -> None:
    split = plan_stack(compose_env(ENV, base={}), {"pilot"}, ["controller.qp.solver=clarabel"])
    sides = plan_stack(
        compose_env(ENV, base={}), {"pilot"}, ["controller.qp.solver=clarabel"], None, "sides"
    )
    assert [s.name for s in split.specs] == [
        "router", "recorder", "sim", "controller", "reference", "hmi_gateway", "pilot"
    ]  # fmt: skip
    names = [s.name for s in sides.specs]
    assert names == ["router", "recorder", "robot_side", "hmi_side", "pilot"]
    assert sides.services == split.services == set(split.configs)
    robot = next(s for s in sides.specs if s.name == "robot_side")
    assert robot.argv[1:3] == ("-m", "deploy.group")
    argv = robot.argv
    members = [shlex.split(argv[i + 1]) for i, f in enumerate(argv) if f == "--member"]
    by_split = {s.name: list(s.argv[1:]) for s in split.specs}
    # each member runs exactly the command (settings included) it has on its own
    assert members == [by_split["sim"], by_split["controller"]]
    assert "qp.solver=clarabel" in members[1]


def test_an_unknown_placement_is_a_settings_error_naming_the_allowed() -> None:
    with pytest.raises(SettingsError, match="allowed values: split, sides, single"):
        plan_stack(compose_env(ENV, base={}), {"pilot"}, placement="everywhere")
    with pytest.raises(PlacementError, match="allowed values"):
        place([], "x")


def test_group_refuses_a_member_that_is_not_a_service(capsys) -> None:
    from deploy.cli import main

    assert main(["group", "--member", "-m deploy.router"]) == 2
    assert "expected 'NAME [ARGS...]' of a service" in capsys.readouterr().err
    assert main(["group", "--member", "nosuch --mode realtime"]) == 2
    assert "no service 'services.nosuch'" in capsys.readouterr().err
    assert main(["group", "--member", "sim", "--member", "-m services.sim"]) == 2
    assert "a service twice" in capsys.readouterr().err


# -- the LocalBus -------------------------------------------------------------------------
class Producer(Node):
    SERVICE = "producer"

    def __init__(self, cfg, session=None, bus=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.pub = self.publisher(self.keys.motor_command, qos="control")


class Consumer(Node):
    SERVICE = "consumer"

    def __init__(self, cfg, session=None, bus=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session, bus=bus)
        self.cmd_in = self.latest_input(self.keys.motor_command, MotorCommand)


def test_local_bus_hands_the_object_to_the_process_and_zenoh_carries_it_to_others(
    make_cfg, zenoh_cfg
) -> None:
    cfg = make_cfg(ServiceConfig)
    session, bus = open_session(cfg.zenoh), LocalBus()
    other = open_session(zenoh_cfg)
    producer = Producer(cfg, session=session, bus=bus)
    consumer = Consumer(cfg, session=session, bus=bus)
    remote = Subscription(other, producer.keys.motor_command, MotorCommand)
    try:
        time.sleep(0.5)  # the remote subscription reaches the producer's session
        msg = MotorCommand(seq=1, tick=7, torque=np.arange(10.0))  # the publisher's first seq
        producer.pub.put(msg)
        got = consumer.cmd_in.poll()
        assert got is msg  # no encode, no decode, no copy: the same immutable message
        assert consumer.cmd_in.poll() is None  # once, not again through Zenoh
        deadline = time.monotonic() + 2.0
        far: list[MotorCommand] = []
        while not far and time.monotonic() < deadline:
            far = remote.drain()
            time.sleep(0.01)
        assert [m.tick for m in far] == [7] and np.array_equal(far[0].torque, msg.torque)
        # a loop blocked in wait() returns on a local message, not at its timeout
        out: list = []
        waiter = threading.Thread(target=lambda: out.append(consumer.cmd_in.wait(5.0)))
        waiter.start()
        time.sleep(0.2)
        t0 = time.monotonic()
        producer.pub.put(MotorCommand(tick=8, torque=np.zeros(10)))
        waiter.join(5.0)
        assert out and out[0] is not None and out[0].tick == 8
        assert time.monotonic() - t0 < 0.5
    finally:
        remote.undeclare()
        consumer.close()
        producer.close()
        session.close()
        other.close()


# -- one program for every placement -----------------------------------------------------
def _motor_commands(placement: str, out: Path) -> dict[int, list[float]]:
    from common.recording import read_records
    from deploy.run import run_stack

    scenario = _scenario(out.parent)
    res = run_stack(str(scenario), "lockstep", out, progress=False, sets=["all.record.every=1"],
                    placement=placement)  # fmt: skip
    assert res.ok, res.reason
    cmds = {}
    for r in read_records(out / "session.mcap"):
        if r.kind == "MotorCommand":
            cmds[r.data["tick"]] = r.data["torque"]
    return cmds


def _scenario(out: Path) -> Path:
    scenario = out / "short-step-in-place.toml"
    text = (ROOT / "services/pilot/scenarios/step-in-place.toml").read_text()
    scenario.write_text(text.replace("15.0", "4.0"))
    return scenario


@pytest.fixture(scope="module")
def split_commands(tmp_path_factory) -> dict:
    return _motor_commands("split", tmp_path_factory.mktemp("split"))


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("placement", ["sides", "single"])
def test_lockstep_motor_commands_are_bit_identical_split_and_grouped(
    tmp_path, placement, split_commands
) -> None:
    split = split_commands
    grouped = _motor_commands(placement, tmp_path / placement)
    assert len(split) > 3500, len(split)
    # up to the scenario's end: after it the launcher stops the stack, and which service
    # stops first (the controller then holds its last Reference) is the OS's choice
    common_ticks = sorted(k for k in set(split) & set(grouped) if k <= 4000)
    assert len(common_ticks) == 4001
    differ = [k for k in common_ticks if split[k] != grouped[k]]
    assert not differ, f"{len(differ)} ticks differ, first {differ[:5]}"
    assert any(any(abs(x) > 0.5 for x in split[k]) for k in common_ticks)  # not a null stream
    print(f"{len(common_ticks)} MotorCommands equal under split and {placement}", file=sys.stderr)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_one_thread_loop_gives_the_split_stacks_motor_commands(tmp_path, split_commands):
    """deploy/closed_loop.py is a placement of the same nodes: one thread, an alone bus."""
    from deploy.closed_loop import SERVICES, run_scenario

    res = run_scenario(
        str(_scenario(tmp_path)), max_s=4.001, keep_commands=True,
        overrides={name: ["record.every=1"] for name in SERVICES},
    )  # fmt: skip
    assert res.commands is not None and len(res.commands) == 4001
    differ = [k for k in range(4001) if res.commands[k] != split_commands[k]]
    assert not differ, f"{len(differ)} ticks differ, first {differ[:5]}"


def test_the_one_thread_order_must_make_an_input_before_it_is_read() -> None:
    from common.dataflow import LOCKSTEP_ORDER
    from common.runtime.one_thread import OneThread
    from deploy.closed_loop import SERVICES, loop_nodes

    with loop_nodes("step-in-place") as nodes:
        services = {n: nodes[n] for n in SERVICES}
        swapped = list(LOCKSTEP_ORDER)
        swapped[2], swapped[3] = swapped[3], swapped[2]  # the reference before the gateway
        with pytest.raises(ValueError, match="reads 'human_state' of this tick"):
            OneThread(services, swapped)
        with pytest.raises(ValueError, match="runs stages"):
            OneThread(services, LOCKSTEP_ORDER[:-1])
        OneThread(services, LOCKSTEP_ORDER)
