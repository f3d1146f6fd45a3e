"""PilotConfig: where the gateway is, the codec, the scenario and the pilot's body."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.config import POSITIVE, ServiceConfig, check_table


@dataclass
class PilotUdpConfig:
    gateway_host: str = "127.0.0.1"
    gateway_port: int = 54003
    bind_host: str = "127.0.0.1"  # the pilot's own socket (the cRIO's address)
    bind_port: int = 0
    # lockstep: resend the packet if no reply came within this (the gateway answers a
    # duplicate of its last packet with the same reply); realtime never waits.
    resend_s: float = 0.5

    def __post_init__(self) -> None:
        check_table(self, "udp.", gateway_port=(0, 65535), bind_port=(0, 65535), resend_s=POSITIVE)


@dataclass
class PilotCodecConfig:
    name: Literal["tele-v1", "tello-hmi"] = "tele-v1"
    checksum: Literal["clean", "legacy"] = "clean"  # tello-hmi reply variant

    def __post_init__(self) -> None:
        check_table(self, "codec.")


@dataclass
class PilotGaitConfig:
    """Overrides of the scenario's [gait] (None: the scenario's value); docs/pilot.md.

    Their ranges are checked where they meet the scenario's (services/pilot/resolve.py,
    ``RANGES``), so that the error names the file, variable or override each came from."""

    stepping: bool | None = None
    t_ssp: float | None = None  # s, 0.22-0.35
    t_ssp_jitter: float | None = None  # s, std per step
    t_dsp: float | None = None  # s, 0.05-0.15
    t_dsp_jitter: float | None = None
    long_dsp_prob: float | None = None  # 0-1
    long_dsp_s: list[float] | None = None  # [low, high] s
    swing_height: list[float] | None = None  # z_cl [low, high] m, within 0.04-0.09


@dataclass
class PilotRunConfig:
    scenario: str = "velocity-tracking"  # a name in services/pilot/scenarios/ or a path
    # Watch the robot (visual feedback): RobotState(k-2), or with recording on its newest
    # recorded copy at or before k-2 (every record.every ticks; a person sees at ~60 Hz).
    robot_feedback: bool = True  # False: step alone
    lean_mapping: Literal["detected", "nominal"] = "detected"
    start_wait_s: float = 0.1  # without a robot, place the target after this
    gait: PilotGaitConfig = field(default_factory=PilotGaitConfig)

    def __post_init__(self) -> None:
        check_table(self, "pilot.", start_wait_s=(0, None))


@dataclass
class BodyConfig:
    """The human model beyond DESIGN's constants (docs/pilot.md gives the sources); the
    ranges, like the gait's, in services/pilot/resolve.py."""

    lateral_gain: float = 1.0  # multiplies the LQR foot-placement gain (stable 0.75-1.25)
    placement_noise: float = 0.005
    z_noise: float = 0.0005
    stance_z_noise: float = 0.0003
    com_noise: float = 0.0003
    lean_drift: float = 0.004
    lean_drift_tau: float = 0.8
    sagittal_stiffness: float = 4000.0
    max_lean: float = 0.45
    ankle_gain: float = 0.8
    ankle_range: float = 0.03
    max_lean_rate: float = 0.5
    body_tau_s: float = 0.08
    start_dsp_s: float = 0.6


@dataclass
class PilotConfig(ServiceConfig):
    udp: PilotUdpConfig = field(default_factory=PilotUdpConfig)
    codec: PilotCodecConfig = field(default_factory=PilotCodecConfig)
    pilot: PilotRunConfig = field(default_factory=PilotRunConfig)
    body: BodyConfig = field(default_factory=BodyConfig)
