"""``python -m services.hmi_gateway [--config FILE] [--mode lockstep|realtime] ...``."""

from __future__ import annotations

import sys

from services.hmi_gateway.config import HmiGatewayConfig
from services.hmi_gateway.node import HmiGatewayNode

NODE, CONFIG = HmiGatewayNode, HmiGatewayConfig  # what deploy/group.py runs


def main(argv: list[str] | None = None) -> int:
    return NODE.main(CONFIG, argv)


if __name__ == "__main__":
    sys.exit(main())
