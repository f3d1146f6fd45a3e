"""The live view: the recorder's Foxglove channels, served on a Foxglove WebSocket while a
stack runs (`telelocomotion run --view`, or `python -m deploy.live_view --connect R`).

Its own process, off the 1 kHz path: it subscribes to the recording copies
(tele/{robot}/rec/**, what the recorder takes) through a ring that drops the oldest sample
when this process falls behind, so it can never hold a publisher back, even in lockstep. The
messages go through the same FoxgloveView as the recording (/tf, /scene, /robot_model,
/plot/**) and out through foxglove-sdk's WebSocket server; Foxglove connects to
ws://HOST:PORT. /robot_model is sent again every second for clients that join late.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Sequence

import foxglove
import zenoh

from common.config import ServiceConfig, ZenohConfig
from common.foxglove_view import FoxgloveView
from common.keys import Keys
from common.messages import DecodeError, decode_any
from common.robot import load_robot
from common.runtime.session import open_session

DEFAULT_PORT = 8765
MODEL_EVERY_S = 1.0
RING = 4096  # samples buffered between zenoh's thread and this loop (oldest dropped)


class LiveView:
    """Decoded recording copies in, Foxglove channels out (one per topic)."""

    def __init__(self, keys: Keys, omega: float, scene_hz: float = 30.0) -> None:
        self.keys = keys
        self.view = FoxgloveView(keys, load_robot(), omega, scene_hz)
        self.channels: dict[str, foxglove.Channel] = {}
        self.sent = 0
        self.rejected = 0

    def _channel(self, topic: str, schema: str) -> foxglove.Channel:
        ch = self.channels.get(topic)
        if ch is None:
            sd = self.view.schemas[schema]
            ch = foxglove.Channel(
                topic,
                message_encoding=sd.message_encoding,
                schema=foxglove.Schema(name=sd.name, encoding=sd.encoding, data=sd.data),
            )
            self.channels[topic] = ch
        return ch

    def send_model(self) -> None:
        model = self.view.model_scene()
        self._channel(model.topic, model.schema).log(model.data, log_time=model.log_time_ns)

    def handle(self, key: str, payload: bytes) -> None:
        try:
            msg = decode_any(payload)
        except DecodeError:
            self.rejected += 1
            return
        for vm in self.view.update(self.keys.unrec(key), msg):
            self._channel(vm.topic, vm.schema).log(vm.data, log_time=vm.log_time_ns)
            self.sent += 1


def serve(
    cfg: ServiceConfig, host: str, port: int, stop: threading.Event, scene_hz: float = 30.0
) -> int:
    keys = Keys(cfg.robot)
    live = LiveView(keys, cfg.omega_robot, scene_hz)
    server = foxglove.start_server(name=f"telelocomotion {cfg.robot}", host=host, port=port)
    print(f"live view: ws://{host}:{server.port} (Foxglove: open connection)", flush=True)
    try:
        with open_session(cfg.zenoh) as session:
            sub = session.declare_subscriber(keys.rec("**"), zenoh.handlers.RingChannel(RING))
            try:
                next_model = 0.0
                while not stop.is_set():
                    now = time.monotonic()
                    if now >= next_model:
                        live.send_model()
                        next_model = now + MODEL_EVERY_S
                    n = 0
                    while (sample := sub.try_recv()) is not None:
                        live.handle(str(sample.key_expr), sample.payload.to_bytes())
                        n += 1
                    if n == 0:
                        stop.wait(0.005)
            finally:
                sub.undeclare()
    finally:
        server.stop()
    print(f"live view: {live.sent} messages sent, {live.rejected} rejected", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.live_view", description=__doc__)
    p.add_argument("--connect", action="append", default=[], help="zenoh endpoint (router)")
    p.add_argument("--robot", default="tello")
    p.add_argument("--host", default="127.0.0.1", help="WebSocket address (0.0.0.0: every one)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT)
    p.add_argument("--scene-hz", type=float, default=30.0, help="/tf and /scene rate cap")
    args = p.parse_args(argv)
    if not args.connect:
        p.error("--connect ENDPOINT is required (the stack's router, e.g. tcp/127.0.0.1:7447)")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    cfg = ServiceConfig(robot=args.robot, zenoh=ZenohConfig(connect=list(args.connect)))
    return serve(cfg, args.host, args.port, stop, args.scene_hz)


if __name__ == "__main__":
    sys.exit(main())
