"""CLI manners: what a user can fix ends in one line on stderr and exit code 2, no traceback,
and a run that cannot start writes no run folder."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=60)  # fmt: skip


def _closed_port() -> int:
    with socket.socket() as s:  # bound then closed: nothing listens there
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _one_line_error(p: subprocess.CompletedProcess, verb: str) -> str:
    assert p.returncode == 2, p.stdout + p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"telelocomotion {verb}: "), p.stderr
    return lines[0]


def test_video_of_a_missing_folder(tmp_path) -> None:
    line = _one_line_error(_cli("video", str(tmp_path / "nothing"), cwd=tmp_path), "video")
    assert "session.mcap" in line


@pytest.mark.parametrize("args", [("status", "--wait", "0.5"), ("ctl", "sim", "status")])
def test_status_and_ctl_without_a_stack(tmp_path, args) -> None:
    router = f"tcp/127.0.0.1:{_closed_port()}"
    line = _one_line_error(_cli(*args, "--router", router, cwd=tmp_path), args[0])
    assert "Unable to connect" in line and "is a stack up?" in line


def test_an_unknown_scenario_names_the_known_ones_and_writes_no_run_folder(tmp_path) -> None:
    out = tmp_path / "run"
    line = _one_line_error(_cli("run", "--scenario", "nope", "--out", str(out), cwd=tmp_path),
                           "run")  # fmt: skip
    assert "'nope'" in line and "velocity-tracking" in line
    assert not out.exists()


def _one_line_failure(p: subprocess.CompletedProcess, verb: str, code: int = 1) -> str:
    assert p.returncode == code, p.stdout + p.stderr
    assert "Traceback" not in p.stderr + p.stdout, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"telelocomotion {verb}: "), p.stderr
    return lines[0]


def test_status_and_ctl_with_a_router_but_no_service(tmp_path, router_endpoint) -> None:
    status = _cli("status", "--wait", "0.3", "--router", router_endpoint, cwd=tmp_path)
    assert "no service answers" in _one_line_failure(status, "status")
    ctl = _cli("ctl", "sim", "status", "--timeout", "0.5", "--router", router_endpoint,
               cwd=tmp_path)  # fmt: skip
    assert "no route to tele/tello/ctl/sim" in _one_line_failure(ctl, "ctl")
    assert not ctl.stdout  # no JSON of a reply that never came


@pytest.mark.slow
def test_a_run_that_never_started_writes_no_report(tmp_path) -> None:
    out = tmp_path / "run"
    p = _cli("run", "--scenario", "stop", "--start-timeout", "0.1", "--out", str(out),
             "--set", "all.timing.rt_priority=0", cwd=tmp_path)  # fmt: skip
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert "telelocomotion run: did not start (no liveliness from" in p.stderr
    assert not (out / "report.md").exists() and not (out / "metrics.json").exists()
    assert (out / "logs").is_dir()  # what the services said is kept


def test_the_progress_line_fits_80_columns(capsys) -> None:
    import numpy as np

    from common.messages import Health, RobotState
    from deploy.run import _print_progress

    health = {n: Health(service=n, state=s) for n, s in [
        ("hmi_gateway", "degraded"), ("reference", "active"), ("controller", "faulted"),
        ("sim", "active"), ("pilot", "active"), ("recorder", "active")]}  # fmt: skip
    state = RobotState(tick=123456, com_pos=np.array([-12.5, 0.0, 0.9]),
                       com_vel=np.array([-1.25, 0.0, 0.0]))  # fmt: skip
    _print_progress(None, None, 1234.5, {}, 0.001)
    _print_progress(state, 0.0, 12345.6, health, 0.001)
    _print_progress(state, 0.0, 12.0, {n: Health(service=n, state="active") for n in health}, 1e-3)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and all(len(line) < 80 for line in lines), lines
    assert "controller:faulted" in lines[1] and "all active" in lines[2]


def test_the_report_says_the_mode_the_run_ran_in(tmp_path) -> None:
    from deploy.report import write_report

    (tmp_path / "run.json").write_text('{"mode": "realtime"}')
    m = write_report(tmp_path, scenario="stop")
    assert m["mode"] == "realtime"
    assert (tmp_path / "report.md").read_text().splitlines()[0] == "# Run report: stop (realtime)"
