"""The one config loader: precedence and errors that name key, source and allowed values."""

from __future__ import annotations

import os

import pytest

from common.config import ConfigError, ServiceConfig, load
from common.keys import Keys


def test_precedence_defaults_file_env_cli(tmp_path) -> None:
    f = tmp_path / "c.toml"
    f.write_text(
        'robot = "tello2"\n[timing]\nmode = "realtime"\ndt = 0.002\n'
        '[zenoh]\nconnect = ["tcp/10.0.0.2:7447"]\n'
    )
    env = {"TELE_TIMING__DT": "0.004", "TELE_SEED": "5", "OTHER": "x"}
    cfg = load(ServiceConfig, f, ["seed=9"], env=env)
    assert cfg.robot == "tello2"
    assert cfg.timing.mode == "realtime"
    assert cfg.timing.dt == 0.004  # env beats file
    assert cfg.seed == 9  # command line beats env
    assert cfg.zenoh.connect == ["tcp/10.0.0.2:7447"]
    assert cfg.timing.stale_s == 0.05  # default kept
    assert load(ServiceConfig, env={}).robot == "tello"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "[timing]\nmodee = 1\n",
            r"unknown config key 'timing.modee'.*file .*allowed keys here: cpu_dma_latency_us",
        ),
        (
            '[timing]\nmode = "fast"\n',
            r"timing.mode \(file .*\): 'fast' is not allowed; "
            r"allowed values: 'lockstep', 'realtime'",
        ),
        ('[timing]\ndt = "x"\n', r"timing.dt \(file .*\): expected a number"),
        ("timing = 3\n", r"timing \(file .*\): expected a table of"),
        ("[zenoh]\nconnect = [1]\n", r"zenoh.connect\[0\].*expected a string"),
        ("seed = true\n", r"seed.*expected an integer"),
        ("not toml ===\n", r"not valid TOML"),
    ],
)
def test_file_errors_name_key_source_allowed(tmp_path, text: str, match: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load(ServiceConfig, f, env={})


def test_env_and_cli_errors() -> None:
    with pytest.raises(ConfigError, match="environment variable TELE_TIMING__BOGUS"):
        load(ServiceConfig, env={"TELE_TIMING__BOGUS": "1"})
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        load(ServiceConfig, overrides=["timing.mode"], env={})
    with pytest.raises(ConfigError, match="unknown config key 'nope'"):
        load(ServiceConfig, overrides=["nope.x=1"], env={})
    with pytest.raises(ConfigError, match="does not exist"):
        load(ServiceConfig, "/nonexistent.toml", env={})


def test_derived_constants() -> None:
    cfg = load(ServiceConfig, env={})
    assert cfg.omega_robot == pytest.approx(4.11, abs=0.01)
    assert cfg.omega_human == pytest.approx(3.06, abs=0.01)


def test_keys_from_one_namespace() -> None:
    k = Keys("tello")
    assert k.human_state == "tele/tello/human/state"
    assert k.haptic == "tele/tello/human/haptic"
    assert k.reference == "tele/tello/reference"
    assert k.robot_state == "tele/tello/robot/state"
    assert k.motor_command == "tele/tello/robot/command"
    assert k.controller_status == "tele/tello/controller/status"
    assert k.events == "tele/tello/events"
    assert k.health("sim") == "tele/tello/health/sim"
    assert k.alive("sim") == "tele/tello/alive/sim"
    assert k.ctl("sim") == "tele/tello/ctl/sim"
    assert Keys("b").robot_state == "tele/b/robot/state"
    for bad in ("", "a/b", "x*", " a"):
        with pytest.raises(ValueError):
            Keys(bad)


def test_cpus_from_the_command_line_and_pinning() -> None:
    from common.process import pin_cpus

    cfg = load(ServiceConfig, overrides=["timing.cpus=[0]"], env={})
    assert cfg.timing.cpus == [0]
    before = os.sched_getaffinity(0)
    try:
        pin_cpus([0], "test")
        assert os.sched_getaffinity(0) == {0}
        pin_cpus([4096], "test")  # no such CPU: a warning, the placement is kept
        assert os.sched_getaffinity(0) == {0}
    finally:
        os.sched_setaffinity(0, before)


def test_cpu_dma_latency_request(tmp_path) -> None:
    import struct

    from common import process as node

    cfg = load(ServiceConfig, overrides=["timing.cpu_dma_latency_us=-1"], env={})
    assert cfg.timing.cpu_dma_latency_us == -1
    assert load(ServiceConfig, env={}).timing.cpu_dma_latency_us == 0  # the real-time default
    assert node.hold_cpu_dma_latency(-1, "test") is False  # leaves the machine alone
    with pytest.raises(ValueError, match=r"timing\.cpu_dma_latency_us"):
        node.hold_cpu_dma_latency(-5, "test")
    assert node.hold_cpu_dma_latency(0, "test", path=str(tmp_path / "no" / "dev")) is False
    dev = tmp_path / "cpu_dma_latency"  # a stand-in for the device: the request is an int32
    dev.write_bytes(b"")
    held = list(node._PM_QOS_FDS)
    try:
        assert node.hold_cpu_dma_latency(20, "test", path=str(dev)) is True
        assert struct.unpack("<i", dev.read_bytes()) == (20,)
    finally:
        for fd in set(node._PM_QOS_FDS) - set(held):
            os.close(fd)
            node._PM_QOS_FDS.remove(fd)
