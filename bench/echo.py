"""Echo process for the hop benchmark: republishes every ping payload on the pong key."""

from __future__ import annotations

import sys

from common.config import ServiceConfig
from common.messages import RobotState
from common.node import Node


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


if __name__ == "__main__":
    sys.exit(Echo.main(ServiceConfig))
