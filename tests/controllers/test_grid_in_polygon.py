"""grid_in_polygon is points_in_polygon on a grid, boolean for boolean, including the points on
edges and vertices where the even-odd rule's float comparisons decide."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.geometry import (
    GridLayout,
    grid_in_polygon,
    paper_outline,
    points_in_polygon,
    rounded_rectangle,
)


def _both(xs: np.ndarray, ys: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xx, yy = np.meshgrid(xs, ys)
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    return grid_in_polygon(xs, ys, poly), points_in_polygon(pts, poly)


def test_the_paper_rink_on_its_grid() -> None:
    lay = GridLayout.covering(-30.5, 30.5, -15.0, 15.0, 0.25)
    got, want = _both(lay.xs, lay.ys, paper_outline())
    assert got.dtype == bool and got.shape == (lay.ny * lay.nx,)
    np.testing.assert_array_equal(got, want)
    assert 0 < got.sum() < got.size


def test_hand_square() -> None:
    # the unit square: (0.5, 0.5) inside, (1.5, 0.5) and (0.5, -0.5) outside
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    got = grid_in_polygon(np.array([0.5, 1.5]), np.array([-0.5, 0.5]), sq)
    np.testing.assert_array_equal(got, [False, False, True, False])


def test_grid_points_on_vertices_and_edges() -> None:
    # a polygon whose vertices and edges pass through grid points, rows and columns
    poly = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [2.0, 2.0], [2.0, 4.0], [0.0, 4.0]])
    g = np.arange(-1.0, 5.5, 0.5)
    got, want = _both(g, g, poly)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=150, deadline=None)
@given(pts=st.lists(st.tuples(st.integers(-8, 8), st.integers(-8, 8)), min_size=3, max_size=12),
       scale=st.sampled_from([0.5, 1.0, 0.3]),
       nx=st.integers(1, 25), ny=st.integers(1, 25))
def test_random_polygons_on_random_grids(pts, scale, nx, ny) -> None:
    # integer-lattice vertices (scaled) so that many grid points fall on edges and vertices;
    # self-intersecting and degenerate polygons included: the rule is the same either way
    poly = np.array(pts, dtype=float) * scale
    xs = np.linspace(-9, 9, nx) * scale
    ys = np.linspace(-9, 9, ny) * scale
    got, want = _both(xs, ys, poly)
    np.testing.assert_array_equal(got, want)


def test_rounded_rink_off_grid() -> None:
    poly = rounded_rectangle(60.0, 26.0, 8.5)
    rng = np.random.default_rng(3)
    xs, ys = np.sort(rng.uniform(-32, 32, 200)), np.sort(rng.uniform(-14, 14, 90))
    got, want = _both(xs, ys, poly)
    np.testing.assert_array_equal(got, want)
