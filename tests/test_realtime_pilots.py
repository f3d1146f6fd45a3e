"""Pilots the stack was never tuned on, in realtime (the CI subset of the 12-pilot study:
`telelocomotion matrix --mode realtime --pilots 12 --scenarios velocity-tracking`, whose
table is in docs/results.md)."""

from __future__ import annotations

import pytest

from deploy.matrix import run_matrix

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900), pytest.mark.flaky(reruns=1)]


def test_three_drawn_pilots_walk_velocity_tracking_in_realtime(tmp_path) -> None:
    rows = run_matrix(3, ["velocity-tracking"], mode="realtime", out=tmp_path)
    assert [r["seed"] for r in rows] == [0, 1, 2]
    for r in rows:
        assert not r["error"], r["error"]
        assert not r["fell"], (r["seed"], r["fall_t"], r["pilot"])
        assert r["x_end_m"] >= 5.5, (r["seed"], r["x_end_m"])
