"""Engagement in the whole closed loop (lockstep, every core in one process, deterministic):
the robot stands until engaged, and an engage sent mid-stride couples at the pilot's pause."""

from __future__ import annotations

import pytest

from deploy.closed_loop import run_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def _coupled_tick(res) -> int:
    return next(
        e["tick"]
        for e in res.events
        if e["kind"] == "engage" and e["payload"].get("state") == "engaged"
    )


def _robot_steps(res) -> list[int]:
    return [
        e["tick"] for e in res.events if e["kind"] == "step_start" and e["source"] == "controller"
    ]


def test_never_engaged_the_robot_stands_while_the_pilot_steps() -> None:
    res = run_scenario("step-in-place", max_s=6.0, engage_at_s=None)
    assert not res.fell
    assert not _robot_steps(res)
    assert (
        any(e["kind"] == "step_start" and e["source"] == "reference" for e in res.events) is False
    )
    assert abs(res.max_x) < 0.02 and abs(res.min_x) < 0.02


def test_engaged_mid_stride_couples_at_the_pause_and_walks() -> None:
    res = run_scenario("pause", engage_at_s=1.5, stand_after_s=1.0)
    assert not res.fell, (res.fall_t, res.fall_reason)
    coupled = _coupled_tick(res)
    # the pilot steps in place until 3.0 s, then stands 1.5 s: coupled in that pause
    assert 3000 < coupled < 4500, coupled
    steps = _robot_steps(res)
    assert steps and min(steps) > coupled
    assert res.final_x > 1.2  # the 1.5 m walk at 0.15 m/s that follows
