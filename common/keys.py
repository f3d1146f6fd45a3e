"""Every Zenoh key expression of DESIGN section 3, built from one namespace."""

from __future__ import annotations

from dataclasses import dataclass

SERVICES = ("hmi_gateway", "reference", "controller", "sim", "pilot", "recorder", "launcher")


@dataclass(frozen=True)
class Keys:
    """Key expressions of one robot's session: ``tele/{robot}/...``."""

    robot: str = "tello"
    root: str = "tele"

    def __post_init__(self) -> None:
        for part in (self.root, self.robot):
            if not part or any(c in part for c in "/*$?#") or part.strip() != part:
                raise ValueError(f"invalid key namespace part {part!r}")

    @property
    def ns(self) -> str:
        return f"{self.root}/{self.robot}"

    @property
    def human_state(self) -> str:
        return f"{self.ns}/human/state"

    @property
    def haptic(self) -> str:
        return f"{self.ns}/human/haptic"

    @property
    def haptic_sent(self) -> str:
        """What the gateway actually sent to the HMI (after its safety filter)."""
        return f"{self.ns}/human/haptic_sent"

    @property
    def reference(self) -> str:
        return f"{self.ns}/reference"

    @property
    def robot_state(self) -> str:
        return f"{self.ns}/robot/state"

    @property
    def motor_command(self) -> str:
        return f"{self.ns}/robot/command"

    @property
    def controller_status(self) -> str:
        return f"{self.ns}/controller/status"

    @property
    def events(self) -> str:
        return f"{self.ns}/events"

    @property
    def estop(self) -> str:
        """The one e-stop key: an ``estop`` Event here is an order to every service."""
        return f"{self.ns}/estop"

    def health(self, service: str = "*") -> str:
        return f"{self.ns}/health/{service}"

    def alive(self, service: str = "*") -> str:
        return f"{self.ns}/alive/{service}"

    def ctl(self, service: str = "*") -> str:
        return f"{self.ns}/ctl/{service}"

    def rec(self, key: str = "**") -> str:
        """The recording copy of a 1 kHz key: ``tele/{robot}/rec/<key below the namespace>``."""
        if key == "**":
            return f"{self.ns}/rec/**"
        if not key.startswith(self.ns + "/"):
            raise ValueError(f"{key!r} is not under {self.ns}")
        return f"{self.ns}/rec/{key[len(self.ns) + 1 :]}"

    def unrec(self, key: str) -> str:
        """The original key of a recording copy (other keys unchanged)."""
        prefix = f"{self.ns}/rec/"
        return f"{self.ns}/{key[len(prefix) :]}" if key.startswith(prefix) else key

    @property
    def everything(self) -> str:
        return f"{self.ns}/**"

    def service_of(self, key: str) -> str:
        """The last chunk of a health/alive/ctl key."""
        return key.rsplit("/", 1)[-1]
