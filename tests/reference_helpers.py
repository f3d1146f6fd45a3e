"""Reference cores for tests of walking: engaged from the start (no operator, no robot)."""

from __future__ import annotations

from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore


def walking_core(cfg: ReferenceConfig | None = None) -> ReferenceCore:
    """A core that couples the pilot at its first DSP tick, with or without a robot state
    (the stack's reference waits for an operator's engage and for the robot)."""
    cfg = cfg if cfg is not None else ReferenceConfig()
    cfg.engage.auto = True
    cfg.engage.min_dsp_s = 0.0
    cfg.engage.require_robot = False
    cfg.engage.ramp_s = cfg.engage.blend_s = 0.0
    return ReferenceCore(cfg)
