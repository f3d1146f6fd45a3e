"""Walking state machine: keyed on the Reference's phase and on measured contact.

States: ``stand`` (no reference yet, or the reference stands still), ``dsp`` (both feet in
stance), ``ssp`` (one foot swinging), ``fault``. Per leg it keeps whether the leg is in
stance or swing and when that last changed, which drives the sigmoid blend and the
force-distribution QP's contact schedule.

Rules (docs/controller.md):
- a step starts when the Reference is in SSP with a stance side and a step index the
  controller has not stepped yet; the other leg lifts off;
- the step ends at measured touchdown of the swing foot (normal force over a threshold)
  once s passed ``early_touchdown_s`` (an early touchdown ends the step before the pilot's);
- a Reference older than ``ref_delay_s`` (the human side stalled or late, realtime) has its
  phase progress carried on at 1 / T_SSP from its stamp, so the swing still ends on time;
- when the Reference says the step is over (DSP, or SSP on the other side) and the foot has
  not touched down, the foot keeps descending (late touchdown) until contact is measured or
  ``late_timeout`` passes, then the step ends anyway;
- standing and stepping in place are not special states: stepping in place is steps whose
  footholds lie under the hips.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from common.messages import LEFT, RIGHT, Phase, Reference

STANCE = 0
SWING = 1


@dataclass
class StepInfo:
    swing: int = RIGHT  # swinging leg
    stance: int = LEFT
    t_start: float = 0.0
    step_index: int = -1
    p_start: np.ndarray = field(default_factory=lambda: np.zeros(3))  # swing foot at liftoff
    s: float = 0.0
    s_rate: float = 4.0
    late_since: float | None = None  # time the Reference ended the step without contact


@dataclass
class WalkingStateMachine:
    touchdown_force: float = 15.0
    early_touchdown_s: float = 0.5
    late_timeout: float = 0.15
    # a Reference up to this old is on time (lockstep: Reference(k-1) for RobotState(k))
    ref_delay_s: float = 0.0015
    state: str = "stand"
    leg_mode: list[int] = field(default_factory=lambda: [STANCE, STANCE])
    leg_changed: list[float] = field(default_factory=lambda: [-1e9, -1e9])
    step: StepInfo | None = None
    last_step_index: int | None = None
    last_stance: int | None = None
    events: list[tuple[str, dict]] = field(default_factory=list)

    def reset(self) -> None:
        self.state = "stand"
        self.leg_mode = [STANCE, STANCE]
        self.leg_changed = [-1e9, -1e9]
        self.step = None
        self.last_step_index = None
        self.last_stance = None
        self.events.clear()

    def update(
        self,
        t: float,
        ref: Reference | None,
        foot_force: Sequence[float] | np.ndarray,
        foot_pos: np.ndarray,
    ) -> None:
        """Advance on one tick. foot_force: (2,) measured normal force per foot."""
        self.events.clear()
        if self.state == "fault":
            return
        if self.step is not None:
            self._update_swing(t, ref, foot_force)
        if (
            self.step is None
            and ref is not None
            and ref.phase == Phase.SSP
            and (ref.step_index != self.last_step_index or ref.stance != self.last_stance)
        ):
            self._start_step(t, ref, foot_pos)
        if self.step is None:
            self.state = "stand" if ref is None or self.last_step_index is None else "dsp"

    def _start_step(self, t: float, ref: Reference, foot_pos: np.ndarray) -> None:
        stance = int(ref.stance)
        swing = RIGHT if stance == LEFT else LEFT
        self.step = StepInfo(
            swing=swing,
            stance=stance,
            t_start=t,
            step_index=int(ref.step_index),
            p_start=foot_pos[swing].copy(),
            s=float(ref.s),
            s_rate=1.0 / max(ref.t_ssp, 0.05),
        )
        self.last_step_index = int(ref.step_index)
        self.last_stance = stance
        self.leg_mode[swing] = SWING
        self.leg_changed[swing] = t
        self.leg_mode[stance] = STANCE
        self.state = "ssp"
        self.events.append(("step_start", {"swing": swing, "step_index": int(ref.step_index)}))

    def _update_swing(
        self, t: float, ref: Reference | None, foot_force: Sequence[float] | np.ndarray
    ) -> None:
        st = self.step
        assert st is not None
        ref_in_step = (
            ref is not None
            and ref.phase == Phase.SSP
            and int(ref.stance) == st.stance
            and int(ref.step_index) == st.step_index
        )
        if ref_in_step:
            st.s_rate = 1.0 / max(ref.t_ssp, 0.05)
            # The Reference is stamped on the robot's time: one older than the lockstep
            # delay (a stalled or delayed human side, in realtime) has its phase carried
            # on at its rate, so the swing lands on time instead of hanging in the air.
            late = t - float(ref.t) - self.ref_delay_s
            st.s = min(1.0, float(ref.s) + late * st.s_rate) if late > 0.0 else float(ref.s)
            st.late_since = None
        else:
            # the Reference ended the step (pilot touchdown): finish it (late touchdown)
            st.s = 1.0
            if st.late_since is None:
                st.late_since = t
        contact = foot_force[st.swing] > self.touchdown_force
        if contact and st.s >= self.early_touchdown_s:
            kind = "early" if ref_in_step else ("late" if t > st.late_since + 1e-9 else "on_time")
            self._touchdown(t, kind)
        elif st.late_since is not None and t - st.late_since >= self.late_timeout:
            self._touchdown(t, "timeout")

    def _touchdown(self, t: float, kind: str) -> None:
        st = self.step
        assert st is not None
        self.leg_mode[st.swing] = STANCE
        self.leg_changed[st.swing] = t
        self.events.append(("touchdown", {"side": st.swing, "timing": kind}))
        self.step = None
        self.state = "dsp"

    def fault(self) -> None:
        self.state = "fault"
        self.step = None
