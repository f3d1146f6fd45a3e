"""Integration: every service in one process over real Zenoh, the pilot on real UDP, lockstep."""

from __future__ import annotations

import numpy as np
import pytest

from tests.stack import InProcessStack

pytestmark = [pytest.mark.alone, pytest.mark.slow]


def _fell(s: InProcessStack) -> bool:
    return bool(s.kinds("fall"))


def test_step_in_place_short(router_endpoint, tmp_path) -> None:
    stack = InProcessStack(router_endpoint, "step-in-place", out=tmp_path)
    stack.start()
    try:
        stack.run_until(4000, wall_timeout=150.0, stop_if=_fell)
    finally:
        joined = stack.stop()
    assert all(joined.values()), joined
    assert not _fell(stack), [e.payload for e in stack.kinds("fall")]
    ticks = [s.tick for s in stack.state_log]
    assert ticks[-1] >= 3999
    assert ticks == sorted(ticks)
    assert len(stack.kinds("touchdown", "controller")) >= 6
    assert len(stack.kinds("touchdown", "reference")) >= 6
    x = np.array([s.com_pos[0] for s in stack.state_log])
    assert abs(x[-1] - x[0]) < 0.2
    gw = stack.nodes["hmi_gateway"]
    assert not any(k.startswith("rejected") and v for k, v in gw.counters.items()), gw.counters
    assert (tmp_path / "session.mcap").stat().st_size > 10_000


def test_short_walk(router_endpoint) -> None:
    stack = InProcessStack(router_endpoint, "velocity-tracking")
    stack.start()
    try:
        stack.run_until(12000, wall_timeout=400.0, stop_if=_fell)
    finally:
        stack.stop()
    assert not _fell(stack), [e.payload for e in stack.kinds("fall")]
    x = np.array([s.com_pos[0] for s in stack.state_log])
    assert x[-1] - x[0] > 0.3, f"walked {x[-1] - x[0]:.2f} m in 12 s"
