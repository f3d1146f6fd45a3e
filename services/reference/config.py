"""Configuration of the reference generator (defaults documented in docs/reference.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.config import POSITIVE, ServiceConfig, check, check_order, check_table


@dataclass
class PhaseDetectionConfig:
    """Human phase from the pilot's foot heights (thresholds: DESIGN section 7)."""

    swing_on_z: float | None = None  # None: human.swing_on_z (7 mm)
    contact_z: float | None = None  # None: human.contact_z (4 mm)
    ground_z: float = 0.0  # foot z on the ground in the HMI frame

    def __post_init__(self) -> None:
        check_table(self, "phase.", swing_on_z=POSITIVE, contact_z=POSITIVE)


@dataclass
class StepTimingConfig:
    """Eq. 14 fit of the swing-foot height (damped least squares, Levenberg-Marquardt)."""

    refit_every: int = 5  # ticks between refits (200 Hz at 1 kHz)
    min_samples: int = 20  # no fit before this many swing samples
    max_samples: int = 2000  # buffer size (2 s at 1 kHz)
    lm_iterations: int = 4  # LM iterations per refit (warm started)
    lm_lambda0: float = 1e-3  # initial Marquardt damping
    prior_weight_t: float = 0.02  # weak pull toward the last step's T_SSP [m per s]
    prior_weight_z: float = 0.02  # weak pull toward the last step's z_cl [m per m]
    t_ssp_min: float = 0.08
    t_ssp_max: float = 1.5
    z_cl_min: float = 0.01
    z_cl_max: float = 0.3
    dsp_filter: float = 0.5  # weight of the newest measured DSP in its running estimate

    def __post_init__(self) -> None:
        check_table(
            self, "step_timing.", refit_every=(1, None), min_samples=(1, None),
            lm_iterations=(0, None), lm_lambda0=POSITIVE, prior_weight_t=(0, None),
            prior_weight_z=(0, None), t_ssp_min=POSITIVE, z_cl_min=POSITIVE, dsp_filter=(0, 1),
        )  # fmt: skip
        for low, high in (("min_samples", "max_samples"), ("t_ssp_min", "t_ssp_max"),
                          ("z_cl_min", "z_cl_max")):  # fmt: skip
            check_order(self, "step_timing.", low, high)


@dataclass
class BilateralConfig:
    """DESIGN section 8: robot force = scale F_H + K dxi; haptic = m_H h_H w_H^2 dv."""

    # K = k m_R h_R omega_R^2 on the normalised DCM error. Chosen in closed loop with the
    # MuJoCo sim and the controller (docs/reference.md): frontal feedback through the force
    # destabilises line feet (the foothold does the frontal work), k = 1 falls at a stop.
    k_sagittal: float = 0.5
    k_frontal: float = 0.0
    haptic_gain_sagittal: float = 1.0  # multiplies the haptic law per plane
    # 0.25: with the current controller and virtual pilot, 1.0 and 0.5 destabilise the
    # frontal pilot-robot loop in the velocity-tracking scenario (docs/reference.md)
    haptic_gain_frontal: float = 0.25
    haptic_sign_x: float = 1.0  # HMI frame convention (+1: +x pushes the pilot forward)
    haptic_sign_y: float = 1.0
    haptic_limit_x: float = 120.0  # N (DESIGN section 6)
    haptic_limit_y: float = 80.0
    frontal_force_source: Literal["lip_cop", "force_plate"] = "lip_cop"
    # what the robot is compared with in the DCM feedback and the haptic law: the HWR /
    # pilot itself (DESIGN 8, "pilot") or the robot reference made from it ("reference");
    # the same under scaling.velocity = "dcm", different under "kinematic" (docs/reference.md)
    compare_to: Literal["pilot", "reference"] = "reference"

    def __post_init__(self) -> None:
        check_table(
            self, "bilateral.", k_sagittal=(0, None), k_frontal=(0, None),
            haptic_gain_sagittal=(0, None), haptic_gain_frontal=(0, None),
            haptic_limit_x=(0, None), haptic_limit_y=(0, None),
        )  # fmt: skip
        for key in ("haptic_sign_x", "haptic_sign_y"):
            value = getattr(self, key)
            check(f"bilateral.{key}", value, value in (-1.0, 1.0), "-1.0, 1.0")


@dataclass
class ScalingConfig:
    # kinematic: com_vel = d/dt com_pos (s xd_H); dcm: xd_R = xd_H h_R w_R / (h_H w_H)
    velocity: Literal["dcm", "kinematic"] = "kinematic"
    origin_from_robot: bool = True  # latch the world origin at the first RobotState
    origin_x: float = 0.0  # used until then (or always, if not origin_from_robot)
    origin_y: float = 0.0

    def __post_init__(self) -> None:
        check_table(self, "scaling.")


@dataclass
class FootholdConfig:
    max_step: float | None = None  # None: robot_model.max_step (0.5 m)
    # H-LIP P2 correction on the lateral error; 0 = the paper's rule (falls in MuJoCo:
    # docs/reference.md), 1 = deadbeat
    lateral_gain: float = 1.0
    # step width: the pilot's, scaled (the paper) or the robot's nominal (robot_model.foot_width)
    width_source: Literal["scaled_pilot", "robot"] = "scaled_pilot"
    # the robot's DCM at the start of its next step, ahead of the new stance foot, at
    # most this much [m] (inf: as the scaled HWR wants): a DCM far ahead of the landed
    # foot leaves the double support's polygon, and a DSP the pilot then lingers in cannot
    # be stopped by any CoP of the feet (docs/reference.md, "Long DSP"). With it and
    # dsp_hold.cop_bound = "polygon" (the defaults since the eleventh session) long-dsp
    # holds for 7 of 12 drawn pilots in lockstep instead of 3, 11 of 12 with the
    # controller's blend.landing = "contact" (docs/results.md); None: no cap
    max_next_dcm: float | None = 0.03
    # The cap is at least the robot's own P1 orbit's next-step DCM (lip.p1_start_dcm,
    # omega_R, the estimated T_SSP / T_DSP) at a speed: a fixed 0.03 m below the robot's
    # orbit lands each foot ahead of it, and at 0.4 m/s the CoM starts each SSP 0.10 m
    # behind its stance foot, on the heel, and the robot falls (fast, long-walk;
    # docs/results.md, "Short steps"). "robot_speed" (default): at the robot's own speed,
    # averaged over walk_speed_tau; "robot_orbit": at the speed of the HWR's target orbit,
    # which runs ahead while the pilot lingers in a DSP (drawn pilot 2's long-dsp fell in
    # realtime, 2 of 3 runs); "fixed": max_next_dcm alone (the twelfth session's)
    next_dcm_cap: Literal["fixed", "robot_orbit", "robot_speed"] = "robot_speed"
    walk_speed_tau: float = 0.4  # s
    # a stop or a reversal: the robot's DCM at the start of its next step may lie at most
    # this far behind the new stance foot when the robot moves forward (ahead of it when
    # it moves backward) [m]. The pilot brakes a step by stepping past its capture point
    # and pushing with its ankles; on line feet the robot cannot, and a foot far ahead of
    # its DCM leaves it in a double support it rolls back out of (docs/reference.md, "Stops")
    max_overstep: float | None = 0.03  # None: as the scaled HWR wants
    # lateral step saturation (no crossing of the feet); None: robot_model.min_foot_width /
    # max_foot_width, the controller's clamp too
    min_width: float | None = None
    max_width: float | None = None
    # the double support of the frontal P2 step's model: "constant_velocity" (Eq. 3b, the
    # H-LIP) or "measured": the robot's own ratio of lateral speed at the end to the start
    # of each DSP (median of the last dsp_ratio_window, within dsp_ratio_bounds), since the
    # robot brakes there and a planner that assumes it does not makes it step ever wider
    # (docs/reference.md, "Why the robot steps wider than the scaled pilot")
    dsp_model: Literal["constant_velocity", "measured"] = "measured"
    dsp_ratio_window: int = 16
    dsp_ratio_bounds: tuple[float, float] = (0.5, 1.2)
    dsp_ratio_min_speed: float = 0.03  # m/s: a DSP started slower than this is not counted
    dsp_ratio_max_s: float = 0.2  # s: a longer DSP is a held one, not counted

    def __post_init__(self) -> None:
        check_table(
            self, "foothold.", max_step=POSITIVE, lateral_gain=(0, None),
            max_next_dcm=(0, None), walk_speed_tau=POSITIVE, max_overstep=(0, None),
            min_width=POSITIVE, max_width=POSITIVE, dsp_ratio_window=(1, None),
            dsp_ratio_min_speed=(0, None), dsp_ratio_max_s=POSITIVE,
        )  # fmt: skip
        check_order(self, "foothold.", "min_width", "max_width")
        lo, hi = self.dsp_ratio_bounds
        check("foothold.dsp_ratio_bounds", self.dsp_ratio_bounds, 0.0 < lo <= 1.0 <= hi,
              "(lo, hi) with 0 < lo <= 1 <= hi")  # fmt: skip


@dataclass
class StandstillConfig:
    # pilot data older than this: bring the robot to rest. 0.1 s: on a loaded 2-core host
    # the realtime HumanState stream has 50 ms gaps (the gateway's haptic force still goes
    # to zero after timing.stale_s = 50 ms: that is the pilot's safety, this the robot's)
    stale_timeout_s: float = 0.1
    resume_blend_s: float = 0.2  # frontal blend back to the pilot after a stale period
    resume_ramp_s: float = 1.0  # the pilot's lean (x_H) ramps in over this after a standstill
    rest_tolerance: float = 1e-6  # |xd| below which the HWR is at rest in DSP
    # a standstill that begins in DSP with the HWR and the robot slower than this [m/s]
    # (pilot scale sagittal, robot lateral) settles where it stands: no footfalls
    settle_in_place_speed: float = 0.05
    # a pilot lateral CoM step larger than this in one sample is a glitch: blended out
    pilot_jump_m: float = 0.01

    def __post_init__(self) -> None:
        check_table(
            self, "standstill.", stale_timeout_s=POSITIVE, resume_blend_s=(0, None),
            resume_ramp_s=(0, None), rest_tolerance=POSITIVE, settle_in_place_speed=(0, None),
            pilot_jump_m=POSITIVE,
        )  # fmt: skip


@dataclass
class DspHoldConfig:
    """A DSP that outlasts the T_DSP estimate (the pilot lingers, or stands): the H-LIP's
    DSP (Eq. 3b) would coast the CoM out of its support, so the reference brings it to
    rest between the feet instead (lip.dsp_hold_flow; docs/reference.md, "Long DSP")."""

    enabled: bool = True
    # held once the DSP is this much longer than the T_DSP estimate (the pilot's normal
    # DSP jitter, ~10 ms, never triggers it)
    margin_s: float = 0.05
    # HWR (pilot scale): the held CoP may reach this far behind the rear foot and ahead of
    # the front one (a human foot: heel and toe from the ankle; scaled, inside Tello's foot,
    # heel 0.05 m and toe 0.10 m from its centre)
    cop_heel_x: float = 0.08
    cop_toe_x: float = 0.15
    # robot: the lateral CoP is kept this far inside the feet (room for the controller)
    cop_inset_y: float = 0.02
    # how the held CoP is bounded once the robot's state is known: "polygon" (both planes
    # together, in the robot frame, inside the support polygon of the robot's two line
    # feet shrunk by polygon_margin; services/reference/support.py) or "box" (per axis:
    # sagittal in the HWR with cop_heel_x / cop_toe_x, frontal with cop_inset_y; before)
    cop_bound: Literal["polygon", "box"] = "polygon"  # see foothold.max_next_dcm
    polygon_margin: float = 0.02
    # a DCM inside the shrunk polygon may use this share of the way from it to the raw
    # edge when the shrunk one leaves no room (0: it stops at the shrunk edge; tried 0.5:
    # long-dsp 6 of 10 seeds against 7, docs/reference.md)
    polygon_band: float = 0.0
    foot_half_length: float = 0.075  # toe and heel from the foot centre (Tello: 0.10, -0.05)
    # where the polygon hold starts sagittally: the robot as measured (as the frontal hold
    # always did) or the scaled HWR (the reference continuous; tried, worse)
    polygon_start_x: Literal["robot", "reference"] = "robot"
    # a robot DCM already outside the polygon (no CoP of the feet can stop it) is held
    # where it is ("hold", p = xi) or kept laterally ("lateral": p_y by the per-plane law,
    # p_x on the polygon's edge at p_y, so the DCM diverges sagittally only). Tried, worse
    polygon_outside: Literal["hold", "lateral"] = "hold"
    # hold a piloted DSP early, once the robot's DCM reaches the support polygon shrunk by
    # early_margin (and the DSP is early_min_s old): later there is no CoP left to stop it
    # (tried, not better: docs/reference.md; again in the nineteenth session, docs/results.md)
    # the rest point: "orbit" (the next SSP's start on the target orbits, moved into the
    # polygon) or "stop" (the robot's DCM at the hold's start, moved into the polygon: the
    # least the feet are asked; tried, worse: no weight shift before the next SSP)
    polygon_rest: Literal["orbit", "stop"] = "orbit"
    # the frontal reference of a walking DSP (one not held): "orbit" (default since the
    # fifteenth session): the robot's lateral DCM, from its measured state, brought toward
    # its own P2 orbit's SSP-start DCM over its feet (p2_start_dcm, lip.dsp_hold_flow), as
    # in a held DSP; "pilot": the scaled pilot's lateral CoM (the paper). The scaled pilot's
    # is a position about the origin, not about the robot's feet, which its own P2 steps
    # place elsewhere: tracked in every DSP, it starts the next SSP off the robot's orbit,
    # and drawn pilots 24-47 fell in 8 of 48 runs ("orbit": 0; docs/reference.md)
    walking_frontal: Literal["orbit", "pilot"] = "orbit"
    early: bool = False
    # a held DSP whose robot DCM is this far outside the polygon (raw) cannot be stopped by
    # any CoP of the feet: the robot steps on its own (the autonomous standstill's capture
    # steps), then follows the pilot again once at rest. None = never (tried, worse)
    capture_outside: float | None = None
    early_margin: float = 0.0
    early_min_s: float = 0.03

    def __post_init__(self) -> None:
        check_table(
            self, "dsp_hold.", margin_s=(0, None), cop_heel_x=(0, None), cop_toe_x=(0, None),
            cop_inset_y=(0, None), polygon_margin=(0, None), polygon_band=(0, 1),
            foot_half_length=POSITIVE, capture_outside=(0, None), early_margin=(0, None),
            early_min_s=(0, None),
        )  # fmt: skip


@dataclass
class EngageConfig:
    """Engagement (DESIGN section 5): the robot stands until an operator engages, and the
    pilot is coupled to it only at a safe moment (docs/reference.md, "Engagement")."""

    # engage without an operator's request, at the first safe moment (scripted studies;
    # the launcher sends `ctl reference engage` instead)
    auto: bool = False
    # safe moment: the pilot standing, in DSP for at least this long (longer than any
    # walking DSP: T_DSP <= 0.15 s) ...
    min_dsp_s: float = 0.2
    # ... with its CoM on the HMI near still: sagittal and lateral speed below these [m/s]
    # (a pilot who keeps stepping is coupled when it pauses: docs/reference.md)
    max_pilot_speed: float = 0.05
    max_pilot_lateral_speed: float = 0.05
    # at coupling, the pilot's lean (x_H) ramps in over ramp_s and its lateral velocity is
    # blended in from the robot's rest over blend_s (0: coupled as at a lockstep start)
    ramp_s: float = 1.0
    blend_s: float = 0.2
    # couple only once the robot's state is known (its origin is latched from it); off only
    # for studies of the reference alone
    require_robot: bool = True

    def __post_init__(self) -> None:
        check_table(
            self, "engage.", min_dsp_s=(0, None), max_pilot_speed=(0, None),
            max_pilot_lateral_speed=(0, None), ramp_s=(0, None), blend_s=(0, None),
        )  # fmt: skip


@dataclass
class LockstepConfig:
    # the first HumanState may take a while (the pilot starts last): wait this long for
    # it, then treat the pilot as lost (timing.lockstep_timeout_s applies afterwards)
    startup_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        check_table(self, "lockstep.", startup_timeout_s=POSITIVE)


@dataclass
class RealtimeConfig:
    # periods the loop missed (its CPU was elsewhere) pass in its next tick, up to this
    # many: the pilot's phase times (T_SSP, T_DSP, the Eq. 14 fit) stay on the wall clock
    # the pilot and the sim keep (sim.max_catch_up_ticks)
    max_catch_up_ticks: int = 50

    def __post_init__(self) -> None:
        check_table(self, "realtime.", max_catch_up_ticks=(0, None))


@dataclass
class ReferenceConfig(ServiceConfig):
    phase: PhaseDetectionConfig = field(default_factory=PhaseDetectionConfig)
    step_timing: StepTimingConfig = field(default_factory=StepTimingConfig)
    bilateral: BilateralConfig = field(default_factory=BilateralConfig)
    scaling: ScalingConfig = field(default_factory=ScalingConfig)
    foothold: FootholdConfig = field(default_factory=FootholdConfig)
    standstill: StandstillConfig = field(default_factory=StandstillConfig)
    dsp_hold: DspHoldConfig = field(default_factory=DspHoldConfig)
    engage: EngageConfig = field(default_factory=EngageConfig)
    lockstep: LockstepConfig = field(default_factory=LockstepConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
