"""`telelocomotion run --from FOLDER`: a run folder runs its run again (lockstep: the same
MotorCommand stream), and a folder that is not a run record fails in one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from common.recording import read_records
from tests.conftest import xfail_if_host_starved
from tests.scenarios import short_step_in_place

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", "run", "--quiet", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip


def _commands(folder: Path) -> dict[int, list[float]]:
    return {
        r.data["tick"]: r.data["torque"]
        for r in read_records(folder / "session.mcap")
        if r.kind == "MotorCommand"
    }


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_run_folder_runs_again_to_the_same_motor_commands(tmp_path) -> None:
    scenario = short_step_in_place(tmp_path, 3.0)
    first, again = tmp_path / "first", tmp_path / "again"
    p = _run("--scenario", str(scenario), "--out", str(first), "--set", "all.record.every=1",
             "--set", "pilot.seed=7")  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    scenario.unlink()  # the folder keeps its own copy
    q = _run("--from", str(first), "--out", str(again))
    assert q.returncode == 0, q.stdout + q.stderr
    record = json.loads((again / "run.json").read_text())
    assert "pilot.seed=7" in record["settings"] and record["mode"] == "lockstep"
    a, b = _commands(first), _commands(again)
    ticks = [k for k in sorted(set(a) & set(b)) if k <= 3000]  # up to the scenario's end
    assert len(ticks) == 3001
    assert all(a[k] == b[k] for k in ticks), [k for k in ticks if a[k] != b[k]][:5]
    # a flag given with --from wins over the record's
    r = _run("--from", str(first), "--out", str(tmp_path / "rt"), "--mode", "realtime")
    if r.returncode != 0 and (tmp_path / "rt" / "metrics.json").is_file():
        m = json.loads((tmp_path / "rt" / "metrics.json").read_text())
        xfail_if_host_starved(bool(m.get("fell")), m.get("sim_ticks_missed_share"))
    assert r.returncode == 0, r.stdout + r.stderr
    record = json.loads((tmp_path / "rt" / "run.json").read_text())
    assert record["mode"] == "realtime" and "pilot.seed=7" in record["settings"]


def test_run_from_a_folder_without_a_record_fails_in_one_line(tmp_path) -> None:
    p = _run("--from", str(tmp_path), "--out", str(tmp_path / "x"))
    assert p.returncode == 2
    assert "not a run record" in p.stderr and "Traceback" not in p.stderr
    p = _run("--from", str(tmp_path))  # without --out: a new folder, but no record to read
    assert p.returncode == 2 and "not a run record" in p.stderr
