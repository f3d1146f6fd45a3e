"""Controller configuration (issue 5): every gain, weight and limit of the whole-body controller.

Loaded with ``common.config.load(ControllerConfig, ...)``; nothing here reads files or the
environment. Where a number comes from is written next to it; numbers tuned in simulation
say so (see docs/controller.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from common.config import POSITIVE, ServiceConfig, check_order, check_table


@dataclass
class TorsoGains:
    """Eq. 10: task-space PD on q_s = [p, Theta] (CoM position, torso roll-pitch-yaw)."""

    kp_pos: list[float] = field(default_factory=lambda: [120.0, 120.0, 1500.0])  # N/m
    kd_pos: list[float] = field(default_factory=lambda: [25.0, 25.0, 100.0])  # N s/m
    kp_rot: list[float] = field(default_factory=lambda: [120.0, 120.0, 40.0])  # N m/rad
    kd_rot: list[float] = field(default_factory=lambda: [8.0, 8.0, 4.0])  # N m s/rad
    # Horizontal force feedforward from the Reference (the LIP force); 0 disables it.
    ff_gain: float = 1.0
    # Clamp on the CoM position error fed to the PD (a far-off reference never saturates it).
    max_pos_error: float = 0.15  # m
    max_rot_error: float = 0.5  # rad
    # "paper_pd": Eq. 10's wrench goes to the QP as it is. "cop_limited": the wrench is first
    # projected onto what the loaded line feet can produce (balance.py, docs/controller.md).
    law: Literal["paper_pd", "cop_limited"] = "paper_pd"

    def __post_init__(self) -> None:
        check_table(
            self, "torso.", {"kp_pos": 3, "kd_pos": 3, "kp_rot": 3, "kd_rot": 3},
            kp_pos=(0, None), kd_pos=(0, None), kp_rot=(0, None), kd_rot=(0, None),
            ff_gain=(0, None), max_pos_error=POSITIVE, max_rot_error=POSITIVE,
        )  # fmt: skip


@dataclass
class BalanceConfig:
    """The wrench projection of ``torso.law = "cop_limited"`` (services/controller/balance.py)."""

    margin_toe: float = 0.015  # m the CoP stays behind the toe point
    margin_heel: float = 0.015  # m the CoP stays ahead of the heel point
    # Share of a clamped CoP's excess taken by the horizontal force (the rest by the moment):
    # 0 = the force is kept and the torso moment gives, 1 = the moment is kept.
    sagittal_force_share: float = 0.25
    frontal_force_share_ssp: float = 0.25
    frontal_force_share_dsp: float = 0.25
    mu: float = 0.7  # horizontal force <= mu F_z, inside the QP's pyramid (qp.mu)
    # The CoP is clamped to the polygon's nearest point in the metric dx^2 + w dy^2.
    lateral_weight: float = 1.0
    # A leg's toe-heel segment counts in the support polygon once its load ramp is past this.
    min_load: float = 0.5

    def __post_init__(self) -> None:
        check_table(
            self, "balance.", margin_toe=(0, None), margin_heel=(0, None),
            sagittal_force_share=(0, 1), frontal_force_share_ssp=(0, 1),
            frontal_force_share_dsp=(0, 1), mu=POSITIVE, lateral_weight=POSITIVE,
            min_load=(0, 1),
        )  # fmt: skip


@dataclass
class QPConfig:
    """Eq. 11: force-distribution QP."""

    solver: Literal["clarabel", "cvxpy"] = "clarabel"
    w_wrench: float = 100.0  # DESIGN section 7 (Tello lab code)
    w_du: float = 1.0  # solution filter, DESIGN section 7
    # Relative weight of each wrench component [Fx, Fy, Fz, Mx, My, Mz] inside w_wrench.
    axis_weights: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    # In single support a line foot cannot give lateral force and roll moment independently;
    # these weights say which one wins (tuned in simulation, docs/controller.md).
    axis_weights_ssp: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    mu: float = 0.8  # friction pyramid (DESIGN: 1.0 in the lab code; MuJoCo floor is 1.0)
    fz_max: float = 400.0  # N per contact point (bounds the box; ~2.6 m g)
    # Fraction of the motor torque-speed limit the QP may use (the rest is left for posture PD).
    motor_limit_fraction: float = 0.9
    max_iter: int = 50
    tol: float = 1e-7
    fail_ticks: int = 10  # reuse the last solution this many ticks, then fault

    def __post_init__(self) -> None:
        check_table(
            self, "qp.", {"axis_weights": 6, "axis_weights_ssp": 6}, w_wrench=POSITIVE,
            w_du=(0, None), axis_weights=(0, None), axis_weights_ssp=(0, None), mu=POSITIVE,
            fz_max=POSITIVE, motor_limit_fraction=(0, 1), max_iter=(1, None), tol=POSITIVE,
            fail_ticks=(0, None),
        )  # fmt: skip


@dataclass
class SwingConfig:
    """Eq. 13-15: swing trajectory, inverse kinematics, joint PD."""

    kp: list[float] = field(default_factory=lambda: [60.0, 80.0, 80.0, 80.0, 15.0])  # N m/rad
    kd: list[float] = field(default_factory=lambda: [1.5, 2.0, 2.0, 2.0, 0.4])  # N m s/rad
    gravity_compensation: bool = True
    ik_iterations: int = 2  # damped least squares iterations per tick (warm-started)
    ik_damping: float = 1e-4
    # A foothold farther than this from the one the controller would choose itself
    # (the robot's own capture point) is clamped toward it (robustness, docs/controller.md).
    max_foothold_offset: float = 0.35  # m
    max_step_length: float = 0.5  # m, DESIGN section 7
    # m, lateral distance between the feet kept within these; None: robot_model's
    # min_foot_width / max_foot_width, the limits the reference plans within
    min_foot_width: float | None = None
    max_foot_width: float | None = None
    touchdown_descent: float = 0.01  # m the foot target sinks below ground at s = 1
    # m/s the foot target moves down at s = 1 (swing.swing_target); 0: it arrives at rest
    touchdown_speed: float = 0.0
    # Recovery step: the measured DCM predicted to touchdown (stance-foot LIP) is kept within
    # these distances of the foothold, in the heading frame, by moving the foothold
    # (docs/controller.md, "Recovery step"). Updated until s = recovery_freeze_s, then held.
    recovery: bool = False
    recovery_sagittal: float = 0.15  # m, |DCM - foothold| along the heading
    recovery_outward: float = 0.02  # m the DCM may lie beyond the new foot, outward
    recovery_inward: float = 0.25  # m the DCM may lie inside the new foot
    recovery_freeze_s: float = 0.8
    late_descent_speed: float = 0.3  # m/s, keep lowering the foot past s = 1 (late touchdown)

    def __post_init__(self) -> None:
        check_table(
            self, "swing.", {"kp": 5, "kd": 5}, kp=(0, None), kd=(0, None),
            ik_iterations=(0, None), ik_damping=(0, None), max_foothold_offset=POSITIVE,
            max_step_length=POSITIVE, min_foot_width=POSITIVE, max_foot_width=POSITIVE,
            touchdown_descent=(0, None), touchdown_speed=(0, None),
            recovery_sagittal=(0, None), recovery_outward=(0, None),
            recovery_inward=(0, None), recovery_freeze_s=(0, 1), late_descent_speed=(0, None),
        )  # fmt: skip
        check_order(self, "swing.", "min_foot_width", "max_foot_width")


@dataclass
class StanceConfig:
    """Eq. 12 posture PD on stance joints (hip yaw keeps the foot heading; light damping)."""

    kp: list[float] = field(default_factory=lambda: [30.0, 0.0, 0.0, 0.0, 0.0])
    kd: list[float] = field(default_factory=lambda: [1.0, 0.3, 0.3, 0.3, 0.1])
    # -J^T f ignores the leg's own weight; the leg's bias forces (mj_rne) put it back
    # (measured: without it the standing CoM sits 6 mm high and 20 mm forward).
    gravity_compensation: bool = True

    def __post_init__(self) -> None:
        check_table(self, "stance.", {"kp": 5, "kd": 5}, kp=(0, None), kd=(0, None))


@dataclass
class BlendConfig:
    """Sigmoid blend of stance and swing torques at contact changes."""

    width: float = 0.015  # s, time constant of the sigmoid
    duration: float = 0.06  # s, total blend window (centred sigmoid over this time)
    # "contact" (default): a landed leg's load grows only while its foot is measured
    # touching (over landing_force), and until then the leg holds its foot where it touched
    # down (world frame, through the IK) instead of pushing on a ground it bounced off;
    # after `landing_timeout` it loads anyway. "timed": it loads over `duration` from its
    # touchdown, whatever the ground says (docs/controller.md, "Landing").
    landing: Literal["timed", "contact"] = "contact"
    landing_force: float = 3.0  # N on the foot: touching (the QP's load is not asked yet)
    # m the held foot's target lies below where it touched down (1 cm: the reference's
    # closed-loop test fell for 4 of 7 pilot seeds; 0: none; docs/controller.md, "Landing")
    landing_press: float = 0.0
    landing_sink_speed: float = 0.3  # m/s the held target sinks on ticks the foot is off
    landing_timeout: float = 0.2  # s
    # a landed foot at most this high above where it touched down counts as touching
    # whatever its force (a foot resting on the ground at 0-3 N loads on time; a bounced
    # one waits): 0 = at or below its touchdown height (docs/controller.md, "Landing")
    landing_lift: float = 0.0  # m
    # Where the landed foot's ground is. "centre": its centre's height at touchdown, held
    # there, and touching while the centre is no higher. "lowest_point": the lower of its toe
    # and heel at touchdown; held with the centre there, and touching while both points are
    # no higher (a heel strike leaves the centre ~1 cm up: held there, the foot hovers while
    # it is loaded; docs/controller.md, "Landing: the ground under a heel strike").
    landing_ground: Literal["centre", "lowest_point"] = "centre"
    # m/s: a contact change made while the robot walks at least this fast (its CoM's
    # horizontal speed, averaged over 1 s) takes its ground at the lowest point and blends
    # over `fast_duration` instead: at 0.5 m/s the toe trails 12 mm at a heel strike and a
    # double support lasts ~0.15 s (docs/controller.md, "Landing at speed"); None: never
    fast_speed: float | None = 0.45
    fast_duration: float = 0.03  # s

    def __post_init__(self) -> None:
        check_table(
            self, "blend.", width=POSITIVE, duration=POSITIVE, landing_force=(0, None),
            landing_press=(0, None), landing_sink_speed=(0, None), landing_timeout=(0, None),
            landing_lift=(0, None), fast_speed=POSITIVE, fast_duration=POSITIVE,
        )  # fmt: skip


@dataclass
class ContactConfig:
    """Measured touchdown detection from RobotState.contact_force."""

    touchdown_force: float = 15.0  # N of normal force on a foot = touchdown
    early_touchdown_s: float = 0.5  # a measured contact after this fraction of SSP ends it early
    late_timeout_s: float = 0.15  # Reference ended the step, no contact yet: end it anyway

    def __post_init__(self) -> None:
        check_table(
            self, "contact.", touchdown_force=POSITIVE, early_touchdown_s=(0, 1),
            late_timeout_s=(0, None),
        )  # fmt: skip


@dataclass
class SafetyConfig:
    """Safe damping command after a fault or on non-finite input."""

    damping_kd: float = 1.0  # N m s/rad at the motor output (sim applies it in DAMPING mode)
    max_tilt: float = 0.8  # rad of torso tilt beyond which the controller declares a fall

    def __post_init__(self) -> None:
        check_table(self, "safety.", damping_kd=(0, None), max_tilt=POSITIVE)


@dataclass
class NodeSettings:
    """How the node reads its inputs."""

    # lockstep: wait for Reference(k-1) ("lockstep", the whole stack) or use the newest one
    # ("latest", e.g. a controller and a sim without a reference service: it stands).
    reference_input: Literal["lockstep", "latest"] = "lockstep"
    # lockstep: after this, hold the last reference. As long as the lockstep timeout, so a
    # slow (not dead) reference never changes what the controller does: runs stay repeatable.
    reference_timeout_s: float = 2.0
    state_timeout_s: float = 0.05  # realtime: no new RobotState within this -> count "late"

    def __post_init__(self) -> None:
        check_table(self, "node.", reference_timeout_s=POSITIVE, state_timeout_s=POSITIVE)


@dataclass
class ControllerConfig(ServiceConfig):
    torso: TorsoGains = field(default_factory=TorsoGains)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    qp: QPConfig = field(default_factory=QPConfig)
    swing: SwingConfig = field(default_factory=SwingConfig)
    stance: StanceConfig = field(default_factory=StanceConfig)
    blend: BlendConfig = field(default_factory=BlendConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    node: NodeSettings = field(default_factory=NodeSettings)
    com_height: float = 0.0  # desired CoM height when standing; 0 = from the stand keyframe

    def __post_init__(self) -> None:
        super().__post_init__()
        check_table(self, "", com_height=(0, None))
