"""Control that arrives: consecutive `ctl` requests against running services, each from a
fresh session as `telelocomotion ctl` makes one, over a real Zenoh router."""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time

from common.config import TimingConfig
from common.keys import Keys
from common.node import control, open_session
from services.controller.config import ControllerConfig
from services.controller.node import ControllerNode
from services.sim.config import SimConfig
from services.sim.node import SimNode

CALLS = 50  # the study is 200 (`make bench` territory); CI runs 50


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
