"""``python -m services.pilot [--config FILE] [--robot ID] [--mode lockstep|realtime] ...``."""

from __future__ import annotations

import sys

from services.pilot.config import PilotConfig
from services.pilot.node import PilotNode

NODE, CONFIG = PilotNode, PilotConfig  # what deploy/group.py runs


def main(argv: list[str] | None = None) -> int:
    return NODE.main(CONFIG, argv)


if __name__ == "__main__":
    sys.exit(main())
