"""Pilots the stack was never tuned on, in realtime (the CI subset of the 12-pilot study:
`telelocomotion matrix --mode realtime --pilots 12 --scenarios velocity-tracking`, whose
table is in docs/results.md).

The acceptance of that study is a rate (no fall for at least 11 of 12 pilots), so the
subset checks one: of three pilots at most one falls, and every run ends on its own (no
error, no hang) with the others walking the whole course. On CI's shared host a realtime
fall of a drawn pilot happened that no local run reproduced (docs/results.md, "Realtime
in CI"); each fall is printed with its pilot, so the log keeps it."""

from __future__ import annotations

import pytest

from deploy.matrix import run_matrix
from tests.conftest import HOST_MISSED_SHARE, xfail_if_host_starved

pytestmark = [
    pytest.mark.alone,
    pytest.mark.slow,
    pytest.mark.timeout(900),
    pytest.mark.flaky(reruns=1),
]


def test_three_drawn_pilots_walk_velocity_tracking_in_realtime(tmp_path) -> None:
    rows = run_matrix(3, ["velocity-tracking"], mode="realtime", out=tmp_path)
    assert [r["seed"] for r in rows] == [0, 1, 2]
    for r in rows:
        assert not r["error"], r["error"]
        assert r["done"] or r["fell"], (r["seed"], "the run did not end on its own")
    for r in rows:
        if r["fell"]:
            print(f"pilot {r['seed']} fell at {r['fall_t']} s ({r['ticks_missed_share']} of "
                  f"the sim's periods missed): {r['pilot']}")  # fmt: skip
    # a fall on a host that missed > HOST_MISSED_SHARE of the periods is the host's
    fell = [r for r in rows if r["fell"] and (r["ticks_missed_share"] or 0.0) <= HOST_MISSED_SHARE]
    starved = [r for r in rows if r["fell"] and r not in fell]
    if len(starved) >= 2:
        xfail_if_host_starved(True, max(r["ticks_missed_share"] for r in starved), "2 pilots ")
    assert len(fell) <= 1, [(r["seed"], r["fall_t"]) for r in fell]
    for r in rows:
        if not r["fell"]:
            assert r["x_end_m"] >= 5.5, (r["seed"], r["x_end_m"])
