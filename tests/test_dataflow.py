"""common/dataflow.py against the code: types, keys, services, QoS, staleness, no stray delays."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import pytest

from common import hmi_wire, messages
from common.dataflow import EDGES, delay
from common.keys import SERVICES, Keys
from common.runtime.publish import _QOS
from services.controller.config import ControllerConfig
from services.hmi_gateway.config import HmiGatewayConfig
from services.pilot.config import PilotConfig
from services.recorder.config import RecorderConfig
from services.reference.config import ReferenceConfig
from services.sim.config import SimConfig

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {
    "controller": ControllerConfig,
    "hmi_gateway": HmiGatewayConfig,
    "pilot": PilotConfig,
    "recorder": RecorderConfig,
    "reference": ReferenceConfig,
    "sim": SimConfig,
}
ZENOH = [e for e in EDGES.values() if e.transport == "zenoh"]


def test_every_edge_names_known_services_and_types() -> None:
    for e in EDGES.values():
        assert e.producer in SERVICES, e.name
        assert set(e.consumers) <= set(SERVICES), e.name
        assert e.delay is None or e.delay >= 0, e.name
        module = messages if e.transport == "zenoh" else hmi_wire
        assert getattr(module, e.message.__name__) is e.message, e.name
    for e in ZENOH:
        assert issubclass(e.message, messages.Message), e.name


def test_every_zenoh_edge_has_a_key_and_a_qos_preset() -> None:
    keys = Keys()
    for e in ZENOH:
        assert isinstance(getattr(Keys, e.key), property), e.name
        expr = e.key_expr(keys)
        assert expr.startswith(keys.ns + "/"), e.name
        assert ("/rec/" in expr) == e.via_rec, e.name
        assert e.qos in _QOS, e.name
    for e in EDGES.values():
        if e.transport == "udp":
            assert e.key == "" and e.qos == "", e.name


def test_every_staleness_limit_is_a_field_of_each_consumer_config() -> None:
    for e in EDGES.values():
        if e.stale is None:
            continue
        for consumer in e.consumers:
            value: object = CONFIGS[consumer]()
            for part in e.stale.split("."):
                assert dataclasses.is_dataclass(value), (e.name, consumer, e.stale)
                value = getattr(value, part)
            assert isinstance(value, float) and value > 0, (e.name, consumer, e.stale)


def test_delay_of_an_edge_nobody_waits_for_is_an_error() -> None:
    assert delay("reference") == EDGES["reference"].delay
    with pytest.raises(ValueError, match="no lockstep delay"):
        delay("robot_watch")


def _tick_minus_literal(path: Path) -> list[str]:
    """``tick - 1``, ``k - 2``, ``self.tick - 1`` ... in the code (not in docstrings)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not (isinstance(node, ast.BinOp) and isinstance(node.op, ast.Sub)):
            continue
        left = node.left
        name = left.id if isinstance(left, ast.Name) else getattr(left, "attr", None)
        if name in ("tick", "k") and isinstance(node.right, ast.Constant):
            found.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_no_lockstep_delay_literal_outside_the_table() -> None:
    files = [*sorted((ROOT / "services").rglob("*.py")), ROOT / "deploy" / "closed_loop.py"]
    found = [hit for path in files for hit in _tick_minus_literal(path)]
    assert found == []


def test_no_node_has_a_tick_loop_of_its_own() -> None:
    """Nodes declare stages; the runtime (common/runtime/ticks.py) runs the loops."""
    nodes = sorted((ROOT / "services").glob("*/node.py"))
    assert len(nodes) >= 7
    for path in nodes:
        text = path.read_text()
        assert "def loop(" not in text, path
        assert "while not self.stopping" not in text, path
        assert "def loop_lockstep" not in text and "def loop_realtime" not in text, path
