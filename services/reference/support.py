"""The support polygon of two line feet, and the CoP a held double support may use in it.

Tello's feet are lines: toe and heel on the foot's x axis (``toe`` ahead of and ``heel``
behind the foot centre, the midpoint RobotState.foot_pos reports). In double support the
CoP can be anywhere in the convex hull of the four points; the hull is kept here as
half-planes n . p <= c (n the outward unit normal of each edge), shrunk by a margin by
lowering every c (the inward offset of a convex polygon).

A held DSP (docs/reference.md, "Long DSP") drives the DCM xi to a rest point r with the
CoP p = xi + k (xi - r), k = 1 when it fits. Clamping p per axis (a box) or to the nearest
point of the polygon would turn the DCM's path: from a DCM near the diagonal front edge
the nearest feasible CoP slows the robot but pushes it sideways. Here the CoP stays on the
ray from xi away from r (``held_cop``): p = xi + k (xi - r) with the largest k <= 1 that
stays inside, so the DCM always moves straight toward r, only slower when the polygon is
short on that side.
"""

from __future__ import annotations

import math

Point = tuple[float, float]
HalfPlanes = list[tuple[float, float, float]]  # (n_x, n_y, c): n . p <= c inside


def foot_yaw(quat) -> float:
    """Heading of a foot from its quaternion (w, x, y, z)."""
    w, x, y, z = (float(q) for q in quat)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def foot_points(centre: Point, yaw: float, half_length: float) -> tuple[Point, Point]:
    """(heel, toe) of a line foot whose centre is the toe-heel midpoint."""
    ux, uy = math.cos(yaw), math.sin(yaw)
    cx, cy = centre
    heel = (cx - half_length * ux, cy - half_length * uy)
    return heel, (cx + half_length * ux, cy + half_length * uy)


def hull(points: list[Point]) -> list[Point]:
    """Convex hull, counter-clockwise (Andrew's monotone chain); collinear points dropped."""
    pts = sorted(set(points))
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[Point] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-12:
            lower.pop()
        lower.append(p)
    upper: list[Point] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-12:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def half_planes(poly: list[Point], margin: float = 0.0) -> HalfPlanes:
    """The counter-clockwise convex polygon ``poly`` as half-planes, shrunk by ``margin``."""
    out: HalfPlanes = []
    n = len(poly)
    for i in range(n):
        (ax, ay), (bx, by) = poly[i], poly[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        length = math.hypot(ex, ey)
        if length < 1e-12:
            continue
        nx, ny = ey / length, -ex / length  # outward for a counter-clockwise polygon
        out.append((nx, ny, nx * ax + ny * ay - margin))
    return out


def inside(hp: HalfPlanes, p: Point, eps: float = 1e-12) -> bool:
    return all(nx * p[0] + ny * p[1] <= c + eps for nx, ny, c in hp)


def ray_exit(hp: HalfPlanes, origin: Point, direction: Point) -> float:
    """The largest t >= 0 with origin + t direction inside (origin inside; inf if never)."""
    t = math.inf
    for nx, ny, c in hp:
        nd = nx * direction[0] + ny * direction[1]
        if nd > 1e-15:
            t = min(t, max(0.0, (c - nx * origin[0] - ny * origin[1]) / nd))
    return t


def centroid(poly: list[Point]) -> Point:
    n = len(poly)
    return sum(p[0] for p in poly) / n, sum(p[1] for p in poly) / n


def clamp_toward(hp: HalfPlanes, centre: Point, p: Point) -> Point:
    """``p`` if inside, else the point where the segment from ``centre`` (inside) to ``p``
    leaves the polygon."""
    if inside(hp, p):
        return p
    d = (p[0] - centre[0], p[1] - centre[1])
    t = min(1.0, ray_exit(hp, centre, d))
    return centre[0] + t * d[0], centre[1] + t * d[1]


def x_range(hp: HalfPlanes, y: float) -> tuple[float, float] | None:
    """The polygon's cross-section at ``y``: (x_min, x_max), or None if the line misses it."""
    lo, hi = -math.inf, math.inf
    for nx, ny, c in hp:
        rhs = c - ny * y
        if nx > 1e-12:
            hi = min(hi, rhs / nx)
        elif nx < -1e-12:
            lo = max(lo, rhs / nx)
        elif rhs < -1e-12:
            return None
    return (lo, hi) if lo <= hi + 1e-12 else None


def offset_vertices(hp: HalfPlanes) -> list[Point]:
    """Vertices of the polygon ``hp`` (half-planes of consecutive edges, as half_planes
    makes them): each the intersection of two neighbouring edge lines. Exact for an inward
    offset smaller than the polygon (no edge vanishes), which the caller checks."""
    out: list[Point] = []
    n = len(hp)
    for i in range(n):
        (a1, b1, c1), (a2, b2, c2) = hp[i - 1], hp[i]
        det = a1 * b2 - a2 * b1
        if abs(det) < 1e-12:
            continue
        out.append(((c1 * b2 - c2 * b1) / det, (a1 * c2 - a2 * c1) / det))
    return out


class SupportPolygon:
    """The double support of two line feet: the raw hull and the hull shrunk by ``margin``
    (``band``: see held_cop)."""

    def __init__(self, feet: list[tuple[Point, Point]], margin: float, band: float = 0.0) -> None:
        self.band = band
        self.vertices = hull([p for foot in feet for p in foot])
        self.ok = len(self.vertices) >= 3
        self.raw = half_planes(self.vertices)
        self.shrunk = half_planes(self.vertices, margin)
        self.centre = centroid(self.vertices) if self.vertices else (0.0, 0.0)
        if self.ok and not inside(self.shrunk, self.centre):  # margin wider than the feet
            self.shrunk = half_planes(self.vertices, 0.0)
        ys = [p[1] for p in offset_vertices(self.shrunk)] if self.ok else [0.0]
        self.y_extent = (min(ys), max(ys))  # lateral extent of the shrunk polygon

    def rest(self, r: Point) -> Point:
        """A rest point kept inside the shrunk polygon (toward its centre)."""
        return clamp_toward(self.shrunk, self.centre, r)

    def lateral_first_cop(self, xi: Point, rest: Point, raw: bool = False) -> Point:
        """The CoP of the per-plane law p = 2 xi - rest, lateral first: p_y clamped to the
        polygon's lateral extent, then p_x to the polygon's cross-section at that p_y
        (shrunk polygon; the raw one where the shrunk one has no section)."""
        lo, hi = self.y_extent
        py = min(max(2.0 * xi[1] - rest[1], lo), hi)
        sec = (None if raw else x_range(self.shrunk, py)) or x_range(self.raw, py)
        sec = sec or (xi[0], xi[0])
        px = min(max(2.0 * xi[0] - rest[0], sec[0]), sec[1])
        return px, py

    def held_cop(self, xi: Point, rest: Point) -> Point:
        """The held DSP's CoP: p = xi + k (xi - rest), the largest k <= 1 inside the shrunk
        polygon (the raw one if xi is already outside the shrunk; with ``band`` > 0 at
        least that share of the raw polygon's k, so a DCM on the shrunk edge does not stop
        there); a DCM outside the raw polygon is held where it is (p = xi: no CoP of the
        feet can bring it back)."""
        d = (xi[0] - rest[0], xi[1] - rest[1])
        if inside(self.shrunk, xi):
            k = ray_exit(self.shrunk, xi, d)
            if self.band > 0.0:  # into the margin, part of the way to the raw edge
                k = max(k, self.band * ray_exit(self.raw, xi, d))
        elif inside(self.raw, xi):
            k = ray_exit(self.raw, xi, d)
        else:
            k = 0.0
        k = min(1.0, k)
        return xi[0] + k * d[0], xi[1] + k * d[1]
