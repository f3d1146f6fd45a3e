"""``python -m services.sim [--config FILE] [--robot ID] [--mode lockstep|realtime] [--ticks N]``.

``--ticks N`` is ``--set sim.max_ticks=N``: run N physics steps, then stop cleanly (exit 0).
"""

from __future__ import annotations

import sys

from services.sim.config import SimConfig
from services.sim.node import SimNode

NODE, CONFIG = SimNode, SimConfig  # what deploy/group.py runs


def translate_argv(argv: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--ticks" and i + 1 < len(argv):
            out += ["--set", f"sim.max_ticks={argv[i + 1]}"]
            i += 2
            continue
        if arg.startswith("--ticks="):
            out += ["--set", f"sim.max_ticks={arg.split('=', 1)[1]}"]
        else:
            out.append(arg)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    return NODE.main(CONFIG, translate_argv(list(sys.argv[1:] if argv is None else argv)))


if __name__ == "__main__":
    sys.exit(main())
