"""Next robot foothold (DESIGN section 8), relative to the robot's current stance foot.

Sagittal: place the foot so that at the start of the next step the robot's DCM relative
to its new stance foot equals the scaled HWR's:
    l_R = xi_R^- + xd_R^- T_DSP - s xi_HWR^+,
with xi_R^- the robot's local DCM predicted at the end of the SSP (its own LIP, omega_R)
and xi_HWR^+ the HWR's DCM relative to its next stance foot; saturated at max_step.
Frontal: the paper's rule, the robot's step width is the pilot's, scaled; plus an H-LIP
P2 stepping correction on the robot's lateral error with ``lateral_gain`` (0 = paper).
"""

from __future__ import annotations

from common import lip
from common.messages import LEFT


def sagittal_step(
    x_rel: float,
    xd: float,
    remaining: float,
    omega_r: float,
    t_dsp: float,
    scaled_hwr_next_dcm: float,
    max_step: float,
) -> float:
    x_pre, xd_pre = lip.ssp_flow(x_rel, xd, omega_r, max(remaining, 0.0))  # Eq. 3a
    step = lip.dcm(x_pre, xd_pre, omega_r) + xd_pre * t_dsp - scaled_hwr_next_dcm
    return min(max(step, -max_step), max_step)


def lateral_step(
    y_rel: float,
    yd: float,
    remaining: float,
    stance: int,
    omega_r: float,
    t_ssp: float,
    t_dsp: float,
    width: float,
    gain: float,
    min_width: float,
    max_width: float,
) -> float:
    """Lateral offset of the next foot from the stance foot (negative from a left foot)."""
    width = min(max(abs(width), min_width), max_width)
    y_pre, yd_pre = lip.ssp_flow(y_rel, yd, omega_r, max(remaining, 0.0))  # Eq. 3a
    u = lip.p2_step(y_pre, yd_pre, stance, omega_r, t_ssp, t_dsp, width, gain)
    # never cross the feet, never split: the step stays on the swing foot's side
    if stance == LEFT:
        return min(max(u, -max_width), -min_width)
    return min(max(u, min_width), max_width)
