"""Control that arrives: consecutive `ctl` requests against running services, each from a
fresh session as `telelocomotion ctl` makes one, over a real Zenoh router."""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.config import TimingConfig
from common.keys import Keys
from common.runtime.client import control
from common.runtime.session import open_session
from deploy.run import standing_stack
from deploy.status import ctl_request
from services.controller.config import ControllerConfig
from services.controller.node import ControllerNode
from services.sim.config import SimConfig
from services.sim.node import SimNode

pytestmark = pytest.mark.alone

CALLS = 50  # the study is 200 (bench/bench_ctl.py); CI runs 50
ROOT = Path(__file__).resolve().parents[1]


def _realtime(cfg):
    return dataclasses.replace(cfg, timing=dataclasses.replace(TimingConfig(), mode="realtime"))


def test_consecutive_ctl_calls_from_fresh_sessions_are_all_answered(make_cfg, zenoh_cfg):
    nodes = [SimNode(_realtime(make_cfg(SimConfig))),
             ControllerNode(_realtime(make_cfg(ControllerConfig)))]  # fmt: skip
    keys = Keys("tello")
    latencies, failures = [], []
    try:
        for n in nodes:
            n.start()
        time.sleep(0.3)
        for i in range(CALLS):
            service = ("sim", "controller")[i % 2]
            with open_session(zenoh_cfg) as session:  # a fresh session, as the CLI's
                t0 = time.monotonic()
                reply = control(session, keys, service, "status", timeout=2.0)
                latencies.append(time.monotonic() - t0)
            if not reply.get("ok"):
                failures.append((i, service, reply))
    finally:
        for n in nodes:
            n.stop()
        for n in nodes:
            assert n.join(5.0)
    assert not failures, failures
    p50 = statistics.median(latencies)
    p99 = sorted(latencies)[int(0.99 * (len(latencies) - 1))]
    print(f"{CALLS} ctl calls answered, p50 {1e3 * p50:.1f} ms, p99 {1e3 * p99:.1f} ms",
          file=sys.stderr)  # fmt: skip


STACK_SERVICES = ("hmi_gateway", "reference", "controller", "sim", "recorder")


@pytest.mark.slow
def test_ctl_against_a_standing_stack_is_always_answered(tmp_path) -> None:
    """The stack `telelocomotion up` starts (its processes, a real router, realtime, no
    pilot): 50 `ctl SERVICE status` calls, each from a fresh session as the CLI makes
    one, round the services; every one is answered. Then the CLI itself, once."""
    latencies, failures = [], []
    with standing_stack(tmp_path, sets=["all.timing.rt_priority=0"]) as router:
        for i in range(CALLS):
            service = STACK_SERVICES[i % len(STACK_SERVICES)]
            t0 = time.monotonic()
            reply = ctl_request(router, "tello", service, "status")
            latencies.append(time.monotonic() - t0)
            if not reply.get("ok") or reply["health"]["service"] != service:
                failures.append((i, service, reply))
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        cli = subprocess.run([sys.executable, "-m", "deploy.cli", "ctl", "controller", "info",
                              "--router", router], env=env, capture_output=True, text=True,
                             timeout=60)  # fmt: skip
    assert not failures, failures
    assert cli.returncode == 0 and json.loads(cli.stdout)["ok"], cli.stdout + cli.stderr
    p50 = statistics.median(latencies)
    p99 = sorted(latencies)[int(0.99 * (len(latencies) - 1))]
    print(f"{CALLS} ctl calls answered by the stack, p50 {1e3 * p50:.1f} ms, "
          f"p99 {1e3 * p99:.1f} ms", file=sys.stderr)  # fmt: skip


def test_ctl_to_a_service_that_is_not_there_names_it_in_one_line(router_endpoint) -> None:
    t0 = time.monotonic()
    reply = ctl_request(router_endpoint, "tello", "sim", "status", timeout=0.5)
    assert time.monotonic() - t0 < 2.0
    assert not reply["ok"] and "no route to tele/tello/ctl/sim" in reply["error"]
    assert "is sim running?" in reply["error"] and "\n" not in reply["error"]
