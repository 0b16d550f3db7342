"""The safety QP's solver and row containers on small cases solved by hand: the KKT residual of
empty problems, the active set's Goldfarb–Idnani swap, pair rows written with the higher-numbered
defender first, the row keys against the polygon edges' keys, and the empty row stack."""

from __future__ import annotations

import numpy as np

from controllers import safety_rows as sr
from controllers import safety_solve as ss
from controllers.cbf import _APOTHEM, _NORMALS
from controllers.safety_rows import Kind


def test_kkt_residual_without_rows_is_the_distance_to_the_nominal_command():
    # no rows: the optimum is u = u_nom, and the residual is the stationarity error |u − u_nom|
    A, b, w = np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    un = np.array([1.0, -2.0])
    assert ss.kkt_residual(A, b, w, 1.0, un, un) == 0.0
    assert ss.kkt_residual(A, b, w, 1.0, un, un + [0.0, 0.25]) == 0.25


def test_kkt_residual_without_variables_is_the_worst_hard_violation():
    # no command at all: the rows are 0 ≥ b; a hard row with b > 0 is violated by b, the others
    # hold and stationarity is empty (0)
    A = np.zeros((2, 0))
    none = np.zeros(0)
    assert ss.kkt_residual(A, np.array([-1.0, -2.0]), np.full(2, np.inf), 1.0, none, none) == 0.0
    assert ss.kkt_residual(A, np.array([-1.0, 0.5]), np.full(2, np.inf), 1.0, none, none) == 0.5


# three hard rows in R²: r0 x − 2y ≥ 2, r1 3x ≥ −1, r2 3x + 2y ≥ 3; u_nom = (−2, 0)
SWAP_A = np.array([[1.0, -2.0], [3.0, 0.0], [3.0, 2.0]])
SWAP_B = np.array([2.0, -1.0, 3.0])
SWAP_UN = np.array([-2.0, 0.0])


def test_the_swap_rows_solved_by_hand():
    # the optimum has r0 and r2 active: x − 2y = 2, 3x + 2y = 3 → u = (5/4, −3/8), and
    # u − u_nom = (13/4, −3/8) = λ0 (1, −2) + λ2 (3, 2) with λ0 = 61/64, λ2 = 49/64 (both ≥ 0);
    # r1 holds strictly (15/4 > −1)
    u = np.array([1.25, -0.375])
    lam0, lam2 = 61 / 64, 49 / 64
    np.testing.assert_allclose(u - SWAP_UN, lam0 * SWAP_A[0] + lam2 * SWAP_A[2], atol=1e-15)
    np.testing.assert_allclose(SWAP_A @ u - SWAP_B, [0.0, 4.75, 0.0], atol=1e-15)
    assert ss.kkt_residual(SWAP_A, SWAP_B, np.full(3, np.inf), 1.0, SWAP_UN, u) < 1e-12


def test_active_set_swaps_in_a_dependent_violated_row_for_the_row_whose_multiplier_hits_zero():
    # from the guess {r0, r1}: the vertex u = (−1/3, −7/6) with multipliers (7/12, 13/36) > 0
    # violates r2, which depends on r0 and r1: a2 = −1·a0 + 4/3·a1. Only r1's coefficient is
    # positive, so r1's multiplier reaches zero as r2's grows: r1 leaves, r2 enters, and the
    # second iteration is the optimum. Dropping r0 instead, or not adding r2, needs more.
    w = np.full(3, np.inf)
    E0 = np.array([True, True, False])
    V0 = np.zeros(3, dtype=bool)
    assert ss.active_set(SWAP_A, SWAP_B, w, 1.0, SWAP_UN, E0, V0, max_iter=1) is None
    got = ss.active_set(SWAP_A, SWAP_B, w, 1.0, SWAP_UN, E0, V0, max_iter=2)
    assert got is not None
    u, E, V = got
    np.testing.assert_allclose(u, [1.25, -0.375], atol=1e-12)
    assert E.tolist() == [True, False, True] and not V.any()


def _pair_row_lower_second() -> sr.Rows:
    # one defender–defender row written with defender 1 first and defender 0 second:
    # (1, 0)·u₁ + (0, 1)·u₀ ≥ 0.5
    return sr.Rows(np.array([1]), np.array([0]), np.array([[1.0, 0.0]]),
                   np.array([[0.0, 1.0]]), np.array([0.5]), np.array([int(Kind.DEFENDERS)]),
                   np.array([-1]))


def test_a_pair_row_adds_both_defenders_whichever_comes_first():
    rows = _pair_row_lower_second()
    u = np.array([[2.0, 3.0], [5.0, 7.0]])
    np.testing.assert_allclose(rows.lhs(u), [5.0 + 3.0])
    np.testing.assert_allclose(rows.violation(np.zeros((2, 2))), [0.5])


def test_dense_qp_places_a_pair_row_whose_second_defender_is_defender_zero():
    rows = _pair_row_lower_second()
    weights = np.array([1e6, 1e6, 1e5, 1e4, 1e2])
    A, b, w, keys = ss.dense_qp(rows, np.array([0, 1]), weights, 3.0, [np.zeros(0, np.intp)] * 2)
    # stacked command (u₀x, u₀y, u₁x, u₁y): the row is u₀y + u₁x ≥ 0.5
    np.testing.assert_array_equal(A, [[0.0, 1.0, 1.0, 0.0]])
    np.testing.assert_array_equal(b, [0.5])
    np.testing.assert_array_equal(w, [1e5])
    assert len(keys) == 1


def test_row_keys_never_equal_a_polygon_edge_key():
    # board edge 0 of defender 0 (the smallest row key) against polygon edge 0 of defender 0
    # (key −1, the largest edge key): the QP must tell them apart for the warm start
    rows = sr.Rows(np.array([0]), np.array([-1]), np.array([[1.0, 0.0]]), np.zeros((1, 2)),
                   np.array([1.0]), np.array([int(Kind.BOARDS)]), np.array([0]))
    weights = np.array([1e6, 1e6, 1e5, 1e4, 1e2])
    A, b, w, keys = ss.dense_qp(rows, np.array([0]), weights, 3.0, [np.array([0])])
    assert len(keys) == 2 and keys[0] != keys[1]
    assert keys[0] >= 0 > keys[1] == -1  # CBF rows non-negative, polygon edges negative
    np.testing.assert_allclose(A[1], -_NORMALS[0])
    np.testing.assert_allclose(b[1], -3.0 * _APOTHEM)
    assert w[1] == np.inf


def test_no_row_families_stack_into_an_empty_rows():
    rows = sr.all_rows([])
    assert len(rows) == 0
    for a in (rows.i1, rows.i2, rows.kind, rows.tag):
        assert a.shape == (0,) and a.dtype == np.intp
    assert rows.a1.shape == rows.a2.shape == (0, 2)
    assert rows.keys().shape == (0,)
    assert rows.violation(np.zeros((3, 2))).shape == (0,)
