"""DensityGeometry (house Y, the mapping rule) and GridLayout."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.geometry import (
    DensityGeometry,
    GridLayout,
    paper_outline,
    points_in_polygon,
    rounded_rectangle,
)
from controllers.params import Params


def test_paper_geometry_is_the_papers_numbers_exactly() -> None:
    g = DensityGeometry.paper()
    assert g.goal == (6.0, 15.0) and g.scale == 1.0 and g.half_x == 30.0
    assert g.house_centre == (5.0, 15.0) and g.house_radius == 15.0
    assert g.distance_radius == 25.0 and g.goal_offset == 1.0
    assert g.alg3_x == 10.0 and g.alg3_y == 15.0
    assert g.blue_box == (14.945, 21.960, 10.0, 20.0)
    # y >= -x + 20  <=>  x + y - 20 >= 0 ;  y <= x + 10  <=>  x - y + 10 >= 0
    assert g.house_lines == ((1.0, 1.0, -20.0), (1.0, -1.0, 10.0))
    assert DensityGeometry.mapped((6.0, 15.0), 30.0) == g


@pytest.mark.parametrize(
    ("point", "inside"),
    [
        ((6.0, 15.0), True),  # the goal point
        ((5.0, 15.0), True),  # the wedge apex (and circle centre)
        ((4.9, 15.0), False),  # behind the apex
        ((20.0, 15.0), True),  # on the circle, on the wedge axis
        ((20.01, 15.0), False),  # just outside the circle
        ((10.0, 10.0), True),  # on y = -x + 20
        ((10.0, 9.99), False),  # just below it
        ((10.0, 20.0), True),  # on y = x + 10
        ((10.0, 20.01), False),  # just above it
        ((15.0, 15.0), True),
        ((5.0 + 7.5 * 2**0.5, 15.0 - 7.5 * 2**0.5 + 1e-9), True),  # circle meets line 1
        ((25.0, 15.0), False),
    ],
)
def test_house_membership_on_and_off_each_boundary(point: tuple[float, float],
                                                   inside: bool) -> None:
    assert bool(DensityGeometry.paper().in_house(np.array([point]))[0]) is inside


def test_house_is_a_quarter_disc_opening_away_from_the_goal_line() -> None:
    g = DensityGeometry.paper()
    rng = np.random.default_rng(0)
    q = rng.uniform([-12, -2], [22, 32], size=(20000, 2))
    r = np.hypot(q[:, 0] - 5, q[:, 1] - 15)
    angle = np.degrees(np.arctan2(q[:, 1] - 15, q[:, 0] - 5))
    expected = (r <= 15) & (np.abs(angle) <= 45)
    assert np.array_equal(g.in_house(q), expected)


def test_blue_box_is_closed() -> None:
    g = DensityGeometry.paper()
    pts = np.array([[14.945, 10.0], [21.96, 20.0], [18.0, 15.0], [14.94, 15.0], [18.0, 20.01]])
    assert g.in_blue_box(pts).tolist() == [True, True, True, False, False]


def test_mapping_is_the_documented_similarity() -> None:
    goal, half = (6.096, 12.954), 30.48  # NHL-like: 2 m off the goal line, 85 ft wide
    g = DensityGeometry.mapped(goal, half)
    s = (30.48 - 6.096) / 24.0
    assert g.scale == pytest.approx(s)

    def m(q: tuple[float, float]) -> tuple[float, float]:
        return (goal[0] + s * (q[0] - 6.0), goal[1] + s * (q[1] - 15.0))

    assert g.house_centre == pytest.approx(m((5.0, 15.0)))
    assert g.house_radius == pytest.approx(15 * s) and g.distance_radius == pytest.approx(25 * s)
    assert g.goal_offset == pytest.approx(s)
    assert g.alg3_x == pytest.approx(m((10.0, 0.0))[0]) and g.alg3_y == pytest.approx(goal[1])
    lo, hi = m((14.945, 10.0)), m((21.96, 20.0))
    assert g.blue_box == pytest.approx((lo[0], hi[0], lo[1], hi[1]))
    assert g.variance(15.0) == pytest.approx(15.0 * s * s)
    # membership is preserved by the mapping
    rng = np.random.default_rng(1)
    qp = rng.uniform([0, 0], [25, 30], size=(5000, 2))
    qr = np.column_stack([goal[0] + s * (qp[:, 0] - 6), goal[1] + s * (qp[:, 1] - 15)])
    paper = DensityGeometry.paper()
    assert np.array_equal(g.in_house(qr), paper.in_house(qp))


def test_mapped_uses_given_params_positions() -> None:
    g = DensityGeometry.mapped((6.0, 15.0), 30.0, Params(house_radius=10.0))
    assert g.house_radius == 10.0


@pytest.mark.parametrize(("goal", "half"), [((6.0, 15.0), 6.0), ((np.nan, 15.0), 30.0),
                                            ((6.0,), 30.0)])
def test_mapped_rejects_bad_input(goal: tuple[float, ...], half: float) -> None:
    with pytest.raises(ValueError, match="DensityGeometry.mapped"):
        DensityGeometry.mapped(goal, half)  # type: ignore[arg-type]


def test_grid_layout_cells_cover_the_box() -> None:
    lay = GridLayout.covering(0.0, 30.0, 0.0, 30.0, 0.1)
    assert lay.shape == (300, 300) and lay.cell_area == pytest.approx(0.01)
    assert lay.xs[0] == pytest.approx(0.05) and lay.xs[-1] == pytest.approx(29.95)
    assert lay.extent == pytest.approx((0.0, 30.0, 0.0, 30.0))
    odd = GridLayout.covering(0.0, 30.48, 0.0, 25.908, 0.1)
    assert odd.shape == (260, 305)
    pts = odd.points()
    assert pts.shape == (260 * 305, 2) and np.allclose(pts[306], [odd.xs[1], odd.ys[1]])


def test_points_in_polygon_matches_the_rounded_corner_and_chunks() -> None:
    poly = paper_outline()
    assert np.allclose(poly, rounded_rectangle(61.0, 30.0, 8.5))
    rng = np.random.default_rng(2)
    q = rng.uniform([0, 0], [61, 30], size=(40000, 2))  # more than one chunk of the K edges
    inside = points_in_polygon(q, poly)
    # far from the chords: inside iff within the rounded rectangle
    cx = np.clip(q[:, 0], 8.5, 61 - 8.5)
    cy = np.clip(q[:, 1], 8.5, 30 - 8.5)
    dist = np.hypot(q[:, 0] - cx, q[:, 1] - cy)
    clear = np.abs(dist - 8.5) > 0.05
    assert np.array_equal(inside[clear], (dist <= 8.5)[clear])
