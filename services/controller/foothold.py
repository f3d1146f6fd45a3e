"""The swing foot's touchdown target: the Reference's foothold made safe, and the recovery
step (DESIGN section 8; docs/controller.md, "Foothold" and "Recovery step").

Clamped (in the heading frame) to a step length <= ``swing.max_step_length`` and a lateral
distance to the stance foot within ``width_limits`` (robot_model's, the one owner of the
width limits) on the correct side; if it is farther than ``swing.max_foothold_offset``
from the robot's own capture point, it is pulled toward it (the robot's measured state
wins over a far-off reference). With ``swing.recovery`` the target moves so the measured
DCM, predicted to touchdown with the stance foot's LIP, lies within the configured
distances of it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from common.messages import LEFT, Reference, RobotState
from services.controller.config import SwingConfig


class SafeFoothold:
    def __init__(self, sc: SwingConfig, omega: float, width_limits: tuple[float, float]) -> None:
        self.sc = sc
        self.omega = omega
        self.width_limits = width_limits
        self.events: list[tuple[str, dict]] = []  # recovery_step reports, for the tick
        self.reset()

    def reset(self) -> None:
        self._rec_key: tuple | None = None
        self._rec_shift = (0.0, 0.0)
        self._rec_reported = False
        self.events.clear()

    def target(
        self, swing: int, st: Any, ref: Reference | None, robot: RobotState, kin: Any, info: Any
    ) -> np.ndarray:
        """Touchdown target (x, y, z) of leg ``swing`` during step ``st`` (StepInfo)."""
        sc = self.sc
        stance = st.stance
        sx, sy = kin.foot_pos[stance, :2].tolist()  # the stance foot
        if ref is not None:
            tx, ty = ref.foothold.tolist()
        else:
            tx, ty = sx, sy + (-0.25 if stance == LEFT else 0.25)
        (px, py), (vx, vy) = robot.com_pos[:2].tolist(), robot.com_vel[:2].tolist()
        cx, cy = px + vx / self.omega, py + vy / self.omega  # capture point
        dx, dy = tx - cx, ty - cy
        dist = math.hypot(dx, dy)
        if dist > sc.max_foothold_offset:
            k = sc.max_foothold_offset / dist
            tx, ty = cx + dx * k, cy + dy * k
        yaw = float(kin.rpy[2])
        c, s = math.cos(yaw), math.sin(yaw)
        if sc.recovery:
            tx, ty = self.recovery(st, kin.point_pos, tx, ty, px, py, vx, vy, c, s, info)
        rx, ry = tx - sx, ty - sy
        fwd = c * rx + s * ry
        lat = -s * rx + c * ry
        fwd = min(max(fwd, -sc.max_step_length), sc.max_step_length)
        sign = -1.0 if stance == LEFT else 1.0  # the swing foot's side
        lat_abs = min(max(sign * lat, self.width_limits[0]), self.width_limits[1])
        lat = sign * lat_abs
        z = st.p_start[2]
        return np.array([sx + c * fwd - s * lat, sy + s * fwd + c * lat, z])

    def recovery(
        self, st: Any, pts: np.ndarray, tx: float, ty: float, px: float, py: float,
        vx: float, vy: float, c: float, s: float, info: Any,
    ) -> tuple[float, float]:  # fmt: skip
        """Recovery step: move the foothold (tx, ty) so the measured DCM, predicted to
        touchdown with the stance foot's LIP, lies within the configured distances of it.

        The shift is recomputed while s < recovery_freeze_s and held after (a foot target
        that jumps just before touchdown would not land), reset at each step start.
        """
        sc = self.sc
        stance = st.stance
        key = (st.step_index, st.t_start)
        if key != self._rec_key:
            self._rec_key = key
            self._rec_shift = (0.0, 0.0)
            self._rec_reported = False
        if st.s < sc.recovery_freeze_s:
            ax = 0.5 * (pts[2 * stance, 0] + pts[2 * stance + 1, 0])
            ay = 0.5 * (pts[2 * stance, 1] + pts[2 * stance + 1, 1])
            t_rem = max(0.0, (1.0 - st.s) / st.s_rate)
            e = math.exp(self.omega * t_rem)
            xx = ax + (px + vx / self.omega - ax) * e  # DCM at touchdown
            xy = ay + (py + vy / self.omega - ay) * e
            rx, ry = xx - tx, xy - ty
            fwd = c * rx + s * ry  # DCM relative to the foothold, heading frame
            lat = -s * rx + c * ry
            sign = -1.0 if stance == LEFT else 1.0  # the swing foot's side
            d_fwd = d_lat = 0.0
            lim = sc.recovery_sagittal
            if fwd > lim:
                d_fwd = fwd - lim
            elif fwd < -lim:
                d_fwd = fwd + lim
            out = sign * lat  # > 0: the DCM beyond the new foot, outward
            if out > sc.recovery_outward:
                d_lat = sign * (out - sc.recovery_outward)
            elif out < -sc.recovery_inward:
                d_lat = sign * (out + sc.recovery_inward)
            self._rec_shift = (c * d_fwd - s * d_lat, s * d_fwd + c * d_lat)
        sx, sy = self._rec_shift
        if (sx or sy) and not self._rec_reported:
            self._rec_reported = True
            self.events.append(("info", {
                "what": "recovery_step", "swing": int(st.swing), "step_index": int(st.step_index),
                "shift_x": round(sx, 4), "shift_y": round(sy, 4),
            }))  # fmt: skip
        info.foothold_shift = (sx, sy)
        return tx + sx, ty + sy
