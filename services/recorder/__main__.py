"""``python -m services.recorder [--config FILE] [--robot ID] [--mode lockstep|realtime] ...``."""

from __future__ import annotations

import sys

from services.recorder.config import RecorderConfig
from services.recorder.node import RecorderNode

NODE, CONFIG = RecorderNode, RecorderConfig  # what deploy/group.py runs


def main(argv: list[str] | None = None) -> int:
    return NODE.main(CONFIG, argv)


if __name__ == "__main__":
    sys.exit(main())
