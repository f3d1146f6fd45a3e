"""deploy/: compose.yaml is valid for every service's real config, the CLI answers."""

from __future__ import annotations

import argparse
import importlib
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

from common.config import ServiceConfig
from common.runtime.service import load_service_config, service_argparser
from deploy import router
from deploy.compose import ComposeError, interpolate, load_compose

ROOT = Path(__file__).resolve().parents[1]


def test_interpolation_like_compose() -> None:
    env = {"A": "1", "EMPTY": ""}
    assert interpolate("${A}", env) == "1"
    assert interpolate("${B:-x}", env) == "x"
    assert interpolate("${EMPTY:-x}", env) == "x"
    assert interpolate("${EMPTY-x}", env) == ""
    assert interpolate("$$A", env) == "$A"
    with pytest.raises(ComposeError, match="B is not set"):
        interpolate("${B}", env)


def _config_class(service: str) -> type[ServiceConfig]:
    module = importlib.import_module(f"services.{service}.config")
    classes = [
        c
        for _, c in inspect.getmembers(module, inspect.isclass)
        if issubclass(c, ServiceConfig)
        and c is not ServiceConfig
        and c.__module__ == module.__name__
    ]
    assert len(classes) == 1, classes
    return classes[0]


def test_every_compose_command_is_a_valid_service_config(tmp_path) -> None:
    env = {"TL_OUT": str(tmp_path), "TL_WAIT_FOR_START": "true", "TL_HMI_PORT": "50000"}
    specs = load_compose(env, profiles={"pilot"})
    names = [s.name for s in specs]
    assert names[0] == "router"
    assert set(names) == {
        "router",
        "recorder",
        "sim",
        "controller",
        "reference",
        "hmi_gateway",
        "pilot",
    }
    assert "pilot" not in [s.name for s in load_compose(env)]  # optional profile
    for spec in specs:
        if spec.name == "router":
            assert spec.argv[1:3] == ("-m", "deploy.router")
            parser = argparse.ArgumentParser()
            router.add_arguments(parser)
            # at the stack's SCHED_FIFO level, as every service (none of them starves it)
            assert parser.parse_args(list(spec.argv[3:])).rt_priority == 1
            continue
        assert spec.argv[1:3] == ("-m", f"services.{spec.name}")
        args = service_argparser(spec.name).parse_args(list(spec.argv[3:]))
        cfg = load_service_config(_config_class(spec.name), args)
        assert cfg.zenoh.connect == ["tcp/127.0.0.1:7447"]
        assert cfg.timing.mode == "lockstep"


def test_cli_help_and_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for word in ("router", "service", "run", "status", "report"):
        assert word in out
    ver = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "--version"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert ver.startswith("telelocomotion ")


def test_service_reports_a_bad_config_key(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "services.recorder", "--set", "recorder.bogus=1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "unknown config key 'recorder.bogus'" in proc.stderr
    assert "allowed keys here" in proc.stderr
