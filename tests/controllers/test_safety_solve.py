"""The safety QP's solvers (controllers.safety_solve) against hand-solved problems, the KKT
conditions written out here, and each other (piqp's own API, qpsolvers)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from controllers import safety_solve as ss

INF = np.inf


def one_row(w: float, b: float = 3.0, un: float = 2.0):
    return np.array([[1.0]]), np.array([b]), np.array([w]), np.array([un])


@pytest.mark.parametrize(("w", "expected"), [
    (2.0, 3.0),   # min ½(u−2)² + 2 s + ½ s², s ≥ 3 − u: the kink u = 3 (u − 2 = 1 ≤ w)
    (0.5, 2.75),  # w too small: (u − 2) = 0.5 + (3 − u) → u = 2.75, the row keeps slack 0.25
    (INF, 3.0),   # hard
])
def test_one_row_by_hand(w, expected):
    A, b, wv, un = one_row(w)
    none = np.zeros(1, dtype=bool)
    for E0 in (none, ~none):
        got = ss.active_set(A, b, wv, 1.0, un, E0, none)
        assert got is not None and got[0][0] == pytest.approx(expected, abs=1e-12)
    assert ss.solve_piqp(A, b, wv, 1.0, un)[0] == pytest.approx(expected, abs=1e-6)
    assert ss.solve_qpsolvers(A, b, wv, 1.0, un)[0] == pytest.approx(expected, abs=1e-6)
    assert ss.kkt_residual(A, b, wv, 1.0, un, np.array([expected])) < 1e-12
    assert ss.kkt_residual(A, b, wv, 1.0, un, np.array([expected + 0.1])) > 0.05
    assert ss.kkt_residual(A, b, wv, 1.0, un, np.array([expected - 0.1])) > 0.05


def test_the_solution_sets_by_hand():
    """u ∈ R², rows u₀ ≥ 1 (soft, w = 10) and −u₀ − u₁ ≥ −1 (hard), u_nom = (0, 2): the hard
    row and the soft one both bind at u = (1, 0) with multipliers λ_hard = 2 and λ_soft = 3,
    from u − u_nom = λ_soft (1, 0) + λ_hard (−1, −1)."""
    A = np.array([[1.0, 0.0], [-1.0, -1.0]])
    b, w, un = np.array([1.0, -1.0]), np.array([10.0, INF]), np.array([0.0, 2.0])
    u, E, V = ss.active_set(A, b, w, 1.0, un, np.zeros(2, bool), np.zeros(2, bool))
    np.testing.assert_allclose(u, [1.0, 0.0], atol=1e-12)
    assert E.tolist() == [True, True] and not V.any()
    # with w = 2 < λ_soft = 3 the soft row gives: u − u_nom = (2 + r)(1, 0) + λ (−1, −1) with
    # u₀ + u₁ = 1 and r = 1 − u₀: u₀ = 2 + 1 − u₀ − λ, u₁ − 2 = −λ → u₀ = 1 − u₁ = λ − 1 …
    w2 = np.array([2.0, INF])
    u2, E2, V2 = ss.active_set(A, b, w2, 1.0, un, np.zeros(2, bool), np.zeros(2, bool))
    lam = 2.0 - u2[1]
    r = 1.0 - u2[0]
    assert r > 0 and V2.tolist() == [True, False] and E2.tolist() == [False, True]
    np.testing.assert_allclose(u2 - un, (2.0 + r) * A[0] + lam * A[1], atol=1e-12)
    assert u2.sum() == pytest.approx(1.0, abs=1e-12) and lam > 0


def kkt_holds(A, b, w, rho, un, u, tol=1e-7) -> bool:
    """The KKT conditions, written out: λ from the residuals, the rest by least squares."""
    r = b - A @ u
    at = np.abs(r) <= tol
    over = r > tol
    if np.any(over & ~np.isfinite(w)):
        return False
    lam = np.zeros(len(b))
    lam[over] = w[over] + rho * r[over]
    rest = u - un - A.T @ lam
    if at.any():
        sol, *_ = np.linalg.lstsq(A[at].T, rest, rcond=None)
        lam[at] = sol
        rest = rest - A[at].T @ sol
    return bool(np.all(np.abs(rest) <= 1e-6) and np.all(lam[at] >= -1e-6)
                and np.all(lam[at] <= w[at] + 1e-6))


def random_problem(seed: int, p: int, k: int):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, p))
    A /= np.linalg.norm(A, axis=1)[:, None]
    b = rng.normal(0.0, 1.5, k)
    w = np.where(rng.random(k) < 0.3, INF, rng.choice([0.5, 3.0, 30.0], k))
    w[b > 0.5] = np.where(np.isinf(w[b > 0.5]), 5.0, w[b > 0.5])  # hard rows stay feasible
    un = rng.normal(0.0, 2.0, p)
    return A, b, w, un


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), p=st.integers(1, 6), k=st.integers(1, 12),
       warm=st.integers(0, 2))
@example(seed=856, p=4, k=11, warm=1)  # piqp's point off by 7e-5 (KKT residual 3e-4)
def test_active_set_meets_kkt_and_agrees_with_piqp(seed, p, k, warm):
    """Whenever the active-set solve returns (from no guess, the right guess or a random one),
    its point meets the KKT conditions, and piqp's own API finds the same point wherever piqp
    reached its usual accuracy (KKT residual < 1e-4; an interior point with eps 1e-9 does not
    always: seed 856, where the active set's point has a residual of 1e-14, the reason the
    filter polishes piqp's point)."""
    A, b, w, un = random_problem(seed, p, k)
    ref = ss.solve_piqp(A, b, w, 1.0, un)
    if ref is None:  # hard rows infeasible together: no optimum to compare
        return
    r = b - A @ ref
    guesses = [np.zeros(k, bool), np.abs(r) < 1e-6,
               np.random.default_rng(seed + 1).random(k) < 0.5]
    E0 = guesses[warm]
    V0 = (r > 1e-6) if warm == 1 else np.zeros(k, bool)
    got = ss.active_set(A, b, w, 1.0, un, E0, V0, max_iter=20)
    if warm == 1:
        assert got is not None  # from the optimum's own sets: one iteration
    if got is not None:
        u = got[0]
        assert kkt_holds(A, b, w, 1.0, un, u)
        assert ss.kkt_residual(A, b, w, 1.0, un, u) < 1e-7
        if ss.kkt_residual(A, b, w, 1.0, un, ref, at_tol=1e-5) < 1e-4:  # piqp's usual accuracy
            np.testing.assert_allclose(u, ref, atol=1e-5)


def test_slack_form_is_the_qp():
    """The explicit-slack matrices: P = diag(1, …, ρ, …), c = (−u_nom, w_soft), G = [−A | −S]
    with S selecting the soft rows, h = −b, slacks ≥ 0, u free."""
    A = np.array([[1.0, 2.0], [0.0, -1.0], [3.0, 0.0]])
    b, w, un = np.array([1.0, 2.0, 3.0]), np.array([5.0, INF, 7.0]), np.array([0.5, -0.5])
    P, c, G, h, xl, xu = ss.slack_form(A, b, w, 2.0, un)
    np.testing.assert_array_equal(P.toarray(), np.diag([1.0, 1.0, 2.0, 2.0]))
    np.testing.assert_array_equal(c, [-0.5, 0.5, 5.0, 7.0])
    np.testing.assert_array_equal(G.toarray(), [[-1, -2, -1, 0], [0, 1, 0, 0], [-3, 0, 0, -1]])
    np.testing.assert_array_equal(h, -b)
    np.testing.assert_array_equal(xl, [-INF, -INF, 0.0, 0.0])
    assert np.all(np.isposinf(xu))


def test_independent_keeps_rows_in_priority_order():
    A = np.array([[1.0, 0.0], [2.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    assert ss.independent(A, np.array([1, 0, 3, 2])).tolist() == [1, 3]
    assert ss.independent(A, np.array([0, 2, 3])).tolist() == [0, 2]
    assert ss.independent(A, np.array([], dtype=np.intp)).tolist() == []
