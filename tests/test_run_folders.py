"""Run folders: a new one per run, runs/latest on the newest, --out relative to the caller."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy.run_folder import new_run_folder, point_latest
from tests.scenarios import short_step_in_place

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]


def test_each_run_gets_a_new_folder_named_for_its_scenario_and_time(tmp_path) -> None:
    now = time.mktime((2026, 12, 18, 15, 4, 5, 0, 0, -1))
    first = new_run_folder("services/pilot/scenarios/stop.toml", tmp_path, now)
    assert first == tmp_path / "stop-20261218-150405"
    first.mkdir()
    second = new_run_folder("stop", tmp_path, now)  # the same second: a suffix, not a reuse
    assert second == tmp_path / "stop-20261218-150405-2"


def test_latest_is_a_relative_link_moved_to_the_newest(tmp_path) -> None:
    a, b = tmp_path / "stop-1", tmp_path / "stop-2"
    a.mkdir()
    b.mkdir()
    (b / "report.md").write_text("b")
    point_latest(a)
    latest = point_latest(b)
    assert latest.is_symlink() and os.readlink(latest) == "stop-2"  # survives moving runs/
    assert (latest / "report.md").read_text() == "b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest", "stop-1", "stop-2"]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_relative_out_is_the_callers_and_holds_the_whole_run(tmp_path) -> None:
    # before, a relative --out from another directory split the run in two: the report in
    # the caller's directory, the recording under the repository (the services' cwd)
    scenario = short_step_in_place(tmp_path, 2.0)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "deploy.cli", "run", "--quiet", "--scenario", str(scenario),
           "--out", "here/run"]  # fmt: skip
    p = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=280)
    assert p.returncode == 0, p.stdout + p.stderr
    out = tmp_path / "here" / "run"
    for name in ("report.md", "metrics.json", "session.mcap", "run.json"):
        assert (out / name).exists(), name
    assert not (ROOT / "here").exists()
