"""``python -m services.reference [--config FILE] [--robot ID] [--mode lockstep|realtime]``."""

from __future__ import annotations

import sys

from services.reference.config import ReferenceConfig
from services.reference.node import ReferenceNode


def main(argv: list[str] | None = None) -> int:
    return ReferenceNode.main(ReferenceConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
