"""The gateway and the pilot as processes (python -m services.<name>), stopped by SIGTERM."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.keys import Keys
from common.messages import HumanState
from common.runtime.client import Subscription
from common.runtime.session import open_session
from tests.conftest import free_port

pytestmark = pytest.mark.alone

ROOT = Path(__file__).parent.parent


@pytest.mark.slow
def test_gateway_and_pilot_processes_talk_udp_and_stop_cleanly(zenoh_cfg, router_endpoint) -> None:
    port = free_port(kind=2)  # SOCK_DGRAM
    common = ["--mode", "realtime", "--connect", router_endpoint, "--listen", "tcp/127.0.0.1:0"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env = {k: v for k, v in env.items() if not k.startswith("TELE_")}
    session = open_session(zenoh_cfg)
    humans = Subscription(session, Keys().human_state, HumanState, capacity=16384)
    gw = subprocess.Popen(
        [sys.executable, "-m", "services.hmi_gateway", *common,
         "--set", 'udp.bind_host="127.0.0.1"', "--set", f"udp.bind_port={port}"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    time.sleep(1.0)
    pilot = subprocess.Popen(
        [sys.executable, "-m", "services.pilot", *common,
         "--set", f"udp.gateway_port={port}", "--set", "pilot.robot_feedback=false",
         "--set", 'pilot.scenario="step-in-place"'],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        got: list[HumanState] = []
        end = time.monotonic() + 30.0  # start-up takes seconds on a loaded 2-core machine
        while len(got) <= 500 and time.monotonic() < end:
            time.sleep(0.2)
            got += humans.drain()
            assert pilot.poll() is None and gw.poll() is None
        assert len(got) > 500, "HumanState from the gateway process"
        assert all(b.tick > a.tick for a, b in itertools.pairwise(got))
    finally:
        for p in (pilot, gw):
            p.send_signal(signal.SIGTERM)
        outs = [p.communicate(timeout=10)[0].decode() for p in (pilot, gw)]
        session.close()
    assert pilot.returncode == 0, outs[0]
    assert gw.returncode == 0, outs[1]
