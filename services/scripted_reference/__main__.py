"""python -m services.scripted_reference [--set scripted.walk=true --set scripted.profile=...]"""

from __future__ import annotations

import sys

from services.scripted_reference.config import ScriptedRefConfig
from services.scripted_reference.node import ScriptedReferenceNode

NODE, CONFIG = ScriptedReferenceNode, ScriptedRefConfig  # what deploy/group.py runs


def main(argv: list[str] | None = None) -> int:
    return NODE.main(CONFIG, argv)


if __name__ == "__main__":
    sys.exit(main())
