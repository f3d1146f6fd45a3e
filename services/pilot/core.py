"""The virtual pilot's pure core: one call per tick, tick -> cRIO sample + events.

Inputs each tick: the haptic force the gateway sent back (the reply to the previous
packet) and what the pilot sees of the robot (its CoM x from RobotState(k-2), or None
before the first, or when running without a robot). The pilot:

1. sees the robot and the target with a reaction delay (~0.2 s);
2. chooses the robot speed it wants: the target's speed plus a position feedback on the
   target error, v = v_target + k_pos (x_target - x_robot) (+ k_vel on speed error), both
   taken ``preview_s`` ahead (the target then, the robot moved on at the target's pace):
   a tracking human sees a stop coming and brakes for it;
3. turns that speed into a lean through the stepping mapping it was trained on, the
   inverse of the H-LIP P1 mapping (common.lip.p1_xh_for_speed) at the HWR scale;
4. moves its body (services/pilot/human.py), which steps in place and reacts to the
   haptic force in the frontal plane.

Seeded (numpy Generator from cfg.seed): a lockstep run repeats exactly.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from common import lip
from common.hmi_wire import HmiSample
from services.pilot.human import HumanModel, HumanParams
from services.pilot.scenario import Scenario, SegmentEvent, TargetTrajectory


@dataclass(frozen=True)
class LeanMapping:
    """How the pilot converts a wanted robot speed into a lean x_H (see docs/pilot.md)."""

    speed_scale: float  # robot speed per HWR speed (h_R / h_H: lengths scale, time does not)
    t_ssp: float  # the gait the pilot believes the HWR uses for Eq. 4
    t_dsp: float
    omega: float

    def lean_for(self, robot_speed: float) -> float:
        v_hwr = robot_speed / self.speed_scale
        return lip.p1_xh_for_speed(v_hwr, self.omega, self.t_ssp, self.t_dsp)


@dataclass(slots=True)
class PilotOutput:
    sample: HmiSample
    events: list[SegmentEvent] = field(default_factory=list)
    target_x: float = 0.0  # robot world [m]
    target_v: float = 0.0
    robot_speed_wanted: float = 0.0
    lean_cmd: float = 0.0


def lean_mapping(
    scenario: Scenario,
    human: HumanParams,
    robot_lip_height: float,
    swing_on_z: float,
    contact_z: float,
    mode: str = "detected",
) -> LeanMapping:
    """The pilot's internal model of the stepping mapping.

    ``detected``: the gait as the reference's phase detector sees it (SSP shortened by
    the time the swing foot spends under the 7 mm / 4 mm thresholds, common.lip.detected_gait)
    - a trained pilot learned the mapping through the system as it is. ``nominal``: the
    scenario's T_SSP, T_DSP as drawn.
    """
    g = scenario.gait
    t_ssp, t_dsp = g.t_ssp, g.t_dsp
    if mode == "detected":
        z_cl = 0.5 * (g.swing_height[0] + g.swing_height[1])
        t_ssp, t_dsp = lip.detected_gait(g.t_ssp, g.t_dsp, z_cl, swing_on_z, contact_z)
    elif mode != "nominal":
        raise ValueError(f"lean mapping {mode!r}; allowed: detected, nominal")
    return LeanMapping(
        speed_scale=robot_lip_height / human.lip_height,
        t_ssp=t_ssp,
        t_dsp=t_dsp,
        omega=lip.lip_omega(human.g, human.lip_height),
    )


class PilotCore:
    def __init__(
        self,
        scenario: Scenario,
        human: HumanParams,
        mapping: LeanMapping,
        dt: float,
        seed: int,
        start_wait_s: float = 0.1,
    ) -> None:
        self.scenario = scenario
        self.dt = dt
        self.mapping = mapping
        self.rng = np.random.default_rng(seed)
        self.body = HumanModel(human, scenario.gait, self.rng, scenario.pilot.lean_tau_s)
        ps = scenario.pilot
        self.delay_ticks = max(0, round(ps.reaction_delay_s / dt))
        self._seen: deque[tuple[float | None, float | None]] = deque(maxlen=self.delay_ticks + 1)
        self.k_pos, self.k_vel, self.v_max = ps.k_pos, ps.k_vel, ps.v_max
        self.preview_s = ps.preview_s
        self.start_wait_s = start_wait_s
        self.target: TargetTrajectory | None = None
        self.t_start = 0.0  # scenario time 0 (when the target is placed)
        self.robot_x0: float | None = None
        self.done = False
        self._force = (0.0, 0.0)  # the last finite haptic force [N]
        self._has_stand = any(seg.stand for seg in scenario.segments)

    def step(
        self,
        tick: int,
        haptic_force: np.ndarray | None,
        robot_x: float | None,
        robot_v: float | None = None,
    ) -> PilotOutput:
        t = tick * self.dt
        if haptic_force is not None:
            fx, fy = float(haptic_force[0]), float(haptic_force[1])
            if math.isfinite(fx) and math.isfinite(fy):
                self._force = (fx, fy)
        events: list[SegmentEvent] = []
        # The target is placed where the robot stands when the pilot first sees it (or at
        # 0 after start_wait_s without a robot).
        if self.target is None and (robot_x is not None or t >= self.start_wait_s):
            self.robot_x0 = robot_x if robot_x is not None else 0.0
            self.t_start = t
            self.target = TargetTrajectory(self.scenario, self.robot_x0, t_offset=t)
        target_x = target_v = 0.0
        v_want = 0.0
        lean = 0.0
        if self.target is not None:
            ts = t - self.t_start
            events = self.target.events(ts)
            target_x, target_v = self.target.at(ts)
            # what the pilot sees now is what happened reaction_delay ago
            self._seen.append((robot_x, robot_v))
            seen_x, seen_v = self._seen[0]
            t_seen = max(ts - self.delay_ticks * self.dt, 0.0)
            seen_target_x, seen_target_v = self.target.at(t_seen + self.preview_s)
            v_want = seen_target_v
            if seen_x is not None:
                # where the robot will be by then if it keeps the target's present pace (not
                # its own speed, which a lingering DSP stops and starts within a step)
                ahead_x = seen_x + self.target.at(t_seen)[1] * self.preview_s
                v_want += self.k_pos * (seen_target_x - ahead_x)
                if seen_v is not None:
                    v_want += self.k_vel * (seen_target_v - seen_v)
            v_want = min(max(v_want, -self.v_max), self.v_max)
            if self.target.done and not self.done:
                self.done = True
                self.body.stop_requested = True  # finish this step, then stand
            if self.done:
                v_want = 0.0
            elif self._has_stand:
                # a stand segment: finish this step, stand upright (no speed asked, no
                # lean) until the next segment, then step again (human.set_standing)
                standing = self.target.standing(ts)
                self.body.set_standing(standing)
                if standing:
                    v_want = 0.0
            lean = self.mapping.lean_for(v_want) if self.body.stepping else 0.0
            if not math.isfinite(lean):
                lean = 0.0
        self.body.step(self.dt, lean, self._force)
        sample = self.body.sample(t, tick, self._force)
        return PilotOutput(sample, events, target_x, target_v, v_want, lean)
