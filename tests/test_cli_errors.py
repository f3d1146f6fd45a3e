"""CLI manners: what a user can fix ends in one line on stderr and exit code 2, no traceback,
and a run that cannot start writes no run folder."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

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
