"""Realtime, the product's mode: the whole stack paced by the wall clock, as a lab runs it.

Each test runs real processes over real Zenoh and UDP on this machine, as
`telelocomotion run --mode realtime` does (or, for the start-order tests, each service
started by hand in a given order, as deploy/hosts/README.md does on two machines), and
judges the run by its metrics.json (deploy/metrics.py), the figures a lab would read.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.config import ServiceConfig, ZenohConfig
from common.recording import load_by_kind
from common.runtime.client import alive_services, control
from common.runtime.node import Node
from deploy.compose import load_compose
from deploy.placement import members_of, place
from deploy.plan import DEFAULT_PLACEMENT
from deploy.report import write_report
from deploy.settings import apply as apply_settings
from deploy.stack import Stack, free_port, wait_tcp
from tests.conftest import xfail_if_host_starved

# Realtime on a shared 2-core VM: one rerun of a failed run (both are in the log); the
# figures a lab reads come from `make bench` and docs/results.md, not from these asserts.
# With every service in its own process these were host-bound (both CPUs ~90 % busy, the
# sim missing 1-5 % of its periods); the default placement ("sides", docs/architecture.md)
# leaves the margin, so they are a CI gate again.
pytestmark = [
    pytest.mark.alone,
    pytest.mark.slow,
    pytest.mark.timeout(600),
    pytest.mark.flaky(reruns=1),
]
ROOT = Path(__file__).resolve().parents[1]


def run_cli(out: Path, scenario: str, *extra: str) -> dict:
    """`telelocomotion run --mode realtime` as a user types it; its metrics.json."""
    cmd = [sys.executable, "-m", "deploy.cli", "run", "--mode", "realtime", "--quiet",
           "--scenario", scenario, "--out", str(out), *extra]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=500)
    assert (out / "metrics.json").exists(), proc.stdout + proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    m["_exit"] = proc.returncode
    m["_output"] = proc.stdout + proc.stderr
    xfail_if_host_starved(bool(m.get("fell")), m.get("sim_ticks_missed_share"))
    return m


def test_realtime_velocity_tracking(tmp_path) -> None:
    m = run_cli(tmp_path / "vt", "velocity-tracking")
    assert m["_exit"] == 0 and not m["fell"], m["_output"]
    # the robot reaches the target's 6.0 m and stops on it (the final stop overshoots
    # by at most 0.10 m: docs/results.md); the pilot aims at the target, so where the
    # robot comes to rest is 6.0 m give or take the pilot's own error
    assert m["max_forward_m"] >= 6.0
    assert m["stop_overshoot_m"] <= 0.10
    assert abs(m["distance_x_m"] - 6.0) <= 0.10
    assert len(m["segments"]) == 5
    for seg in m["segments"]:  # every segment, the final stop too
        assert abs(seg["mean_mps"] - seg["target_mps"]) <= 0.05, seg
    assert m["qp_solved_share"] > 0.999
    # robot and pilot events on one clock: the touchdowns pair up within a step
    assert m["touchdown_sync_ms"]["n"] > 80 and m["touchdown_sync_ms"]["p50"] < 60.0
    assert m["dcm_error_rms"]["sagittal"] < 0.05
    assert m["sim_ticks_missed_share"] is not None
    # the human side's paced loops report what they missed (0.5-0.6 % on this machine)
    assert set(m["human_side_missed_share"]) == {"reference", "pilot"}
    assert all(0.0 <= v < 1.0 for v in m["human_side_missed_share"].values())


def test_realtime_backward(tmp_path) -> None:
    m = run_cli(tmp_path / "bw", "backward")
    assert m["_exit"] == 0 and not m["fell"], m["_output"]
    assert m["max_backward_m"] >= 2.0
    assert abs(m["final_x_m"]) <= 0.3


@pytest.mark.parametrize("scenario", ["stop", "step-in-place"])
def test_realtime_no_fall(tmp_path, scenario) -> None:
    m = run_cli(tmp_path / scenario, scenario)
    assert m["_exit"] == 0 and not m["fell"], m["_output"]
    assert m["sim_time_s"] > 10.0


# -- starts in any order, as on two machines --------------------------------------------------
# as placed by the default placement (deploy/placement.py "sides"): the reference shares the
# gateway's process, so it comes up with the HMI
ROBOT_SIDE = ("recorder", "sim", "controller")
HUMAN_SIDE = ("reference", "hmi_gateway", "pilot")


def run_in_order(
    out: Path, first: tuple[str, ...], then: tuple[str, ...], gap_s: float, scenario: str,
    engage_after_s: float, run_s: float, sets: tuple[str, ...] = (),
) -> tuple[dict, list[dict]]:  # fmt: skip
    """Start the router, then the processes of the services of ``first`` (as the default
    placement groups them), ``gap_s`` later those of ``then`` (no start gate: each runs
    the moment it is up), engage ``engage_after_s`` after the last one, let it run
    ``run_s``, stop; returns the run's metrics and its events."""
    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    env = {
        "TL_ROUTER": router,
        "TL_ROUTER_LISTEN": router,
        "TL_HMI_PORT": str(free_port(2)),
        "TL_OUT": str(out),
        "TL_SCENARIO": scenario,
        "TL_MODE": "realtime",
        "TL_WAIT_FOR_START": "false",
    }
    overrides: dict[str, list[str]] = {}
    for item in sets:
        svc, kv = item.split(".", 1)
        overrides.setdefault(svc, []).append(kv)
    specs = apply_settings(load_compose(env, profiles={"pilot"}), overrides)
    processes = place(specs, DEFAULT_PLACEMENT)
    process_of = {name: p for p in processes for name in members_of(p)}
    stack = Stack(env, out / "logs")
    node = None
    try:
        stack.start(next(p for p in processes if p.name == "router"))
        assert wait_tcp("127.0.0.1", port, 15.0)
        for group in (first, then):
            for name in group:
                if process_of[name].name not in stack.procs:
                    stack.start(process_of[name])
            time.sleep(gap_s if group is first else 0.0)
        node = Node("operator", ServiceConfig(zenoh=ZenohConfig(connect=[router])))
        end = time.monotonic() + 60.0  # every service up (the pilot's scenario then runs)
        while not set(first + then) <= alive_services(node.session, node.keys, 0.5):
            assert time.monotonic() < end, "not every service came up"
            assert not stack.dead(), {n: stack.log_tail(n) for n in stack.dead()}
        time.sleep(engage_after_s)
        reply = {}
        for _ in range(10):  # the operator retries until the reference answers
            reply = control(node.session, node.keys, "reference", "engage", timeout=2.0)
            if reply.get("ok"):
                break
        assert reply.get("ok"), reply
        end = time.monotonic() + run_s
        while time.monotonic() < end:
            assert not stack.dead(), {n: stack.log_tail(n) for n in stack.dead()}
            time.sleep(0.2)
    finally:
        if node is not None:
            node.close()
        codes = stack.stop()
    assert all(c == 0 for c in codes.values()), codes
    m = write_report(out, scenario=scenario, mode="realtime")
    return m, load_by_kind(out / "session.mcap").get("Event", [])


# stand still, then walk (a pilot told to stand until the operator has engaged)
STAND_THEN_WALK = """
name = "stand-10-then-walk"
duration_s = 22.0
[gait]
t_ssp = 0.30
t_dsp = 0.08
[[segments]]
speed = 0.0
duration_s = 10.0
stand = true
[[segments]]
speed = 0.2
duration_s = 10.0
[[segments]]
speed = 0.0
duration_s = 2.0
stand = true
"""


def _walks_only_after_engagement(m: dict, events: list[dict]) -> None:
    xfail_if_host_starved(bool(m["fell"]), m.get("sim_ticks_missed_share"))
    assert not m["fell"]
    assert m["max_forward_m"] > 1.0  # it walked, once engaged
    coupled = [
        e for e in events if e["kind"] == "engage" and e["payload"].get("state") == "engaged"
    ]
    assert coupled, "never coupled"
    steps = [e for e in events if e["kind"] == "step_start" and e["source"] == "controller"]
    assert steps and min(e["tick"] for e in steps) > coupled[0]["tick"]  # no step before


@pytest.mark.parametrize(
    ("name", "first", "then", "gap_s"),
    [
        # the pilot stands on the HMI before the robot side is up; the robot comes up
        # standing, the operator engages, the pilot walks
        ("pilot-first", HUMAN_SIDE, ROBOT_SIDE, 2.0),
        # the robot side runs (and stands: no pilot data, no steps) before the HMI
        ("robot-first", ROBOT_SIDE, HUMAN_SIDE, 3.0),
    ],
)
def test_realtime_start_order(tmp_path, name, first, then, gap_s) -> None:
    scenario = tmp_path / "stand-10-then-walk.toml"
    scenario.write_text(STAND_THEN_WALK)
    m, events = run_in_order(
        tmp_path / name, first, then, gap_s=gap_s, scenario=str(scenario),
        engage_after_s=1.0, run_s=20.0,
    )  # fmt: skip
    _walks_only_after_engagement(m, events)


def test_realtime_engaged_mid_stride(tmp_path) -> None:
    """Engaged while the pilot steps: coupled only once it stands, then it walks."""
    m, events = run_in_order(
        tmp_path / "mid-stride", ROBOT_SIDE, HUMAN_SIDE, gap_s=1.0, scenario="pause",
        engage_after_s=1.6, run_s=16.0,
    )  # fmt: skip
    _walks_only_after_engagement(m, events)
    coupled = next(
        e for e in events if e["kind"] == "engage" and e["payload"].get("state") == "engaged"
    )
    asked = next(
        e for e in events if e["kind"] == "engage" and e["payload"].get("state") == "engaging"
    )
    assert coupled["tick"] - asked["tick"] > 300  # it waited for the pilot to stand
