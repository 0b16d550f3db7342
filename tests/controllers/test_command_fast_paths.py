"""The controller's plain-float fast paths against references written here, not against the
checked public functions they back: eq. 30 and the house Y as formulas, the filter by its KKT
conditions, Alg. 2 by a step-by-step replay, the module-level ``command`` by hand centroids.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hand_formulas import h_hand
from hypothesis import given, settings
from hypothesis import strategies as st
from test_params_wiring_alg4 import hand_cells

from controllers import cbf, passcut
from controllers.command import Controller, State, command
from controllers.geometry import paper_outline
from controllers.params import Params

CTRL = Controller(Params(grid=0.5))
GOAL = (6.0, 15.0)
coord = st.floats(-5.0, 40.0, allow_nan=False)
point = st.tuples(coord, coord)


def in_house(x: float, y: float) -> bool:
    """Eqs. 24-26 on the paper rink: circle r = 15 about (5, 15), y >= -x + 20, y <= x + 10."""
    return (x - 5) ** 2 + (y - 15) ** 2 <= 225 and y >= -x + 20 and y <= x + 10


def test_house_on_and_off_each_boundary() -> None:
    pts = np.array([
        [20.0, 15.0], [20.0 + 1e-9, 15.0],  # on / just outside the circle
        [10.0, 10.0], [10.0 - 1e-9, 10.0],  # on / just outside the falling line
        [10.0, 20.0], [10.0 - 1e-9, 20.0],  # on / just outside the rising line
        [5.0, 15.0], [12.0, 15.0], [2.0, 15.0],  # apex, inside, behind the apex
    ])
    want = [True, False, True, False, True, False, True, True, False]
    assert [in_house(*p) for p in pts] == want
    assert CTRL._in_house(pts).tolist() == want


@settings(max_examples=40, deadline=None)
@given(st.lists(point, min_size=1, max_size=12))
def test_house_matches_the_formula(pts: list) -> None:
    assert CTRL._in_house(np.array(pts)).tolist() == [in_house(*p) for p in pts]


@settings(max_examples=40, deadline=None)
@given(point, point, point, st.lists(point, min_size=1, max_size=6),
       st.sampled_from([0.01, 0.4]))
def test_h_values_are_eq_30(X1, X2, X, more, d) -> None:
    pts = [X, *more]
    got = cbf.h_values_unchecked(pts, X1, X2, d)
    want = [h_hand(p, X1, X2, d) for p in pts]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * max(1.0, *map(abs, want)))


def _row(X, X1, X2, V1, V2, d, gamma) -> tuple[np.ndarray, float]:
    """A = dh/dX = -2 P r (P of eq. 31 built here), B from central differences in X1, X2."""
    length = math.hypot(X2[0] - X1[0], X2[1] - X1[1])
    e = np.array([X2[0] - X1[0], X2[1] - X1[1]]) / length
    n = np.array([-e[1], e[0]])
    P = np.outer(e, e) / (length / 2) ** 2 + np.outer(n, n) / (d / 2) ** 2
    r = np.array(X) - (np.array(X1) + np.array(X2)) / 2
    A = -2 * P @ r

    def grad(f, p, step=1e-6):
        p = np.array(p, dtype=float)
        return np.array([(f(p + s) - f(p - s)) / (2 * step)
                         for s in (np.array([step, 0.0]), np.array([0.0, step]))])

    g1 = grad(lambda q: h_hand(X, q, X2, d), X1)
    g2 = grad(lambda q: h_hand(X, X1, q, d), X2)
    return A, -gamma * h_hand(X, X1, X2, d) - g1 @ np.array(V1) - g2 @ np.array(V2)


box = st.floats(0.0, 20.0, allow_nan=False)
vel = st.floats(-3.0, 3.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.tuples(vel, vel), st.tuples(box, box), st.tuples(box, box), st.tuples(box, box),
       st.tuples(vel, vel), st.tuples(vel, vel), st.floats(0.1, 5.0))
def test_closed_form_filter_meets_the_kkt_conditions(un, X, X1, X2, V1, V2, gamma) -> None:
    """u = argmin |u - u_nom|^2 s.t. A.u >= B: feasible, u - u_nom = lam A with lam >= 0 and
    lam (A.u - B) = 0 (d = 0.5 m keeps the finite differences accurate)."""
    d = 0.5
    if math.hypot(X2[0] - X1[0], X2[1] - X1[1]) < 1.0:
        return  # the floored ellipse has its own rule, tested in test_cbf.py
    A, B = _row(X, X1, X2, V1, V2, d, gamma)
    norm = np.linalg.norm(A)
    if norm < 1e-6:
        return  # X at the centre: the row is void (the fallback is tested in test_cbf_filter)
    u0, u1, hv, slack, active, failed = cbf.cbf_filter_unchecked(un, X, X1, X2, V1, V2, d, gamma)
    u, u_nom = np.array([u0, u1]), np.array(un)
    a, b = A / norm, B / norm
    assert not failed and hv == pytest.approx(h_hand(X, X1, X2, d), rel=1e-9, abs=1e-9)
    assert a @ u - b >= -1e-6
    assert slack == pytest.approx(a @ u - b, abs=1e-6)
    step = u - u_nom
    lam = step @ a
    np.testing.assert_allclose(step, lam * a, atol=1e-6)
    assert lam >= -1e-9 and abs(lam * (a @ u - b)) <= 1e-6
    assert active == (a @ u_nom < b - 1e-9) or abs(a @ u_nom - b) < 1e-6


def replay_alg2(defenders, attackers, pu, d) -> list[tuple[int, int]]:
    """Alg. 2 step by step: receivers in Y other than the holder, closest to the goal first (lower
    index on a tie); each takes the free defender in Y with the largest h (lower index on a tie)."""
    receivers = sorted((i for i, a in enumerate(attackers) if in_house(*a) and i != pu),
                       key=lambda i: (math.dist(attackers[i], GOAL), i))
    free = [j for j, x in enumerate(defenders) if in_house(*x)]
    pairs = []
    for i in receivers:
        if not free:
            break
        best = max(free, key=lambda j: (h_hand(defenders[j], attackers[i], attackers[pu], d),
                                        -j))
        pairs.append((best, i))
        free.remove(best)
    return pairs


house_pt = st.tuples(st.floats(4.0, 20.0, allow_nan=False), st.floats(4.0, 26.0, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(st.lists(house_pt, min_size=1, max_size=6), st.lists(house_pt, min_size=2, max_size=7),
       st.data())
def test_unchecked_pairing_is_alg2(defs: list, atts: list, data) -> None:
    x, a = np.array(defs), np.array(atts)
    pu = data.draw(st.integers(0, len(a) - 1))
    din = np.array([in_house(*p) for p in defs], dtype=bool)
    ain = np.array([in_house(*p) for p in atts], dtype=bool)
    got = passcut.pair_passcut_unchecked(x, a, pu, din, ain, np.array(GOAL), 0.01)
    assert got == replay_alg2(defs, atts, pu, 0.01)


DEF = np.array([[8.0, 9.0], [9.0, 21.0], [16.0, 15.0], [24.0, 6.0], [24.0, 24.0]])
ATT = [(12.0, 11.0), (13.0, 20.0), (22.0, 14.0)]
VEL = [(0.5, 0.0), (0.0, -0.5), (-0.3, 0.2)]


def test_module_level_command_is_eq_8_on_hand_centroids() -> None:
    """``command`` keeps a controller per parameter set: each answer is -k (x - cent) with the
    brute-force centroids, for k = 1 and then k = 2 (a cache keyed wrongly would repeat k = 1),
    with the default outline and with the paper's passed in."""
    state = State(DEF, ATT, VEL, None)
    _, cent = hand_cells(DEF, ATT, VEL, None)
    outline = paper_outline()
    for k, poly in ((1.0, None), (2.0, None), (1.0, outline), (2.0, outline[::-1][::-1])):
        cmd = command(state, Params(grid=0.5, k=k), outline=poly)
        np.testing.assert_allclose(cmd.cent, cent, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(cmd.u_nom, k * (cent - DEF), rtol=1e-4, atol=1e-4)
