"""The controller's plain-float fast paths agree exactly with the checked public functions."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import cbf, passcut
from controllers.command import Controller
from controllers.geometry import DensityGeometry
from controllers.params import Params

CTRL = Controller(Params(grid=0.5))
GEOM = DensityGeometry.paper()
coord = st.floats(-5.0, 40.0, allow_nan=False)
point = st.tuples(coord, coord)


def test_house_on_and_off_each_boundary() -> None:
    # the house Y: circle r = 15 about (5, 15) and the wedge y >= -x + 20, y <= x + 10 with
    # apex (5, 15); boundaries belong to the house
    pts = np.array([
        [20.0, 15.0], [20.0 + 1e-9, 15.0],  # on / just outside the circle
        [10.0, 10.0], [10.0 - 1e-9, 10.0],  # on / just outside the falling line
        [10.0, 20.0], [10.0 - 1e-9, 20.0],  # on / just outside the rising line
        [5.0, 15.0], [12.0, 15.0], [2.0, 15.0],  # apex, inside, behind the apex
    ])
    want = [True, False, True, False, True, False, True, True, False]
    assert CTRL._in_house(pts).tolist() == want
    assert GEOM.in_house(pts).tolist() == want


@settings(max_examples=40, deadline=None)
@given(st.lists(point, min_size=1, max_size=12))
def test_house_matches_geometry(pts: list) -> None:
    q = np.array(pts)
    np.testing.assert_array_equal(CTRL._in_house(q), GEOM.in_house(q))


@settings(max_examples=40, deadline=None)
@given(point, point, point, point, point, point, st.floats(0.1, 5.0))
def test_closed_form_filter_matches_cbf_filter(un, X, X1, X2, V1, V2, gamma) -> None:
    res = cbf.cbf_filter(np.array(un), np.array(X), np.array(X1), np.array(X2), np.array(V1),
                         np.array(V2), 0.01, gamma)
    u0, u1, hv, slack, active, failed = cbf.cbf_filter_unchecked(un, X, X1, X2, V1, V2, 0.01,
                                                                 gamma)
    assert (u0, u1) == tuple(res.u.tolist())
    assert (hv, slack, active, failed) == (res.h, res.constraint, res.active, res.failed)
    moved = (u0 + 0.5, u1 - 0.25)
    assert cbf.cbf_slack_unchecked(moved, X, X1, X2, V1, V2, 0.01, gamma) == cbf.cbf_slack(
        np.array(moved), np.array(X), np.array(X1), np.array(X2), np.array(V1), np.array(V2),
        0.01, gamma)


@settings(max_examples=40, deadline=None)
@given(point, point, point, st.lists(point, min_size=1, max_size=6))
def test_h_values_match_h(X1, X2, X, more) -> None:
    pts = [X, *more]
    got = cbf.h_values_unchecked(pts, X1, X2, 0.01)
    assert got == [cbf.h(np.array(p), np.array(X1), np.array(X2), 0.01) for p in pts]


@settings(max_examples=40, deadline=None)
@given(st.lists(point, min_size=1, max_size=6), st.lists(point, min_size=2, max_size=7),
       st.data())
def test_unchecked_pairing_matches_pair_passcut(defs: list, atts: list, data) -> None:
    x, a = np.array(defs), np.array(atts)
    pu = data.draw(st.integers(0, len(a) - 1))
    din, ain = GEOM.in_house(x), GEOM.in_house(a)
    goal = np.array(GEOM.goal)
    assert passcut.pair_passcut_unchecked(x, a, pu, din, ain, goal, 0.01) == (
        passcut.pair_passcut(x, a, pu, din, ain, goal, 0.01))
