"""Voronoi mass and centroid (eqs. 2, 6, 7) and u_nom (eq. 8)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.coverage import cell_mass_centroid, column_runs, u_nom
from controllers.geometry import GridLayout

SQUARE = GridLayout(0.0, 0.0, 0.1, 300, 300)  # [0, 30] x [0, 30]


def test_two_defenders_split_a_uniform_square() -> None:
    # bisector x = 15 lies on cell edges: left cells x in [0, 15], right [15, 30]
    mass, cent = cell_mass_centroid(SQUARE, np.ones(SQUARE.shape), np.array([[10.0, 15.0],
                                                                             [20.0, 15.0]]))
    np.testing.assert_allclose(mass, [450.0, 450.0], rtol=1e-12)
    np.testing.assert_allclose(cent, [[7.5, 15.0], [22.5, 15.0]], atol=1e-9)


def test_four_quadrants_of_a_uniform_square() -> None:
    # bisectors x = 15 and y = 15 (cell edges); each quadrant is 15 x 15 m
    x = np.array([[7.5, 7.5], [22.5, 7.5], [7.5, 22.5], [22.5, 22.5]])
    mass, cent = cell_mass_centroid(SQUARE, np.ones(SQUARE.shape), x)
    np.testing.assert_allclose(mass, 225.0, rtol=1e-12)
    np.testing.assert_allclose(cent, x, atol=1e-9)


def test_density_on_a_rectangle_gives_its_centre() -> None:
    phi = np.zeros(SQUARE.shape)
    phi[30:90, 20:40] = 2.5  # y in [3, 9], x in [2, 4]
    mass, cent = cell_mass_centroid(SQUARE, phi, np.array([[3.0, 5.0], [28.0, 28.0]]))
    np.testing.assert_allclose(mass, [2.5 * 6 * 2, 0.0], rtol=1e-12)
    np.testing.assert_allclose(cent[0], [3.0, 6.0], atol=1e-9)
    # zero-mass cell: centroid = the defender itself, so u_nom = 0
    np.testing.assert_array_equal(cent[1], [28.0, 28.0])
    np.testing.assert_array_equal(u_nom(np.array([[28.0, 28.0]]), cent[1:], 1.0), [[0.0, 0.0]])


def test_density_linear_in_x_on_one_cell() -> None:
    # phi = x on [0, 30]^2, one defender: cent_x = int x^2 / int x = 20; the midpoint rule sums
    # x^2 to int x^2 - L h^2 / 12, so cent_x = 20 - h^2 / (12 * 15); cent_y = 15
    phi = np.tile(SQUARE.xs, (SQUARE.ny, 1))
    mass, cent = cell_mass_centroid(SQUARE, phi, np.array([[3.0, 3.0]]))
    assert mass[0] == pytest.approx(30 * 30**2 / 2, rel=1e-12)
    assert cent[0, 0] == pytest.approx(20.0 - 0.01 / 12 / 15, rel=1e-11)
    assert cent[0, 1] == pytest.approx(15.0, rel=1e-11)


def test_coincident_defenders_tie_to_the_lowest_index() -> None:
    x = np.array([[10.0, 10.0], [10.0, 10.0], [20.0, 20.0]])
    mass, cent = cell_mass_centroid(SQUARE, np.ones(SQUARE.shape), x)
    assert mass[1] == 0.0 and mass[0] > 0 and mass.sum() == pytest.approx(900.0)
    np.testing.assert_array_equal(cent[1], x[1])
    assert np.all(np.isfinite(cent))


def test_u_nom_is_eq_8() -> None:
    x = np.array([[1.0, 2.0], [3.0, -1.0]])
    cent = np.array([[2.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(u_nom(x, cent, 2.0), [[2.0, -4.0], [0.0, 10.0]])


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="defenders"):
        cell_mass_centroid(SQUARE, np.ones(SQUARE.shape), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="defenders"):
        cell_mass_centroid(SQUARE, np.ones(SQUARE.shape), np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="phi"):
        cell_mass_centroid(SQUARE, np.ones((3, 3)), np.zeros((1, 2)))


SMALL = GridLayout(-1.0, 0.5, 0.5, 37, 29)  # cells x in [-1, 17.5], y in [0.5, 15]

coords = st.tuples(st.floats(-8.0, 25.0), st.floats(-6.0, 22.0))


def _brute(lay: GridLayout, phi: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2 cell by cell: nearest defender, lowest index on ties."""
    q = lay.points()
    owner = np.argmin(((q[:, None, :] - x[None]) ** 2).sum(-1), axis=1)
    w = phi.ravel()
    mass = np.bincount(owner, w, minlength=len(x))
    cent = x.copy()
    for i in np.flatnonzero(mass > 0):
        cent[i] = (w[owner == i, None] * q[owner == i]).sum(0) / mass[i]
    return mass * lay.cell_area, cent


@settings(max_examples=60, deadline=None)
@given(st.lists(coords, min_size=1, max_size=7), st.integers(0, 2**31 - 1))
def test_matches_cell_by_cell_and_conserves_mass(pts: list, seed: int) -> None:
    # a non-dyadic nudge keeps cell centres off the bisectors (ties are measure-zero cases)
    x = np.array(pts) + np.pi * 1e-5 * np.arange(1, 2 * len(pts) + 1).reshape(-1, 2)
    rng = np.random.default_rng(seed)
    phi = rng.exponential(size=SMALL.shape) * (rng.random(SMALL.shape) < 0.8)
    mass, cent = cell_mass_centroid(SMALL, phi, x)
    assert mass.sum() == pytest.approx(phi.sum() * SMALL.cell_area, rel=1e-12)
    assert np.all(mass >= 0)
    ref_mass, ref_cent = _brute(SMALL, phi, x)
    np.testing.assert_allclose(mass, ref_mass, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cent, ref_cent, rtol=1e-9, atol=1e-9)
    # permuting the defenders permutes the cells
    perm = rng.permutation(len(x))
    m2, c2 = cell_mass_centroid(SMALL, phi, x[perm])
    np.testing.assert_allclose(m2, mass[perm], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(c2, cent[perm], rtol=1e-9, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(coords, min_size=1, max_size=7))
def test_runs_partition_every_column_even_with_ties(pts: list) -> None:
    # integer and repeated positions put cell centres exactly on bisectors
    x = np.round(np.array(pts) * 2) / 2
    a, b = column_runs(SMALL, x)
    assert np.all(a <= b) and np.all((b - a).sum(axis=0) == SMALL.ny)
    mass, cent = cell_mass_centroid(SMALL, np.ones(SMALL.shape), x)
    assert mass.sum() == pytest.approx(SMALL.nx * SMALL.ny * SMALL.cell_area, rel=1e-12)
    assert np.all(np.isfinite(cent))
    # a centroid of a cell with mass lies inside the grid
    lo, hi = (SMALL.x0, SMALL.y0), (SMALL.extent[1], SMALL.extent[3])
    has = mass > 0
    assert np.all(cent[has] >= np.array(lo) - 1e-9) and np.all(cent[has] <= np.array(hi) + 1e-9)
