"""What one reference tick produces, and the stamps both outputs carry."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.messages import HapticCommand, HapticFlags, Reference, ReferenceFlags


@dataclass(slots=True)
class ReferenceOutput:
    reference: Reference | None  # None: nothing to send yet (standby, no robot state)
    haptic: HapticCommand
    events: list[tuple[str, dict]] = field(default_factory=list)


class Stamps:
    """The seq both outputs of a tick share, the last valid Reference, and the hold of it
    when a result is not finite."""

    def __init__(self, haptic_limits: np.ndarray) -> None:
        self.haptic_limits = haptic_limits  # one read-only array for every HapticCommand
        self.n_out = 0  # messages produced (the seq of both outputs; survives reset())
        self.nonfinite = 0  # ticks whose result was not finite (held the last Reference)
        self.last_valid: Reference | None = None
        self.holding = False

    def haptic(self, tick: int, t: float, flags: int, force: np.ndarray | None = None):
        if force is None:
            return HapticCommand(
                seq=self.n_out, tick=tick, t=t, limits=self.haptic_limits, flags=flags
            )
        return HapticCommand(
            seq=self.n_out, tick=tick, t=t, force=force, limits=self.haptic_limits, flags=flags
        )

    def valid(self, ref: Reference, haptic: HapticCommand) -> ReferenceOutput:
        self.last_valid = ref
        self.holding = False
        return ReferenceOutput(ref, haptic)

    def hold_last(
        self, tick: int, t: float, at_rest: bool, placeholder: Callable[[], Reference]
    ) -> ReferenceOutput:
        """A non-finite result (it should not happen): hold the last valid Reference,
        zero haptic force with the FAULT flag, and report it; nothing raises into a loop.
        ``placeholder``: the Reference when none was valid yet (standby's)."""
        self.n_out += 1
        self.nonfinite += 1
        last = self.last_valid
        if last is None:  # nothing valid yet: a Reference that says so
            ref = placeholder()
        else:
            flags = last.flags & ~ReferenceFlags.STANDSTILL  # STANDSTILL is of this tick
            if at_rest:
                flags |= ReferenceFlags.STANDSTILL
            ref = last.replace(seq=self.n_out, tick=tick, t=t, flags=flags)
        haptic = self.haptic(tick, t, HapticFlags.FAULT)
        events = [] if self.holding else [("fault", {"reason": "non-finite reference"})]
        self.holding = True  # one event per episode, not one per tick
        return ReferenceOutput(ref, haptic, events)
