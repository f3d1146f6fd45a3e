"""The drawn-pilot study in CI: a subset of `telelocomotion matrix` (docs/results.md).

The study is 24 pilots x {velocity-tracking, backward, stop, long-dsp} in the one-process
lockstep loop; its acceptance is no fall in >= 95 % of the runs. Here 8 of those runs,
pilots 0-7 taking the four scenarios in turn: the same rate, at most one fall in 8, and
every run that did not fall ends on its target.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import pytest

from deploy.matrix import Task, run_task

pytestmark = [pytest.mark.slow, pytest.mark.timeout(1200)]

SCENARIOS = ("velocity-tracking", "backward", "stop", "long-dsp")
SUBSET = [(seed, SCENARIOS[seed % 4]) for seed in range(8)]


def test_drawn_pilot_subset_of_the_matrix() -> None:
    tasks = [Task(seed, scenario) for seed, scenario in SUBSET]
    # one run per core, each in a fresh interpreter, as `telelocomotion matrix --jobs 2`
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        rows = list(pool.map(run_task, tasks))
    assert len(rows) == len(SUBSET)
    assert not [r for r in rows if r["error"]]
    fell = [(r["seed"], r["scenario"], r["fall_t"]) for r in rows if r["fell"]]
    assert len(fell) <= 1, f"falls: {fell}"
    for r in rows:
        if not r["fell"]:
            assert r["done"], (r["seed"], r["scenario"])
            assert abs(r["x_end_m"] - r["target_end_m"]) < 0.3, (r["seed"], r["scenario"])
