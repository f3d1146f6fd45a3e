"""The held DSP's support polygon (services/reference/support.py) against hand-derived values.

Two straight line feet (yaw 0, toe and heel 0.075 m from the centre): A at (0.2, 0.1),
B at (0, -0.1). Hull: (-0.075, -0.1), (0.075, -0.1), (0.275, 0.1), (0.125, 0.1). Its
front edge runs from B's toe to A's toe, x = 0.175 + y; the rear edge from B's heel to
A's heel, x = 0.025 + y. Shrunk by m, a 45 degree edge moves by m sqrt(2) in x.
"""

from __future__ import annotations

import math

import pytest

from services.reference.support import (
    SupportPolygon,
    foot_points,
    foot_yaw,
    half_planes,
    hull,
    inside,
    ray_exit,
    x_range,
)

M = 0.02
FRONT_0 = 0.175 - M * math.sqrt(2.0)  # shrunk front edge at y = 0


def _poly(margin: float = M) -> SupportPolygon:
    return SupportPolygon(
        [foot_points((0.2, 0.1), 0.0, 0.075), foot_points((0.0, -0.1), 0.0, 0.075)], margin
    )


def test_foot_points_and_yaw():
    heel, toe = foot_points((1.0, 2.0), math.pi / 2, 0.075)
    assert heel == pytest.approx((1.0, 1.925))
    assert toe == pytest.approx((1.0, 2.075))
    assert foot_yaw((math.cos(0.15), 0.0, 0.0, math.sin(0.15))) == pytest.approx(0.3)
    assert foot_yaw((1.0, 0.0, 0.0, 0.0)) == 0.0


def test_hull_of_two_line_feet():
    v = _poly().vertices
    flat = [c for pt in v for c in pt]
    assert flat == pytest.approx([-0.075, -0.1, 0.075, -0.1, 0.275, 0.1, 0.125, 0.1])
    # feet in one line: no area, the caller falls back to the box
    assert len(hull([(0.0, 0.0), (0.1, 0.0), (0.2, 0.0), (0.3, 0.0)])) == 2
    assert not SupportPolygon([((0, 0), (0.1, 0)), ((0.2, 0), (0.3, 0))], M).ok


def test_cross_sections_raw_and_shrunk():
    p = _poly()
    assert x_range(p.raw, 0.0) == pytest.approx((0.025, 0.175))
    assert x_range(p.raw, 0.08) == pytest.approx((0.105, 0.255))
    assert x_range(p.shrunk, 0.0) == pytest.approx((0.025 + M * math.sqrt(2.0), FRONT_0))
    assert x_range(p.raw, 0.11) is None  # beyond the feet
    assert x_range(p.shrunk, 0.09) is None  # inside the raw feet, not the margin
    # the shrunk polygon's vertices: the foot lines move in by m, the diagonals by m sqrt 2
    assert p.y_extent == pytest.approx((-0.1 + M, 0.1 - M))


def test_ray_exit_and_inside():
    hp = half_planes([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)], 0.1)
    assert ray_exit(hp, (0.5, 0.5), (1.0, 0.0)) == pytest.approx(0.4)
    assert ray_exit(hp, (0.5, 0.5), (1.0, 1.0)) == pytest.approx(0.4)
    assert inside(hp, (0.85, 0.5)) and not inside(hp, (0.95, 0.5))


def test_held_cop_full_gain_inside():
    # xi well inside: p = 2 xi - rest, k = 1
    assert _poly().held_cop((0.08, 0.0), (0.06, 0.01)) == pytest.approx((0.10, -0.01))


def test_held_cop_clipped_on_the_ray():
    # 2 xi - rest = (0.15, 0) is past the shrunk front edge: p stops on it, on the ray
    # from xi away from the rest point (k = (FRONT_0 - 0.1) / 0.05), the lateral CoP kept
    p = _poly().held_cop((0.1, 0.0), (0.05, 0.0))
    assert p == pytest.approx((FRONT_0, 0.0))
    # diagonal: the ray (1, 1) from (0.1, -0.02) meets the shrunk edge x = y + FRONT_0
    # only at infinity (parallel), the shrunk top y = 0.08 at k = 0.1 / 0.02 = 5 -> k = 1
    assert _poly().held_cop((0.1, -0.02), (0.09, -0.03)) == pytest.approx((0.11, -0.01))


def test_held_cop_in_the_margin_and_outside():
    # xi between the shrunk and the raw front edge: clipped on the raw edge
    assert _poly().held_cop((0.16, 0.0), (0.1, 0.0)) == pytest.approx((0.175, 0.0))
    # xi beyond the feet: held where it is
    assert _poly().held_cop((0.2, 0.0), (0.1, 0.0)) == pytest.approx((0.2, 0.0))


def test_rest_point_moved_into_the_polygon():
    p = _poly()
    assert p.centre == pytest.approx((0.1, 0.0))
    assert p.rest((0.25, 0.0)) == pytest.approx((FRONT_0, 0.0))
    assert p.rest((0.12, 0.05)) == pytest.approx((0.12, 0.05))


def test_lateral_first_cop():
    p = _poly()
    # p_y = 2 * 0.05 - 0 = 0.1 -> the shrunk lateral extent 0.08; p_x = 0.3 -> the raw
    # section at y = 0.08, [0.105, 0.255]
    assert p.lateral_first_cop((0.2, 0.05), (0.1, 0.0), raw=True) == pytest.approx((0.255, 0.08))
    # shrunk section at y = 0.0: [0.025 + m sqrt 2, FRONT_0]
    assert p.lateral_first_cop((0.1, 0.0), (0.0, 0.0)) == pytest.approx((FRONT_0, 0.0))


def test_held_cop_band_lets_a_dcm_on_the_shrunk_edge_move_on():
    # xi on the shrunk front edge, the rest point behind it: no room in the shrunk polygon
    # (k = 0, the DCM would stop there); with band 0.5 the CoP goes half way to the raw edge
    xi, rest = (FRONT_0, 0.0), (0.1, 0.0)
    assert _poly().held_cop(xi, rest) == pytest.approx(xi)
    banded = SupportPolygon(
        [foot_points((0.2, 0.1), 0.0, 0.075), foot_points((0.0, -0.1), 0.0, 0.075)], M, 0.5
    )
    assert banded.held_cop(xi, rest) == pytest.approx((0.175 - M * math.sqrt(2.0) / 2, 0.0))
