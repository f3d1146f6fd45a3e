"""python -m services.controller [--config FILE] [--robot ID] [--mode lockstep|realtime] ..."""

from __future__ import annotations

import sys

from services.controller.config import ControllerConfig
from services.controller.node import ControllerNode

if __name__ == "__main__":
    sys.exit(ControllerNode.main(ControllerConfig))
