"""The safety filter on small frames solved by hand: a rink without goal frames, a command
between vmax and 2 vmax, the screen's pair rows at their bound, a command that breaks only the
pass cut, the warm start's counter, and the speed polygon's constraint generation."""

from __future__ import annotations

import math

import numpy as np

from controllers import cbf
from controllers.cbf import _APOTHEM, _NORMALS
from controllers.geometry import paper_outline
from controllers.params import Params
from controllers.safety import SafetyFilter, SafetyParams

NO_ATT = np.zeros((0, 2))


def plain(**kw) -> SafetyFilter:
    """The paper's rink, no goal frames."""
    return SafetyFilter(Params(), SafetyParams(**kw), paper_outline())


def test_a_rink_without_goal_frames_still_projects_onto_a_board_row():
    # defender 0.3 m from the left board (x = 0), clearance r + m_b = 0.45: the board row is
    # u_x ≥ −α (0.3 − 0.45) = 0.15, so the QP moves a resting defender to u = (0.15, 0)
    f = plain()
    x = np.array([[0.3, 15.0]])
    res = f.filter(x, NO_ATT, NO_ATT, None, np.zeros((1, 2)))
    assert res.solved and not res.failed
    np.testing.assert_allclose(res.u, [[0.15, 0.0]], atol=1e-7)


def test_a_command_between_vmax_and_twice_vmax_is_cut_to_the_speed_polygon():
    # alone mid-rink, 1.5 vmax along the normal of polygon edge 0: the nearest point of the
    # 32-gon is that edge's midpoint, vmax cos(π/32) along the same normal
    f = plain()
    vmax = f.params.vmax
    res = f.filter(np.array([[30.0, 15.0]]), NO_ATT, NO_ATT, None, 1.5 * vmax * _NORMALS[:1])
    assert res.solved and not res.failed
    np.testing.assert_allclose(res.u, vmax * _APOTHEM * _NORMALS[:1], atol=1e-7)


def test_the_screen_sees_two_resting_defenders_closer_than_their_gap():
    # gap 2r + m_d = 0.95 m; at 0.94 m apart and at rest h = 0.94² − 0.95² < 0, so ḣ + α h < 0
    f = plain()
    x = np.array([[30.0, 15.0], [30.94, 15.0]])
    assert not f.already_safe(x, NO_ATT, NO_ATT, np.zeros((2, 2)))
    assert f.already_safe(x + [[0.0, 0.0], [0.02, 0.0]], NO_ATT, NO_ATT, np.zeros((2, 2)))


def _closing_pair(excess: float, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Two defenders 2 m apart along x, closing so that their normalised pair row
    ``(e·(uᵢ − uⱼ))/√2 ≥ −α h / (2√2 d)`` is violated by ``excess · tol`` m/s."""
    d, gap = 2.0, 0.95
    h = d * d - gap * gap
    # violation = −(α h + 2 d s)/(2√2 d) with s = e·(uᵢ − uⱼ), e = (xᵢ − xⱼ)/d = (−1, 0)
    s = -(h + excess * tol * 2.0 * math.sqrt(2.0) * d) / (2.0 * d)
    x = np.array([[30.0, 15.0], [32.0, 15.0]])
    u = np.array([[-0.5 * s, 0.0], [0.5 * s, 0.0]])  # e·(u₀ − u₁) = −(−s) = s
    return x, u


def test_the_screen_flags_a_pair_row_violated_by_a_little_more_than_tol():
    tol = 1e-3
    f = plain(tol=tol)
    for excess, safe in ((1.25, False), (0.75, True)):
        x, u = _closing_pair(excess, tol)
        rows = f.rows(x, NO_ATT, NO_ATT, None, np.full(2, -1))
        pair = rows.violation(u)[rows.i2 >= 0]
        np.testing.assert_allclose(pair, [excess * tol], rtol=1e-6)
        assert f.already_safe(x, NO_ATT, NO_ATT, u) is safe


def test_a_command_breaking_only_the_pass_cut_is_projected_onto_it():
    # one defender paired with the receiver: only eq. 36's row a·u ≥ b can bind, and with its
    # weight (100) far above the needed multiplier the answer is the projection onto it:
    # u = u_nom + (b − a·u_nom) a / |a|²
    f = plain()
    x = np.array([[16.0, 15.0]])
    att = np.array([[15.0, 10.0], [16.0, 20.0]])  # holder 0, receiver 1
    vel = np.zeros((2, 2))
    prm = f.params
    ax, ay, bh, usable = cbf.cbf_row_unchecked((16.0, 15.0), (16.0, 20.0), (15.0, 10.0),
                                               (0.0, 0.0), (0.0, 0.0), prm.d, prm.alpha_gain)
    assert usable and abs(ax) > 0.1 and abs(ax + ay) > 0.1
    # a command short of the row by 0.2 whose y component, read as x, would clear it by 0.2
    uy = (bh + 0.2) / (ax + ay)
    ux = (bh - 0.2 - ay * uy) / ax
    un = np.array([[ux, uy]])
    assert math.hypot(ux, uy) < prm.vmax
    assert f.already_safe(x, att, vel, un)  # every collision row holds
    res = f.filter(x, att, vel, 0, un, target=np.array([1]))
    a = np.array([ax, ay])
    assert res.solved and not res.failed
    np.testing.assert_allclose(res.u[0], un[0] + 0.2 * a / (a @ a), atol=1e-7)


def test_a_repeated_frame_is_solved_by_the_warm_started_active_set():
    f = plain()
    x = np.array([[0.3, 15.0], [30.0, 15.0]])
    un = np.array([[-1.0, 0.5], [0.0, 0.0]])
    first = f.filter(x, NO_ATT, NO_ATT, None, un)
    assert f.stats.active_set == 0  # nothing to start from: the first frame goes to piqp
    second = f.filter(x, NO_ATT, NO_ATT, None, un)
    assert f.stats.active_set == 1 and f.stats.solves == 2
    # board row u_x ≥ 0.15 only: the projection keeps u_y
    np.testing.assert_allclose(first.u, [[0.15, 0.5], [0.0, 0.0]], atol=1e-7)
    np.testing.assert_allclose(second.u, first.u, atol=1e-9)


def _fake_solver(f: SafetyFilter, answers: list[np.ndarray]) -> list[np.ndarray]:
    """Replace the filter's QP call by one returning ``answers`` in turn (the last one after
    them); returns the list of the A matrices it was called with."""
    seen: list[np.ndarray] = []

    def call(A, b, w, u0):
        seen.append(A)
        return answers[min(len(seen), len(answers)) - 1].ravel().copy()

    f._call = call  # type: ignore[method-assign]
    return seen


def _mid_rink_movers(f: SafetyFilter, un: np.ndarray):
    x = np.column_stack([np.linspace(20.0, 40.0, len(un)), np.full(len(un), 15.0)])
    rows = f.rows(x, NO_ATT, NO_ATT, None, np.full(len(un), -1))
    return rows, np.arange(len(un))


def test_constraint_generation_uses_all_32_edges_on_its_fifth_round():
    f = plain()
    un = np.array([[1.0, 0.0]])  # below vmax / 2: no initial edges
    rows, movers = _mid_rink_movers(f, un)
    assert len(rows) == 0
    fast = np.array([[9.0, 0.0]])  # an answer that keeps breaking the speed limit
    seen = _fake_solver(f, [fast])
    out = f._generated(un, rows, movers)
    assert len(seen) == 5
    assert len(seen[-1]) == len(_NORMALS)  # the fifth round holds every edge
    assert len(seen[0]) == 0 and 0 < len(seen[1]) < len(_NORMALS)
    np.testing.assert_array_equal(out, fast)  # after five rounds the answer is returned


def test_constraint_generation_adds_edges_to_the_defender_that_broke_the_limit():
    f = plain()
    vmax = f.params.vmax
    un = np.array([[1.0, 0.0], [0.0, 1.0]])  # both slow: no initial edges
    rows, movers = _mid_rink_movers(f, un)
    over = np.array([[0.0, 0.0], [0.0, 2.0 * vmax]])  # only defender 1 too fast
    inside = np.array([[0.0, 0.0], [0.0, 0.5 * vmax]])
    seen = _fake_solver(f, [over, inside])
    f._generated(un, rows, movers)
    assert len(seen) == 2
    A = seen[1]
    assert len(A) > 0
    assert np.all(A[:, :2] == 0.0) and np.all(np.any(A[:, 2:] != 0.0, axis=1))


def test_constraint_generation_accepts_an_answer_on_the_polygon_within_its_tolerance():
    # 1e-10 relative beyond an edge is the solver's tolerance, not a violated edge
    f = plain()
    vmax = f.params.vmax
    un = np.array([[1.0, 0.0]])
    rows, movers = _mid_rink_movers(f, un)
    edge = (vmax * _APOTHEM * (1.0 + 1e-10)) * _NORMALS[:1]
    seen = _fake_solver(f, [edge])
    np.testing.assert_array_equal(f._generated(un, rows, movers), edge)
    assert len(seen) == 1


def test_a_command_at_a_board_rows_tolerance_is_kept_whichever_way_the_screen_rounds():
    # a defender 0.3 m inside board edge 0 (clearance 0.45: b = 0.15) commanded along the edge's
    # normal so that the row's slack b − n·u is tol to within a few ulps: the screen and the
    # rows may round either way, and the answer is u_nom or a move of at most about tol
    f = plain()
    tol = f.safety.tol
    n0, p0, p1 = f.normals[0], f.vertices[0], f.vertices[1]
    x = (p0 + 0.3 * n0 + 0.5 * (p1 - p0))[None]
    b = -((x[0] @ n0 - p0 @ n0) - 0.45)  # −α (n·(x − p) − clearance), 0.15 up to rounding
    c = b - tol
    for step in range(-6, 7):
        un = ((c + step * np.spacing(c)) * n0)[None]
        res = f.filter(x, NO_ATT, NO_ATT, None, un)
        assert not res.failed
        if res.rows is not None:  # built: the QP runs iff a row needs more slack than tol
            assert res.solved == bool(np.any(res.rows.violation(un) > tol))
        np.testing.assert_allclose(res.u, un, atol=2 * tol)
        assert b - float(n0 @ res.u[0]) <= tol * (1 + 1e-6)


def test_a_row_needing_exactly_tol_counts_as_held():
    # "violated" means needing more slack than tol: with tol = 2⁻²⁰ and the right board's
    # axis-aligned row −u_x ≥ b (b = −α (0.06 − 0.45) = 0.39) the command u_x = −(b − tol) needs
    # exactly tol (Sterbenz: b − (b − tol) is exact), so no QP runs and u_nom is returned
    tol = 2.0**-20
    f = plain(tol=tol)
    x = np.array([[60.94, 15.0]])
    rows = f.rows(x, NO_ATT, NO_ATT, None, np.full(1, -1))
    right = np.flatnonzero((rows.kind == 0) & np.all(rows.a1 == [-1.0, 0.0], axis=1))
    assert len(right) == 1
    b = float(rows.b[right[0]])
    assert abs(b - 0.39) < 1e-12
    un = np.array([[-(b - tol), 0.0]])
    assert rows.violation(un)[right[0]] == tol
    res = f.filter(x, NO_ATT, NO_ATT, None, un)
    assert not res.solved and not res.failed
    np.testing.assert_array_equal(res.u, un)
