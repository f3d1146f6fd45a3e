"""python -m services.controller [--config FILE] [--robot ID] [--mode lockstep|realtime] ..."""

from __future__ import annotations

import sys

from services.controller.config import ControllerConfig
from services.controller.node import ControllerNode

NODE, CONFIG = ControllerNode, ControllerConfig  # what deploy/group.py runs


def main(argv: list[str] | None = None) -> int:
    return NODE.main(CONFIG, argv)


if __name__ == "__main__":
    sys.exit(main())
