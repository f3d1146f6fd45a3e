"""Wrench projection onto what line feet can produce (``torso.law = "cop_limited"``).

The torso PD (Eq. 10) asks for a horizontal force and roll/pitch moments independently.
For ground contacts at height z_g below the CoM (h = c_z - z_g) a wrench about the CoM
[F, M] is produced by forces whose centre of pressure (CoP) p satisfies (moment about the
CoM of the net force applied at p, contacts in the ground plane):

    M_x = (p_y - c_y) F_z + h F_y
    M_y = -(p_x - c_x) F_z - h F_x

so the wrench needs the CoP p_x = c_x - (M_y + h F_x) / F_z, p_y = c_y + (M_x - h F_y) / F_z,
and that CoP must lie in the support polygon: the convex hull of the loaded line feet (toe
and heel of each, shrunk by a margin along the foot), one segment on one foot. When it
does, the wrench passes unchanged (the law is the paper's PD). When it does not:

1. the CoP is clamped to the polygon's nearest point in the metric dx^2 + w dy^2 (heading
   frame; ``lateral_weight`` w > 1 keeps the lateral CoP, hence the roll moment, at the
   cost of the sagittal one; on one foot p_y is the foot's line whatever w);
2. each plane's excess is split between the force and the moment by a share a in [0, 1]:
   sagittal e_x = (h F_x + M_y) - (c_x - p_x) F_z, F_x -= a e_x / h, M_y -= (1 - a) e_x;
   frontal e_y = (M_x - h F_y) - (p_y - c_y) F_z, F_y += b e_y / h, M_x -= (1 - b) e_y
   (the QP's own split with unit weights would be a = b = h^2 / (1 + h^2), ~0.25);
3. the horizontal force is limited to mu_eff F_z and the moments recomputed so the CoP
   stays where step 1 put it.

All of it is done in the heading frame (x forward), with scalar arithmetic: a few us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class BalanceResult:
    wrench: list[float]  # (6,) the achievable wrench, world frame
    cop_desired: tuple[float, float]  # the CoP the input wrench needed, world x, y
    cop: tuple[float, float]  # the CoP of the output wrench, world x, y
    saturated: bool  # the CoP was clamped (or the force friction-limited)
    clamp: float  # how far the CoP was moved [m]


def _hull(pts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Convex hull (monotone chain), counter-clockwise; fine for <= 4 points."""
    pts = sorted(set(pts))
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-12:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-12:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def _seg_nearest(px, py, ax, ay, bx, by) -> tuple[float, float]:
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    t = 0.0 if den <= 1e-18 else ((px - ax) * dx + (py - ay) * dy) / den
    t = min(max(t, 0.0), 1.0)
    return ax + t * dx, ay + t * dy


def clamp_cop(
    px: float,
    py: float,
    segments: list[tuple[tuple[float, float], tuple[float, float]]],
    lateral_weight: float = 1.0,
) -> tuple[float, float]:
    """The point of the hull of ``segments`` (heading frame) nearest to the CoP (px, py), in
    the metric dx^2 + lateral_weight dy^2 (> 1: the lateral CoP, hence the roll moment, is
    kept at the cost of the sagittal one). Inside the hull: (px, py) itself."""
    k = math.sqrt(lateral_weight)
    pts = [(x, y * k) for seg in segments for (x, y) in seg]
    qy = py * k
    hull = _hull(pts)
    n = len(hull)
    if n >= 3:
        inside = True
        for i in range(n):
            (x0, y0), (x1, y1) = hull[i], hull[(i + 1) % n]
            if (x1 - x0) * (qy - y0) - (y1 - y0) * (px - x0) < 0.0:  # right of a ccw edge
                inside = False
                break
        if inside:
            return px, py
    if n == 1:
        return hull[0][0], hull[0][1] / k
    best, bx, by = math.inf, px, qy
    edges = n if n >= 3 else 1
    for i in range(edges):
        (x0, y0), (x1, y1) = hull[i], hull[(i + 1) % n]
        x, y = _seg_nearest(px, qy, x0, y0, x1, y1)
        d = (x - px) ** 2 + (y - qy) ** 2
        if d < best:
            best, bx, by = d, x, y
    return bx, by / k


@dataclass
class CopLimiter:
    margin_toe: float = 0.015  # m kept inside the toe point
    margin_heel: float = 0.015  # m kept inside the heel point
    sagittal_force_share: float = 0.25  # a: share of the sagittal excess the force gives
    frontal_force_share_ssp: float = 0.25  # b on one foot
    frontal_force_share_dsp: float = 0.25  # b on two feet
    mu: float = 0.7  # horizontal force <= mu F_z (inside the QP's pyramid)
    min_fz_fraction: float = 0.2  # F_z below this x m g: no projection (a jump, a fall)
    lateral_weight: float = 1.0  # CoP clamp metric dx^2 + w dy^2 (clamp_cop)

    def limit(
        self,
        wrench,
        com,
        feet: list[tuple[tuple[float, float, float], tuple[float, float, float]]],
        yaw: float,
        weight: float,
        one_foot: bool,
    ) -> BalanceResult:
        """``wrench`` (6, world, about the CoM), ``com`` (3,), ``feet``: per loaded foot its
        (heel point, toe point) in world coordinates; ``yaw``: the heading."""
        Fx, Fy, Fz, Mx, My, Mz = (float(v) for v in wrench)
        cx, cy, cz = (float(v) for v in com)
        if not feet or Fz < self.min_fz_fraction * weight:
            return BalanceResult([Fx, Fy, Fz, Mx, My, Mz], (cx, cy), (cx, cy), False, 0.0)
        c, s = math.cos(yaw), math.sin(yaw)
        # heading frame: u = R(-yaw) v
        fx, fy = c * Fx + s * Fy, -s * Fx + c * Fy
        mx, my = c * Mx + s * My, -s * Mx + c * My
        zg = 0.0
        segs = []
        for heel, toe in feet:
            zg += heel[2] + toe[2]
            hx, hy = heel[0] - cx, heel[1] - cy
            tx, ty = toe[0] - cx, toe[1] - cy
            hxl, hyl = c * hx + s * hy, -s * hx + c * hy
            txl, tyl = c * tx + s * ty, -s * tx + c * ty
            dx, dy = txl - hxl, tyl - hyl
            length = math.hypot(dx, dy)
            if length > self.margin_toe + self.margin_heel + 1e-6:
                ux, uy = dx / length, dy / length
                hxl, hyl = hxl + self.margin_heel * ux, hyl + self.margin_heel * uy
                txl, tyl = txl - self.margin_toe * ux, tyl - self.margin_toe * uy
            else:  # too short for the margins: its middle
                mxp, myp = 0.5 * (hxl + txl), 0.5 * (hyl + tyl)
                hxl = txl = mxp
                hyl = tyl = myp
            segs.append(((hxl, hyl), (txl, tyl)))
        h = cz - zg / (2 * len(feet))
        h = max(h, 0.05)
        # CoP relative to the CoM, heading frame
        pdx = -(my + h * fx) / Fz
        pdy = (mx - h * fy) / Fz
        px, py = clamp_cop(pdx, pdy, segs, self.lateral_weight)
        moved = math.hypot(px - pdx, py - pdy)
        saturated = moved > 1e-9
        if saturated:
            a = self.sagittal_force_share
            b = self.frontal_force_share_ssp if one_foot else self.frontal_force_share_dsp
            ex = (h * fx + my) - (-px) * Fz
            fx -= a * ex / h
            my -= (1.0 - a) * ex
            ey = (mx - h * fy) - py * Fz
            fy += b * ey / h
            mx -= (1.0 - b) * ey
        fmax = self.mu * Fz
        fh = math.hypot(fx, fy)
        if fh > fmax:
            k = fmax / fh
            fx, fy = fx * k, fy * k
            my = -px * Fz - h * fx  # keep the CoP: the moments take the rest
            mx = py * Fz + h * fy
            saturated = True
        Fx, Fy = c * fx - s * fy, s * fx + c * fy
        Mx, My = c * mx - s * my, s * mx + c * my
        wx, wy = cx + c * pdx - s * pdy, cy + s * pdx + c * pdy
        ox, oy = cx + c * px - s * py, cy + s * px + c * py
        return BalanceResult([Fx, Fy, Fz, Mx, My, Mz], (wx, wy), (ox, oy), saturated, moved)
