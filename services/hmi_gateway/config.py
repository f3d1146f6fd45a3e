"""HmiGatewayConfig: the UDP server, the codec, value ranges and the haptic safety limits."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.config import POSITIVE, ServiceConfig, check, check_table


@dataclass
class UdpConfig:
    bind_host: str = "0.0.0.0"
    bind_port: int = 54003  # the Tello lab's port; tests use 0 (any free port)
    # Datagrams from any other source address are ignored (counted as "source").
    # Hosts only, or "host:port" to pin the port too.
    allow: list[str] = field(default_factory=lambda: ["127.0.0.1"])
    recv_timeout_s: float = 0.005  # how often the loop looks at control/events when idle

    def __post_init__(self) -> None:
        check_table(self, "udp.", bind_port=(0, 65535), recv_timeout_s=POSITIVE)


@dataclass
class CodecConfig:
    name: Literal["tele-v1", "tello-hmi"] = "tele-v1"
    # tello-hmi outbound checksum: "clean" = a 49th byte; "legacy" = the lab code's quirk
    # (sum of bytes 0-43 added into byte 44).
    checksum: Literal["clean", "legacy"] = "clean"

    def __post_init__(self) -> None:
        check_table(self, "codec.")


@dataclass
class RangeConfig:
    """Accepted magnitudes of inbound values (|value| <= limit; HMI frame, SI units).

    Sources: the HMI's travel is about +-0.5 m along x (the pilot steps along it) and the
    joystick bases are 1.525 m apart (feet within +-0.8 m in y); a human CoM moves well
    under 3 m/s here. Anything beyond these is a sensor or wire fault, not a pilot.
    """

    com_pos: list[float] = field(default_factory=lambda: [0.6, 0.4])  # x, y [m]
    com_vel: list[float] = field(default_factory=lambda: [3.0, 3.0])  # [m/s]
    cop: list[float] = field(default_factory=lambda: [0.8, 0.8])  # [m]
    torso_rpy: list[float] = field(default_factory=lambda: [1.0, 1.0, 3.2])  # [rad]
    foot_pos: list[float] = field(default_factory=lambda: [0.8, 0.8, 0.4])  # x, y, z [m]
    foot_vel: list[float] = field(default_factory=lambda: [6.0, 6.0, 6.0])  # [m/s]
    wrench: list[float] = field(
        default_factory=lambda: [3000.0, 3000.0, 5000.0, 1000.0, 1000.0, 1000.0]
    )
    foot_z_min: float = -0.05  # a foot cannot be much below the floor
    rotation: float = 1.001  # |r_ij| of the tello-hmi rotation matrix
    arms: float = 3.2  # |arm joint| [rad], tello-hmi
    dsp_trigger: float = 1.0e6
    time_max: float = 1.0e7  # cRIO time [s] must be in [0, time_max]

    def __post_init__(self) -> None:
        # the limits have no bound: one below zero refuses every value, which tests use
        check_table(
            self, "ranges.",
            {"com_pos": 2, "com_vel": 2, "cop": 2, "torso_rpy": 3, "foot_pos": 3,
             "foot_vel": 3, "wrench": 6},
        )  # fmt: skip


@dataclass
class HapticLimits:
    """The safety filter on the force sent to the pilot (see docs/protocol.md)."""

    max_force: list[float] = field(default_factory=lambda: [120.0, 80.0])  # sagittal, frontal
    slew_rate: float = 2000.0  # N/s per axis: 120 N -> 0 in 60 ms, inside the 100 ms ramp
    stale_s: float = 0.05  # HapticCommand or RobotState older than this -> ramp to zero
    ramp_s: float = 0.1  # the force reaches zero within this once in doubt

    def __post_init__(self) -> None:
        check_table(
            self, "haptic.", {"max_force": 2}, max_force=(0, None), slew_rate=POSITIVE,
            stale_s=POSITIVE, ramp_s=POSITIVE,
        )  # fmt: skip
        # The ramp to zero happens at the slew rate, so the slew rate must be fast enough
        # to bring the largest allowed force to zero within ramp_s.
        top = max(self.max_force)
        check("haptic.slew_rate", self.slew_rate, self.slew_rate * self.ramp_s >= top,
              f">= {top / self.ramp_s:g} (to ramp {top:g} N to zero in haptic.ramp_s "
              f"{self.ramp_s:g} s)")  # fmt: skip


@dataclass
class LinkConfig:
    timeout_s: float = 0.05  # realtime: no valid packet for this long -> hmi_lost
    # In lockstep the gateway waits for the pilot after each reply; a gap longer than the
    # lockstep timeout there is the fault (see docs/protocol.md).
    shutdown_serve_s: float = 0.12  # on stop: keep answering (ramping to 0) for this long

    def __post_init__(self) -> None:
        check_table(self, "link.", timeout_s=POSITIVE, shutdown_serve_s=(0, None))


@dataclass
class HmiGatewayConfig(ServiceConfig):
    udp: UdpConfig = field(default_factory=UdpConfig)
    codec: CodecConfig = field(default_factory=CodecConfig)
    ranges: RangeConfig = field(default_factory=RangeConfig)
    haptic: HapticLimits = field(default_factory=HapticLimits)
    link: LinkConfig = field(default_factory=LinkConfig)
