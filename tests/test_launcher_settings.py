"""Per-service settings of `telelocomotion run | up`, the run record, the router subcommand,
`--print-config`, and the launcher's wait for liveliness (deploy/settings.py, deploy/plan.py,
deploy/launcher.py, deploy/stack.py).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from common.config import load, to_dict
from common.toml_writer import dumps_toml
from deploy import settings as st
from deploy.cli import main as cli_main
from deploy.plan import Plan, compose_env, plan_stack
from deploy.run_folder import write_run_record
from deploy.settings import SettingsError
from deploy.stack import Stack, StartError, wait_for_liveliness, wait_tcp

pytestmark = pytest.mark.alone

ROOT = Path(__file__).resolve().parents[1]
ENV = {"TL_OUT": "runs/test", "TL_WAIT_FOR_START": "true", "TL_HMI_PORT": "50000"}


def _args(plan: Plan, name: str) -> tuple[str, ...]:
    return next(s.argv for s in plan.specs if s.name == name)


# ----------------------------------------------------------------------------------------
# parsing
# ----------------------------------------------------------------------------------------
def test_parse_set_splits_service_and_keeps_the_value_as_written() -> None:
    assert st.parse_set("hmi_gateway.codec.name=tello-hmi") == (
        "hmi_gateway",
        "codec.name=tello-hmi",
    )
    assert st.parse_set("reference.human.lip_height=1.0") == ("reference", "human.lip_height=1.0")
    assert st.parse_set('pilot.pilot.scenario="a=b"') == ("pilot", 'pilot.scenario="a=b"')
    assert st.parse_set("all.timing.rt_priority=0") == ("all", "timing.rt_priority=0")


@pytest.mark.parametrize(
    ("item", "words"),
    [
        ("gateway.codec.name=x", ["unknown service 'gateway'", "allowed: all, controller"]),
        ("hmi_gateway=1", ["no key after 'hmi_gateway'"]),
        ("hmi_gateway.codec.name", ["expected SERVICE.KEY=VALUE"]),
        ("all.codec.name=tello-hmi", ["'codec' is not a table every service has", "timing"]),
        ("sim.timing.mode=realtime", ["timing.mode is set by the launcher", "--mode"]),
        ("all.zenoh.connect=[]", ["zenoh.connect is set by the launcher"]),
    ],
)
def test_parse_set_refuses_in_one_line(item: str, words: list[str]) -> None:
    with pytest.raises(SettingsError) as err:
        st.parse_set(item)
    msg = str(err.value)
    assert "\n" not in msg and item in msg
    for w in words:
        assert w in msg


def test_settings_file_is_one_table_per_service_and_sets_come_after_it(tmp_path) -> None:
    f = tmp_path / "s.toml"
    f.write_text(
        '[hmi_gateway.codec]\nname = "tello-hmi"\nchecksum = "legacy"\n'
        "[pilot.body]\nlateral_gain = 0.9\n"
        "[all.timing]\nrt_priority = 0\ncpus = [0, 1]\n"
    )
    got = st.collect(["pilot.body.lateral_gain=1.1"], f)
    assert got == [
        ("hmi_gateway", 'codec.name="tello-hmi"'),
        ("hmi_gateway", 'codec.checksum="legacy"'),
        ("pilot", "body.lateral_gain=0.9"),
        ("all", "timing.rt_priority=0"),
        ("all", "timing.cpus=[0, 1]"),
        ("pilot", "body.lateral_gain=1.1"),
    ]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("codec = 1\n", ["top-level key 'codec' must be a service table"]),
        ("[gateway.codec]\nname = 'x'\n", ["unknown service 'gateway'"]),
        ("[hmi_gateway\n", ["not valid TOML"]),
    ],
)
def test_settings_file_errors(tmp_path, text: str, words: list[str]) -> None:
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(SettingsError) as err:
        st.collect([], f)
    for w in words:
        assert w in str(err.value)
    with pytest.raises(SettingsError, match="no such file"):
        st.collect([], tmp_path / "missing.toml")


def test_all_expands_to_every_service_and_a_service_outside_the_stack_fails() -> None:
    names = ["router", "recorder", "sim", "hmi_gateway"]
    got = st.per_service([("all", "seed=3"), ("sim", "sim.max_ticks=5")], names)
    assert got == {"recorder": ["seed=3"], "sim": ["seed=3", "sim.max_ticks=5"],
                   "hmi_gateway": ["seed=3"]}  # fmt: skip
    with pytest.raises(SettingsError, match=r"pilot is not in this stack \(add --pilot\)"):
        st.per_service([("pilot", "body.lateral_gain=1")], names)


# ----------------------------------------------------------------------------------------
# compose + validation with the one loader
# ----------------------------------------------------------------------------------------
def test_a_setting_reaches_only_its_service_as_its_own_set_argument() -> None:
    base = plan_stack(ENV, {"pilot"})
    plan = plan_stack(
        ENV,
        {"pilot"},
        [
            "hmi_gateway.codec.name=tello-hmi",
            "pilot.codec.name=tello-hmi",
            "reference.human.lip_height=1.0",
            "pilot.body.lateral_gain=0.9",
        ],
    )
    assert _args(plan, "hmi_gateway")[-2:] == ("--set", "codec.name=tello-hmi")
    assert _args(plan, "reference")[-2:] == ("--set", "human.lip_height=1.0")
    assert _args(plan, "pilot")[-4:] == (
        "--set", "codec.name=tello-hmi", "--set", "body.lateral_gain=0.9",
    )  # fmt: skip
    for name in ("router", "recorder", "sim", "controller"):
        assert _args(plan, name) == _args(base, name)
    assert plan.configs["hmi_gateway"].codec.name == "tello-hmi"
    assert plan.configs["pilot"].codec.name == "tello-hmi"
    assert plan.configs["reference"].human.lip_height == 1.0
    assert plan.configs["controller"].human.lip_height == 1.05  # untouched
    assert plan.configs["pilot"].body.lateral_gain == 0.9
    assert plan.settings[0] == ("hmi_gateway", "codec.name=tello-hmi")


def test_all_reaches_every_service_and_wins_over_compose() -> None:
    plan = plan_stack(ENV, {"pilot"}, ["all.timing.rt_priority=0", "all.record.every=5"])
    assert set(plan.configs) == set(st.SERVICE_CONFIGS)
    for cfg in plan.configs.values():
        assert cfg.timing.rt_priority == 0 and cfg.record.every == 5
    assert "timing.rt_priority=0" not in _args(plan, "router")


@pytest.mark.parametrize(
    ("sets", "words"),
    [
        (["hmi_gateway.codec.nam=x"], ["hmi_gateway:", "unknown config key 'codec.nam'",
                                       "allowed keys here: checksum, name"]),
        (["hmi_gateway.codec.name=tello"], ["'tello' is not allowed", "'tele-v1', 'tello-hmi'"]),
        (["pilot.body.lateral_gain=abc"], ["pilot:", "body.lateral_gain", "expected a number"]),
        (["reference.bogus.key=1"], ["unknown config key 'bogus'"]),
        (["hmi_gateway.haptic.ramp_s=0"], ["haptic.ramp_s"]),  # the config's own check
        (["hmi_gateway.codec.name=tello-hmi"], ["pilot would speak codec tele-v1",
                                                "expects tello-hmi"]),
        (["sim.robot=other"], ["disagree on the robot namespace"]),
        (["pilot.udp.gateway_port=1"], ["send to UDP port 1", "gateway binds 50000"]),
        (["hmi_gateway.udp.allow=['10.0.0.9']"], ["accepts packets from ['10.0.0.9'] only",
                                                  "sends from 127.0.0.1"]),
    ],
)  # fmt: skip
def test_a_bad_setting_fails_in_one_line_naming_key_and_allowed(
    sets: list[str], words: list[str]
) -> None:
    with pytest.raises(SettingsError) as err:
        plan_stack(ENV, {"pilot"}, sets)
    msg = str(err.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_the_cli_fails_before_starting_anything(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    code = cli_main(["run", "--scenario", "stand", "--out", str(out),
                     "--set", "hmi_gateway.codec.nam=tello-hmi"])  # fmt: skip
    err = capsys.readouterr()
    assert code == 2
    assert err.out == ""  # not even the header
    lines = err.err.strip().splitlines()
    assert len(lines) == 1 and "codec.nam" in lines[0] and "checksum, name" in lines[0]
    assert not out.exists()
    f = tmp_path / "bad.toml"
    f.write_text("[hmi_gateway.udp]\nbind_prot = 1\n")
    assert cli_main(["up", "--out", str(out), "--config", str(f)]) == 2
    assert "unknown config key 'udp.bind_prot'" in capsys.readouterr().err
    assert not out.exists()


def test_hmi_link_from_compose_variables() -> None:
    default = plan_stack(ENV, {"pilot"})
    for name in ("hmi_gateway", "pilot"):
        assert default.configs[name].codec.name == "tele-v1"
        assert default.configs[name].codec.checksum == "clean"
    env = {**ENV, "TL_CODEC": "tello-hmi", "TL_CHECKSUM": "legacy", "TL_CRIO_ADDR": "10.0.0.7",
           "TL_HMI_PORT": "54010"}  # fmt: skip
    plan = plan_stack(env, {"pilot"})
    g, p = plan.configs["hmi_gateway"], plan.configs["pilot"]
    assert (g.codec.name, g.codec.checksum) == ("tello-hmi", "legacy")
    assert (p.codec.name, p.codec.checksum) == ("tello-hmi", "legacy")
    assert g.udp.allow == ["10.0.0.7"] and p.udp.bind_host == "10.0.0.7"
    assert g.udp.bind_port == 54010 and p.udp.gateway_port == 54010
    # ... and --set wins over compose.
    plan = plan_stack(env, {"pilot"}, ["hmi_gateway.udp.allow=['10.0.0.7', '10.0.0.8:5000']"])
    assert plan.configs["hmi_gateway"].udp.allow == ["10.0.0.7", "10.0.0.8:5000"]
    plan = plan_stack(env, {"pilot"}, ["hmi_gateway.udp.allow=['10.0.0.7:5000']",
                                       "pilot.udp.bind_port=5000"])  # fmt: skip
    assert plan.configs["pilot"].udp.bind_port == 5000


def test_launcher_interpolates_the_callers_tl_variables_under_its_own() -> None:
    env = compose_env({"TL_MODE": "lockstep"}, {"TL_CODEC": "tello-hmi", "TL_MODE": "x", "A": "1"})
    assert env == {"TL_CODEC": "tello-hmi", "TL_MODE": "lockstep"}


def test_resolve_uses_the_environment_the_service_gets() -> None:
    spec = next(s for s in plan_stack(ENV, set()).specs if s.name == "sim")
    cfg = st.resolve(spec, {"TELE_SEED": "7", "TL_SEED": "9"})
    assert cfg.seed == 7


# ----------------------------------------------------------------------------------------
# TOML out: --print-config and the run record
# ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("service", sorted(st.SERVICE_CONFIGS))
def test_dumped_config_loads_back_equal(tmp_path, service: str) -> None:
    cls = st.config_class(service)
    cfg = load(cls, overrides=["seed=5", "timing.cpus=[1]", 'robot="a\\"b"'], env={})
    f = tmp_path / "c.toml"
    f.write_text(dumps_toml(to_dict(cfg), header="hi\nthere"))
    assert load(cls, file=f, env={}) == cfg


def test_print_config_prints_the_resolved_config_and_exits_0(tmp_path) -> None:
    f = tmp_path / "g.toml"
    f.write_text("[udp]\nbind_port = 54099\n")
    proc = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "service", "hmi_gateway", "--print-config",
         "--config", str(f), "--set", "codec.name=tello-hmi"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = tomllib.loads(proc.stdout)
    assert doc["codec"]["name"] == "tello-hmi" and doc["udp"]["bind_port"] == 54099
    assert doc["haptic"]["max_force"] == [120.0, 80.0]


def test_run_record_has_every_config_commit_seeds_command_and_mode(tmp_path) -> None:
    plan = plan_stack(ENV, {"pilot"}, ["all.seed=4", "pilot.body.lateral_gain=0.9"])
    write_run_record(tmp_path, plan, "lockstep", ["telelocomotion", "run"], scenario="stand")
    for name in st.SERVICE_CONFIGS:
        text = (tmp_path / "config" / f"{name}.toml").read_text()
        assert load(st.config_class(name), file=tmp_path / "config" / f"{name}.toml",
                    env={}) == plan.configs[name], text  # fmt: skip
    assert "lateral_gain = 0.9" in (tmp_path / "config" / "pilot.toml").read_text()
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["mode"] == "lockstep" and run["scenario"] == "stand"
    assert run["command"] == ["telelocomotion", "run"]
    assert run["seeds"] == {name: 4 for name in st.SERVICE_CONFIGS}
    assert run["settings"] == ["all.seed=4", "pilot.body.lateral_gain=0.9"]
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    if head.returncode == 0:
        assert run["git_commit"] == head.stdout.strip()


# ----------------------------------------------------------------------------------------
# the wait for liveliness (run and up)
# ----------------------------------------------------------------------------------------
class _Watch:
    def __init__(self, schedule: list[set[str]]) -> None:
        self.schedule = schedule
        self.alive: set[str] = set()

    def update(self) -> set[str]:
        if self.schedule:
            self.alive = self.schedule.pop(0)
        return self.alive


def _proc_stack(tmp_path, **progs: str) -> Stack:
    from deploy.compose import ServiceSpec

    stack = Stack({}, tmp_path / "logs")
    for name, code in progs.items():
        stack.start(ServiceSpec(name, (sys.executable, "-c", code)))
    return stack


def test_wait_returns_once_every_token_is_there(tmp_path) -> None:
    stack = _proc_stack(tmp_path, a="import time; time.sleep(30)", b="import time; time.sleep(30)")
    try:
        watch = _Watch([set(), {"a"}, {"a", "b"}])
        wait_for_liveliness(stack, watch, {"a", "b"}, timeout=10.0, poll_s=0.01)
        assert watch.schedule == []
    finally:
        stack.stop(grace=2.0)


def test_wait_fails_with_the_dead_services_log_tail(tmp_path) -> None:
    stack = _proc_stack(
        tmp_path,
        a="import time; time.sleep(30)",
        b="print('b: cannot start: OSError: no such address', flush=True); raise SystemExit(1)",
    )
    try:
        with pytest.raises(StartError) as err:
            wait_for_liveliness(stack, _Watch([{"a"}]), {"a", "b"}, timeout=20.0)
    finally:
        stack.stop(grace=2.0)
    msg = str(err.value)
    assert msg.startswith("b exited (code 1) while starting")
    assert "b: cannot start: OSError: no such address" in msg


def test_wait_times_out_naming_the_missing(tmp_path) -> None:
    stack = _proc_stack(tmp_path, a="import time; time.sleep(30)")
    try:
        with pytest.raises(StartError, match=r"no liveliness from \['b'\] within 0 s"):
            wait_for_liveliness(stack, _Watch([{"a"}]), {"a", "b"}, timeout=0.3)
    finally:
        stack.stop(grace=2.0)


# ----------------------------------------------------------------------------------------
# router
# ----------------------------------------------------------------------------------------
def test_router_subcommand_listens_and_stops_on_sigterm_with_exit_0() -> None:
    from tests.conftest import free_port

    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        assert wait_tcp("127.0.0.1", port, 30.0), "the router did not listen"
        assert proc.poll() is None
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
    out = proc.stdout.read()
    assert code == 0, out
    assert f"listening on tcp/127.0.0.1:{port}" in out


# ----------------------------------------------------------------------------------------
# end to end (slow): a whole run with settings; `up` that fails loudly
# ----------------------------------------------------------------------------------------
def _cmdlines_with(text: str) -> list[int]:
    out = []
    for p in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if text.encode() in p.read_bytes():
                out.append(int(p.parent.name))
        except OSError:
            continue
    return out


@pytest.mark.slow
def test_run_stand_with_the_tello_hmi_codec_set_per_service(tmp_path) -> None:
    from common.recording import read_records

    out = tmp_path / "stand"
    cmd = [sys.executable, "-m", "deploy.cli", "run", "--scenario", "stand", "--out", str(out),
           "--quiet", "--set", "hmi_gateway.codec.name=tello-hmi",
           "--set", "pilot.codec.name=tello-hmi"]  # fmt: skip
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stdout + proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["end_reason"] == "done" and not metrics["fell"]
    assert metrics["packets_rejected"]["total"] == 0, metrics["packets_rejected"]
    log = (out / "logs" / "hmi_side.log").read_text()  # the gateway's process (placement)
    assert "codec tello-hmi" in log, log
    health = [r.data for r in read_records(out / "session.mcap") if r.kind == "Health"]
    gateway = [h for h in health if h["service"] == "hmi_gateway"][-1]["counters"]
    assert gateway["packets_accepted"] > 5000 and not gateway.get("packets_rejected"), gateway
    # The run record: what every service ran with.
    g = tomllib.loads((out / "config" / "hmi_gateway.toml").read_text())
    p = tomllib.loads((out / "config" / "pilot.toml").read_text())
    assert g["codec"]["name"] == p["codec"]["name"] == "tello-hmi"
    assert tomllib.loads((out / "config" / "sim.toml").read_text()).get("codec") is None
    run = json.loads((out / "run.json").read_text())
    assert run["mode"] == "lockstep" and run["scenario"] == "stand"
    assert run["command"][1:] == cmd[3:]
    assert set(run["seeds"]) == set(st.SERVICE_CONFIGS)
    print(f"tello-hmi stand run: {wall:.1f} s wall")


@pytest.mark.slow
def test_up_fails_loudly_when_a_service_dies_while_starting(tmp_path) -> None:
    """A gateway told to bind an address this machine does not have (TEST-NET-1, a
    valid string, so it passes validation) exits at start: `up` must say so, show its
    log, stop everything it started and leave no stack behind."""
    from deploy.launcher import STACK_FILE
    from tests.conftest import free_port

    if STACK_FILE.exists():
        pytest.skip(f"a stack is up in this checkout ({STACK_FILE})")
    port = free_port()
    out = tmp_path / "up"
    proc = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "up", "--router", f"tcp/127.0.0.1:{port}",
         "--out", str(out), "--start-timeout", "60",
         "--set", "hmi_gateway.udp.bind_host=192.0.2.1", "--set", "all.timing.rt_priority=0"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 1, proc.stdout + proc.stderr
    # the gateway's process under the default placement: the HMI side, named with its members
    assert "hmi_side (hmi_gateway, reference) exited (code 1) while starting" in proc.stderr, (
        proc.stderr
    )
    assert "cannot start" in proc.stderr  # the tail of the gateway's own log
    assert "stopped what had started" in proc.stderr
    assert "are alive" not in proc.stdout
    assert not STACK_FILE.exists()
    assert not wait_tcp("127.0.0.1", port, 0.5), "the router is still up"
    assert _cmdlines_with(str(out)) == [], "a service of the failed stack is still running"
    assert (out / "config" / "hmi_gateway.toml").exists() and (out / "run.json").exists()
