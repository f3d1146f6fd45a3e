"""``python -m services.reference [--config FILE] [--robot ID] [--mode lockstep|realtime]``."""

from __future__ import annotations

import sys

from services.reference.config import ReferenceConfig
from services.reference.node import ReferenceNode

NODE, CONFIG = ReferenceNode, ReferenceConfig  # what deploy/group.py runs


def main(argv: list[str] | None = None) -> int:
    return NODE.main(CONFIG, argv)


if __name__ == "__main__":
    sys.exit(main())
