"""Raw zenoh-python echo (no Node, no codec) for the transport-only hop figure."""

from __future__ import annotations

import sys

import zenoh

from common.config import ZenohConfig
from common.runtime.session import zenoh_config

# The lockstep control QoS: a dropped sample would leave both ends waiting forever.
RAW_QOS = {
    "express": True,
    "priority": zenoh.Priority.REAL_TIME,
    "congestion_control": zenoh.CongestionControl.BLOCK,
    "reliability": zenoh.Reliability.RELIABLE,
}


def main() -> None:
    endpoint, lowlatency = sys.argv[1], sys.argv[2] == "1"
    with zenoh.open(zenoh_config(ZenohConfig(connect=[endpoint], lowlatency=lowlatency))) as s:
        sub = s.declare_subscriber("bench/raw/ping", zenoh.handlers.FifoChannel(64))
        pub = s.declare_publisher("bench/raw/pong", **RAW_QOS)
        while True:
            sample = sub.recv()
            payload = sample.payload.to_bytes()
            if payload == b"stop":
                break
            pub.put(payload)
        sub.undeclare()
        pub.undeclare()


if __name__ == "__main__":
    main()
