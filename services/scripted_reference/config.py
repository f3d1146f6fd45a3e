"""Settings of the scripted reference service (a table ``scripted`` beside the shared ones)."""

from __future__ import annotations

from dataclasses import dataclass, field

from common.config import ServiceConfig
from services.scripted_reference.core import ScriptedConfig


@dataclass
class ScriptedRefSettings:
    walk: bool = True
    lateral_gain: float = 1.0
    # speed profile as [[t, v], ...] from the first step
    profile: list[list[float]] = field(default_factory=lambda: [[0.0, 0.0]])


@dataclass
class ScriptedRefConfig(ServiceConfig):
    scripted: ScriptedRefSettings = field(default_factory=ScriptedRefSettings)

    def scripted_config(self) -> ScriptedConfig:
        return ScriptedConfig(
            t_ssp=self.gait.t_ssp,
            t_dsp=self.gait.t_dsp,
            z_cl=self.gait.z_cl,
            lip_height=self.robot_model.lip_height,
            g=self.g,
            mass=self.robot_model.mass,
            step_width=self.robot_model.foot_width,
            lateral_gain=self.scripted.lateral_gain,
            walk=self.scripted.walk,
            profile=[(float(t), float(v)) for t, v in self.scripted.profile],
        )
