"""Run folders: a new folder per run, `latest`, the record of what ran (`run.json`, each
service's resolved config, the scenario file) and reading it back for `run --from`."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from deploy.plan import Plan

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs"


def new_run_folder(scenario: str, runs: Path = RUNS, now: float | None = None) -> Path:
    """``runs/<scenario>-<YYYYmmdd-HHMMSS>`` (a suffix -2, -3 ... if that one exists)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(time.time() if now is None else now))
    base = f"{Path(scenario).stem}-{stamp}"
    out, n = runs / base, 2
    while out.exists():
        out, n = runs / f"{base}-{n}", n + 1
    return out


def point_latest(out: Path) -> Path:
    """Make ``<out's parent>/latest`` a relative symlink to ``out``, replaced atomically."""
    latest = out.parent / "latest"
    tmp = out.parent / ".latest.tmp"
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    tmp.symlink_to(out.name, target_is_directory=True)
    os.replace(tmp, latest)
    return latest


def git_commit(root: Path = ROOT) -> str | None:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def git_dirty(root: Path = ROOT) -> bool | None:
    try:
        out = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root, capture_output=True, text=True, timeout=10,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return bool(out.stdout.strip()) if out.returncode == 0 else None


def write_run_record(
    out: Path,
    plan: Plan,
    mode: str,
    command: Sequence[str] | None = None,
    **extra: Any,
) -> None:
    """``config/<service>.toml`` (each service's resolved config) and ``run.json``."""
    from common.config import to_dict
    from common.toml_writer import dumps_toml

    cfg_dir = out / "config"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    for name, cfg in plan.configs.items():
        (cfg_dir / f"{name}.toml").write_text(
            dumps_toml(to_dict(cfg), header=f"resolved config of {name} for this run")
        )
    record = {
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
        "mode": mode,
        **extra,
        "seeds": {name: cfg.seed for name, cfg in plan.configs.items()},
        "command": list(sys.argv if command is None else command),
        "settings": [f"{svc}.{ov}" for svc, ov in plan.settings],
        "placement": plan.placement,
        "services": {s.name: list(s.argv) for s in plan.specs},
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    (out / "run.json").write_text(json.dumps(record, indent=1))


def scenario_path(scenario: str) -> Path:
    """The scenario's file; ConfigError (naming the known ones) before anything is written."""
    from services.pilot.scenario import load_scenario

    return Path(load_scenario(scenario).path)


def auto_wall_limit(scenario_file: Path) -> float:
    """``--timeout 0``: a wall-clock limit well past the scenario's end even at a fifth of
    real time, so a run whose end never arrives fails instead of waiting an hour."""
    from services.pilot.scenario import TargetTrajectory, load_scenario

    return 120.0 + 5.0 * TargetTrajectory(load_scenario(str(scenario_file))).end_t


def keep_scenario(src: Path, out: Path) -> None:
    """The scenario file beside the run's record (``run --from`` runs that copy)."""
    if src.resolve() != (out / "scenario.toml").resolve():
        (out / "scenario.toml").write_text(src.read_text())


class RunFromError(ValueError):
    """A run folder that cannot be run again."""


def from_run(folder: Path) -> dict[str, Any]:
    """What ``run --from FOLDER`` runs: the scenario file, mode, placement, engage time,
    settings and whether it was secure, recorded in FOLDER (run.json, scenario.toml);
    RunFromError names what is missing. The services' defaults are the code's: the same
    commit reproduces the run."""
    record_path = folder / "run.json"
    try:
        record = json.loads(record_path.read_text())
    except (OSError, ValueError) as exc:
        raise RunFromError(f"{record_path}: not a run record ({exc})") from None
    if record.get("kind") != "run":
        raise RunFromError(f"{record_path}: kind {record.get('kind')!r}, not a `run` record")
    scenario = folder / "scenario.toml"
    if not scenario.is_file():
        raise RunFromError(f"{scenario}: missing (a run folder from before `run --from`)")
    return {
        "scenario": str(scenario.resolve()),
        "mode": record["mode"],
        "placement": record.get("placement", "split"),
        "engage_at_s": record.get("engage_at_s", 0.0),
        "sets": list(record.get("settings", [])),
        "git_commit": record.get("git_commit"),
        "secure": bool(record.get("secure", False)),
    }
