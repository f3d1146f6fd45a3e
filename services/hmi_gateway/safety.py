"""The haptic safety filter: what the gateway lets through to the pilot's torso.

Pure: time is an input (lockstep: tick * dt; realtime: the monotonic clock). Per axis:

1. the target is the latest HapticCommand force, saturated to the configured limits
   (120 N sagittal, 80 N frontal by default; a command may ask for lower limits);
2. the target is zero while in *doubt*: the command or the robot state is older than
   ``stale_s`` (or never came), the command is not finite, e-stop, fault or shutdown;
3. the output moves toward the target at most ``slew_rate`` N/s;
4. the output never exceeds the limits in force: a command that lowers a limit below the
   output cuts the output to it at once (toward zero, the side a person strapped in is
   safe on), the one change that is not slew-limited.

Because the ramp to zero runs at the slew rate and the config requires
``slew_rate * ramp_s >= max limit``, the output is zero within ``ramp_s`` of the doubt
starting, and never exceeds the limits in force, whatever the input; it never changes
faster than the slew rate except for a lowered limit (4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.messages import HapticFlags
from services.hmi_gateway.config import HapticLimits

_DOUBT_FLAGS = HapticFlags.ESTOP | HapticFlags.STALE | HapticFlags.FAULT | HapticFlags.SHUTDOWN


@dataclass(slots=True)
class SafetyOutput:
    force: np.ndarray  # [N], x sagittal, y frontal; always finite and within limits
    limits: np.ndarray  # the limits in force this tick
    flags: int  # HapticFlags: why the force is being held at / ramped to zero
    doubt: bool


class HapticSafetyFilter:
    def __init__(self, limits: HapticLimits) -> None:
        self.max_force = np.asarray(limits.max_force, dtype=float)
        self.slew_rate = float(limits.slew_rate)
        self.stale_s = float(limits.stale_s)
        self.ramp_s = float(limits.ramp_s)
        self._max_x, self._max_y = (float(v) for v in self.max_force)
        self._max_limits = self.max_force.copy()  # the usual limits output, shared
        self._max_limits.flags.writeable = False
        self.out = [0.0, 0.0]  # the force sent last [N] (floats: per-tick scalar work)
        self._last_now: float | None = None
        self.nonfinite = 0  # commands refused for non-finite values

    def reset(self) -> None:
        self.out[:] = (0.0, 0.0)
        self._last_now = None

    def step(
        self,
        now: float,
        command: np.ndarray | None,
        command_time: float,
        robot_time: float,
        estop: bool = False,
        fault: bool = False,
        shutdown: bool = False,
        command_limits: np.ndarray | None = None,
        command_flags: int = 0,
    ) -> SafetyOutput:
        # A command that itself says e-stop/fault/stale is a doubt too.
        flags = int(command_flags) & _DOUBT_FLAGS
        if estop:
            flags |= HapticFlags.ESTOP
        if fault:
            flags |= HapticFlags.FAULT
        if shutdown:
            flags |= HapticFlags.SHUTDOWN
        if (
            command is None
            or not now - command_time <= self.stale_s  # also catches NaN / -inf times
            or not now - robot_time <= self.stale_s
        ):
            flags |= HapticFlags.STALE
        lim_x, lim_y = self._max_x, self._max_y
        if command_limits is not None:
            c = float(command_limits[0])
            if math.isfinite(c) and 0.0 < c < lim_x:
                lim_x = c
            c = float(command_limits[1])
            if math.isfinite(c) and 0.0 < c < lim_y:
                lim_y = c
        target_x = target_y = 0.0
        if not flags and command is not None:
            fx, fy = float(command[0]), float(command[1])
            if math.isfinite(fx) and math.isfinite(fy):
                target_x = min(max(fx, -lim_x), lim_x)
                target_y = min(max(fy, -lim_y), lim_y)
            else:
                self.nonfinite += 1
                flags |= HapticFlags.STALE
        if flags:
            target_x = target_y = 0.0
        dt = 0.0 if self._last_now is None else max(0.0, now - self._last_now)
        if not math.isfinite(dt):
            dt = 0.0
        self._last_now = now if math.isfinite(now) else self._last_now
        step_max = self.slew_rate * dt
        out = self.out
        out[0] = _slew(out[0], target_x, step_max, lim_x)
        out[1] = _slew(out[1], target_y, step_max, lim_y)
        if lim_x == self._max_x and lim_y == self._max_y:
            limits = self._max_limits
        else:
            limits = np.array((lim_x, lim_y))
        return SafetyOutput(force=np.array(out), limits=limits, flags=flags, doubt=bool(flags))


def _slew(out: float, target: float, step_max: float, limit: float) -> float:
    """One axis: toward the target by at most step_max, never beyond the limit in force."""
    delta = min(max(target - out, -step_max), step_max)
    v = out + delta
    # the target is inside the limit, so this only bites when the limit was just lowered
    # below the output: cut to it (less force), rather than exceed it while slewing
    v = min(max(v, -limit), limit)
    return 0.0 if abs(v) < 1e-12 else v
