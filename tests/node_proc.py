"""A minimal node run as a subprocess by the node tests: echoes Events as Health-visible counts."""

from __future__ import annotations

import ctypes
import sys
import threading

from common.config import ServiceConfig
from common.messages import Event
from common.runtime.node import Node


class EchoNode(Node):
    SERVICE = "echo"

    def __init__(self, cfg: ServiceConfig, session=None) -> None:
        super().__init__(self.SERVICE, cfg, session=session)
        self.events_in = self.fifo_input(self.keys.events, Event)
        self.wedged = False
        self.gil_held_at_stop = False

    def loop(self) -> None:
        self.set_state("active")
        while not self.stopping.is_set():
            if self.wedged:  # stands for a call that never returns (a put nobody drains)
                threading.Event().wait()
            for ev in self.events_in.drain():
                if ev.kind == "info" and ev.payload.get("ping"):
                    self.event("info", pong=ev.payload["ping"])
            self.process_control()
            self.stopping.wait(0.005)

    def on_stop(self) -> None:
        if self.gil_held_at_stop:
            # Stands for a native call that blocks without releasing the GIL: PyDLL keeps it
            # held through libc's sleep, so no Python thread (the main one's join) can run.
            ctypes.PyDLL(None).sleep(60)

    def handle_control(self, op: str, args: dict) -> dict:
        if op == "add":
            assert isinstance(args.get("a"), int), "add needs integer a and b"
            return {"sum": args["a"] + args["b"]}
        if op == "wedge":
            self.wedged = True
            return {}
        if op == "hold_gil_at_stop":
            self.gil_held_at_stop = True
            return {}
        return super().handle_control(op, args)


if __name__ == "__main__":
    sys.exit(EchoNode.main(ServiceConfig))
