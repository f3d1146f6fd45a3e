"""Reference cores for tests of walking: engaged from the start (no operator, no robot)."""

from __future__ import annotations

from services.reference.config import ReferenceConfig
from services.reference.core import ReferenceCore


def walking_config(cfg: ReferenceConfig | None = None) -> ReferenceConfig:
    """Engaged at the pilot's first tick, with or without a robot state, no ramp (the
    stack's reference waits for an operator's engage, the pilot standing and the robot)."""
    cfg = cfg if cfg is not None else ReferenceConfig()
    cfg.engage.auto = True
    cfg.engage.min_dsp_s = 0.0
    cfg.engage.max_pilot_speed = cfg.engage.max_pilot_lateral_speed = 1e9
    cfg.engage.require_robot = False
    cfg.engage.ramp_s = cfg.engage.blend_s = 0.0
    return cfg


def walking_core(cfg: ReferenceConfig | None = None) -> ReferenceCore:
    return ReferenceCore(walking_config(cfg))
