"""Control that arrives: 200 consecutive `telelocomotion ctl SERVICE status` calls against a
standing stack (what `up` starts: its processes, a real router, realtime, no pilot), each
from a fresh session as the CLI makes one, round the services. The row is the latency
of a call (session open, route, reply); its note says how many were answered."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from bench import Row, row
from deploy.run import standing_stack
from deploy.status import ctl_request

CALLS = 200
SERVICES = ("hmi_gateway", "reference", "controller", "sim", "recorder")


def run() -> list[Row]:
    latencies: list[float] = []
    answered = 0
    # rt_priority 0: the bench shares the machine; SCHED_FIFO would measure the others
    sets = ["all.timing.rt_priority=0"]
    with tempfile.TemporaryDirectory() as tmp, standing_stack(Path(tmp), sets=sets) as router:
        for i in range(CALLS):
            service = SERVICES[i % len(SERVICES)]
            t0 = time.monotonic()
            reply = ctl_request(router, "tello", service, "status")
            latencies.append((time.monotonic() - t0) * 1e3)
            answered += bool(reply.get("ok"))
    name = "ctl status, fresh session -> reply (standing stack)"
    note = f"answered {answered}/{CALLS}"
    return [row(name, latencies, unit="ms", target="100 % answered", note=note)]
