"""What one reference tick produces."""

from __future__ import annotations

from dataclasses import dataclass, field

from common.messages import HapticCommand, Reference


@dataclass(slots=True)
class ReferenceOutput:
    reference: Reference | None  # None: nothing to send yet (standby, no robot state)
    haptic: HapticCommand
    events: list[tuple[str, dict]] = field(default_factory=list)
