"""The two ends of the hop benchmark, each a Node in its own process (``Node.main``).

``python -m bench.echo`` republishes every ping on the pong key. ``python -m bench.echo
--ping N`` sends N RobotStates, one at a time, waits for each to come back, and prints the
round-trip times (JSON list, microseconds) on stdout. Both go through ``Node.main``, so
they place themselves (``timing.cpus``) and start like the services do.
"""

from __future__ import annotations

import json
import sys
import time

from common.config import ServiceConfig
from common.messages import RobotState
from common.runtime.client import LivelinessWatch
from common.runtime.node import Node

PAUSE_S = 2e-4  # between pings: each ping meets sleeping peers, as a 1 kHz tick does


class Echo(Node):
    SERVICE = "bench_echo"

    def __init__(self, cfg: ServiceConfig, session=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session)
        self.inp = self.latest_input(f"{self.keys.ns}/bench/ping", RobotState)
        self.out = self.publisher(f"{self.keys.ns}/bench/pong")

    def loop(self) -> None:
        self.set_state("active")
        while not self.stopping.is_set():
            msg = self.inp.wait(1.0)
            if msg is not None:
                self.out.put(msg)


class Ping(Node):
    SERVICE = "bench_ping"
    COUNT = 3000

    def __init__(self, cfg: ServiceConfig, session=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session)
        self.pub = self.publisher(f"{self.keys.ns}/bench/ping")
        self.back = self.latest_input(f"{self.keys.ns}/bench/pong", RobotState)

    def loop(self) -> None:
        watch = LivelinessWatch(self.session, self.keys)
        end = time.monotonic() + 15
        while "bench_echo" not in watch.update() and time.monotonic() < end:
            time.sleep(0.02)
        watch.undeclare()
        while self.back.poll() is None and time.monotonic() < end:  # until it answers
            self.pub.put(RobotState(tick=-1))
            time.sleep(0.05)
        time.sleep(0.2)
        self.back.poll()
        rtts = []
        clock = time.perf_counter_ns
        for k in range(self.COUNT):
            msg = RobotState(tick=k)
            t0 = clock()
            self.pub.put(msg)
            got = self.back.wait(1.0)
            dt = (clock() - t0) / 1e3
            if got is not None and got.tick == k:
                rtts.append(dt)
            time.sleep(PAUSE_S)
        print(json.dumps(rtts), flush=True)


if __name__ == "__main__":
    if "--ping" in sys.argv:
        i = sys.argv.index("--ping")
        Ping.COUNT = int(sys.argv[i + 1])
        del sys.argv[i : i + 2]
        sys.exit(Ping.main(ServiceConfig))
    sys.exit(Echo.main(ServiceConfig))
