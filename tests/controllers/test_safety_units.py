"""The safety QP's small parts against hand-computed values: settings checks, the row keys, the
reach bound, zero-length gradients, the QP set, the polygon edges, the dense QP, the counters,
and the filter's answer against the KKT conditions of the whole QP."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_safety_solve import kkt_holds

from controllers import safety_rows as sr
from controllers import safety_solve as ss
from controllers.cbf import _APOTHEM, _NORMALS
from controllers.geometry import paper_outline
from controllers.params import Params
from controllers.safety import SafetyFilter, SafetyParams
from controllers.safety_rows import Kind

GOAL = np.array([[[4.0, 13.0], [3.0, 13.0]], [[3.0, 13.0], [3.0, 17.0]]])


def make(**kw) -> SafetyFilter:
    return SafetyFilter(Params(), SafetyParams(**kw), paper_outline(), GOAL)


@pytest.mark.parametrize("name", ["radius", "alpha", "weight_boards", "weight_defenders",
                                  "weight_attackers", "weight_passcut", "slack_quadratic",
                                  "tol", "post_radius"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, True, "1"])
def test_positive_settings_are_checked(name, bad):
    with pytest.raises(ValueError, match=f"SafetyParams.{name}: got"):
        SafetyParams(**{name: bad})


@pytest.mark.parametrize("name", ["alpha_defenders", "alpha_attackers"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, True, "1"])
def test_per_kind_gains_are_checked(name, bad):
    with pytest.raises(ValueError, match=f"SafetyParams.{name}: got"):
        SafetyParams(**{name: bad})
    assert SafetyParams(alpha=1.5).gains == (1.5, 1.5, 1.5)  # None: the common gain


def test_per_kind_gains_enter_their_own_rows_by_hand():
    """alpha 1, alpha_defenders 3, alpha_attackers 2. Two resting defenders 2 m apart with an
    attacker 2 m above the first, moving at v = (0, −1), far from the boards: the pair row is
    e·(u₀ − u₁)/√2 ≥ −3 h / (2√2 d) and the attacker row e·u₀ ≥ −2 h / (2 d) + e·v, with
    h = d² − gap² (gaps 2r + m = 0.95)."""
    f = make(alpha_defenders=3.0, alpha_attackers=2.0)
    x = np.array([[30.0, 15.0], [32.0, 15.0]])
    att, vel = np.array([[30.0, 17.0]]), np.array([[0.0, -1.0]])
    rows = f.rows(x, att, vel, None, np.full(2, -1))
    h = 2.0**2 - 0.95**2
    pair = rows.b[(rows.i1 == 0) & (rows.i2 == 1)]
    np.testing.assert_allclose(pair, [-3.0 * h / (2.0 * math.sqrt(2.0) * 2.0)], rtol=1e-12)
    a0 = rows.b[(rows.i1 == 0) & (rows.i2 < 0) & (rows.tag == 0) & (rows.kind == Kind.ATTACKERS)]
    # e = (x₀ − a)/d = (0, −1), so e·v = 1
    np.testing.assert_allclose(a0, [-2.0 * h / (2.0 * 2.0) + 1.0], rtol=1e-12)


@pytest.mark.parametrize("name", ["margin_defenders", "margin_attackers", "margin_boards"])
def test_margins_are_checked(name):
    for bad in (-0.01, 5.01, math.nan, False):
        with pytest.raises(ValueError, match=f"SafetyParams.{name}"):
            SafetyParams(**{name: bad})
    assert getattr(SafetyParams(**{name: 0}), name) == 0
    assert getattr(SafetyParams(**{name: 5}), name) == 5


def test_solver_setting_is_checked():
    for ok in ("piqp", "qpsolvers:piqp", "qpsolvers:osqp"):
        assert SafetyParams(solver=ok).solver == ok
    for bad in ("auto", "osqp", "", 3):
        with pytest.raises(ValueError, match="SafetyParams.solver"):
            SafetyParams(solver=bad)


def test_weights_follow_the_kinds():
    p = SafetyParams(weight_boards=6.0, weight_defenders=5.0, weight_attackers=4.0,
                     weight_passcut=2.0)
    w = p.weights()
    assert w[Kind.BOARDS] == w[Kind.SEGMENTS] == 6.0
    assert (w[Kind.DEFENDERS], w[Kind.ATTACKERS], w[Kind.PASSCUT]) == (5.0, 4.0, 2.0)
    assert list(Kind) == [Kind.BOARDS, Kind.SEGMENTS, Kind.DEFENDERS, Kind.ATTACKERS,
                          Kind.PASSCUT]


def test_bad_outline_and_segments_are_rejected():
    with pytest.raises(ValueError, match="outline shape"):
        SafetyFilter(Params(), None, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="outline shape"):
        SafetyFilter(Params(), None, np.array([[0, 0], [1, 0], [np.nan, 1.0]]))
    with pytest.raises(ValueError, match="repeated vertices"):
        SafetyFilter(Params(), None, np.array([[0, 0], [1, 0], [1, 0], [1, 1], [0, 1.0]]))
    with pytest.raises(ValueError, match="segments shape"):
        SafetyFilter(Params(), None, None, np.zeros((2, 3)))
    clockwise = np.array([[0, 0], [0, 1], [1, 1], [1, 0.0]])
    with pytest.raises(ValueError, match="counter-clockwise"):
        SafetyFilter(Params(), None, clockwise)
    f = SafetyFilter(Params(), None, clockwise[::-1].copy())
    np.testing.assert_allclose(f.normals, [[-1, 0], [0, -1], [1, 0], [0, 1]], atol=1e-15)


def test_reach_is_where_the_row_stops_binding():
    """α (d² − g²) / (2d) = speed at d = reach: v + √(v² + g²) with v = speed / α."""
    for speed, alpha, gap in ((3.0, 1.0, 0.95), (2.0, 4.0, 0.5)):
        d = sr.reach(speed, alpha, gap)
        assert alpha * (d * d - gap * gap) / (2 * d) == pytest.approx(speed, rel=1e-12)
    assert sr.reach(3.0, 1.0, 0.95) == pytest.approx(3.0 + math.sqrt(9.0 + 0.95**2))


def test_coincident_bodies_use_the_x_direction():
    e, dist = sr._unit(np.array([[0.0, 0.0], [3.0, 4.0]]))
    np.testing.assert_array_equal(e, [[1.0, 0.0], [0.6, 0.8]])
    np.testing.assert_array_equal(dist, [0.0, 5.0])
    rows = sr.all_rows([sr.defender_rows(np.array([[5.0, 5.0], [5.0, 5.0]]), 0.95, 1.0, 3.0)])
    np.testing.assert_allclose(rows.a1, [[1 / math.sqrt(2), 0.0]])
    np.testing.assert_allclose(rows.a2, -rows.a1)
    assert np.all(np.isfinite(rows.b)) and rows.b[0] > 0


def test_attacker_row_by_hand():
    """x = (0, 0), attacker at (1, 0) moving at (−1, 0.5), gap 0.5, α = 2: h = 1 − 0.25, the row
    2(x − a)·(u − v) ≥ −α h scaled by 2|x − a| = 2: −u_x ≥ −0.75 + (−1)(−1) → b = 0.25."""
    rows = sr.all_rows([sr.attacker_rows(np.zeros((1, 2)), np.array([[1.0, 0.0]]),
                                         np.array([[-1.0, 0.5]]), 0.5, 2.0, 3.0)])
    np.testing.assert_allclose(rows.a1, [[-1.0, 0.0]])
    assert rows.b[0] == pytest.approx(-0.75 + 1.0)
    assert rows.tag.tolist() == [0] and rows.kind.tolist() == [Kind.ATTACKERS]


def test_board_row_by_hand():
    """A defender 1 m inside the bottom edge (y = 0) of a square, clearance 0.45, α = 2:
    n = (0, 1), h = 1 − 0.45, the row u_y ≥ −1.1; the far edges' rows are left out."""
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10.0]])
    f = SafetyFilter(Params(), None, square)
    rows = sr.all_rows([sr.board_rows(np.array([[5.0, 1.0]]), f.vertices, f.normals, 0.45, 2.0,
                                      3.0)])
    assert rows.tag.tolist() == [0]
    np.testing.assert_allclose(rows.a1, [[0.0, 1.0]], atol=1e-15)
    assert rows.b[0] == pytest.approx(-2.0 * 0.55)


def test_row_keys_are_distinct_and_stable():
    x = np.array([[1.0, 14.0], [1.5, 15.0], [2.2, 13.8]])
    att = np.array([[1.2, 15.6], [2.0, 14.5]])
    f = make()
    rows = f.rows(x, att, np.zeros((2, 2)), None, np.full(3, -1))
    keys = rows.keys()
    assert len(np.unique(keys)) == len(keys) > 10
    again = f.rows(x + 0.01, att, np.zeros((2, 2)), None, np.full(3, -1)).keys()
    assert set(again.tolist()) == set(keys.tolist())  # same constraints, same keys


def test_dense_qp_by_hand():
    """Two movers of three: a pair row between them and a board row of the second, then the
    32 polygon edges of each (or the chosen ones), as −N·u ≥ −vmax cos(π/32), hard."""
    a = np.array([[0.6, 0.8]])
    rows = sr.Rows(np.array([0, 2, 1]), np.array([2, -1, -1]), np.array([[0.6, 0.8],
                   [0.0, 1.0], [1.0, 0.0]]), np.array([[-0.6, -0.8], [0, 0], [0, 0]]),
                   np.array([0.1, 0.2, 0.3]), np.array([Kind.DEFENDERS, Kind.BOARDS,
                                                        Kind.BOARDS]), np.array([-1, 4, 5]))
    w = SafetyParams().weights()
    A, b, wv, keys = ss.dense_qp(rows, np.array([0, 2]), w, 3.0)
    assert A.shape == (2 + 64, 4)
    np.testing.assert_array_equal(A[0], [0.6, 0.8, -0.6, -0.8])
    np.testing.assert_array_equal(A[1], [0, 0, 0, 1.0])
    np.testing.assert_array_equal(A[2:34, :2], -_NORMALS)
    np.testing.assert_array_equal(A[34:, 2:], -_NORMALS)
    assert not A[2:34, 2:].any() and not A[34:, :2].any()
    np.testing.assert_array_equal(b[:2], [0.1, 0.2])
    np.testing.assert_allclose(b[2:], -3.0 * _APOTHEM)
    assert wv[0] == w[Kind.DEFENDERS] and wv[1] == w[Kind.BOARDS] and np.all(np.isinf(wv[2:]))
    np.testing.assert_array_equal(keys[:2], rows.keys()[:2])
    assert keys[2] == -1 and keys[34] == -1 - 64  # mover 2's first edge
    A2, b2, _, k2 = ss.dense_qp(rows, np.array([0, 2]), w, 3.0, [np.array([3]), np.array([])])
    assert A2.shape == (3, 4) and k2[2] == -1 - 3
    np.testing.assert_array_equal(A2[2, :2], -_NORMALS[3])
    del a


def test_qp_set_takes_whole_groups():
    """Defenders 0–1 touch (a pair row), 2 is far: a violated row of 0 brings 1 along, not 2;
    a command over vmax brings its own defender in."""
    f = make()
    x = np.array([[20.0, 15.0], [21.2, 15.0], [40.0, 15.0]])
    un = np.array([[1.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    rows = f.rows(x, np.zeros((0, 2)), np.zeros((0, 2)), None, np.full(3, -1))
    slack = rows.violation(un)
    assert f._qp_set(un, rows, slack).tolist() == [0, 1]
    fast = un.copy()
    fast[2] = (4.0, 0.0)
    assert f._qp_set(fast, rows, rows.violation(fast)).tolist() == [0, 1, 2]
    calm = np.zeros((3, 2))
    assert f._qp_set(calm, rows, rows.violation(calm)).tolist() == []


def test_initial_edges_face_a_fast_command():
    from controllers.safety_solve import initial_edges

    vmax = make().params.vmax
    assert initial_edges(np.array([1.0, 0.0]), vmax).tolist() == []
    k = int(np.argmax(_NORMALS @ np.array([0.0, 2.9])))
    got = initial_edges(np.array([0.0, 2.9]), vmax)
    assert got.tolist() == [(k + d) % 32 for d in (-2, -1, 0, 1, 2)]


def test_counters_and_slack_bookkeeping():
    """Two defenders driven into each other: one solve, both rows' slack recorded per kind."""
    f = make()
    x = np.array([[20.0, 15.0], [20.9, 15.0]])
    res = f.filter(x, np.zeros((0, 2)), np.zeros((0, 2)), None,
                   np.array([[3.0, 0.0], [-3.0, 0.0]]))
    st_ = f.stats
    assert (st_.frames, st_.solves, st_.failures) == (1, 1, 0) and res.solved
    assert st_.slack_rows[Kind.DEFENDERS] == 0 and st_.slack_max[Kind.DEFENDERS] <= 1e-6
    # a pair already overlapping that the speed limit cannot separate fast enough needs slack
    g = make()
    g.filter(np.array([[20.0, 15.0], [20.01, 15.0]]), np.zeros((0, 2)), np.zeros((0, 2)), None,
             np.zeros((2, 2)))
    assert g.stats.slack_rows[Kind.DEFENDERS] == 1 and g.stats.slack_max[Kind.DEFENDERS] > 0.1
    f.filter(np.array([[20.0, 15.0], [30.0, 15.0]]), np.zeros((0, 2)), np.zeros((0, 2)), None,
             np.zeros((2, 2)))
    assert (f.stats.frames, f.stats.solves) == (2, 1)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5), m=st.integers(0, 4),
       warm=st.booleans())
def test_filter_meets_the_kkt_conditions_of_the_whole_qp(seed, n, m, warm):
    """Pile-ups (overlaps allowed, moving attackers): the filter's u for the QP's defenders meets
    the KKT conditions of their QP with all 32 polygon edges, cold or after a warm frame."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([0.5, 0.5], [5.0, 5.0], (n, 2))
    att = rng.uniform([0.5, 0.5], [5.0, 5.0], (m, 2))
    vel = rng.normal(0, 2, (m, 2))
    un = rng.normal(0, 3, (n, 2))
    f = make(warm_start=warm)
    if warm:
        f.filter(x + 0.02, att, vel, None, un, force_qp=True)  # a previous, nearby frame
    res = f.filter(x, att, vel, None, un, force_qp=True)
    assert not res.failed
    A, b, w, _ = f.dense(res.rows, res.movers)
    u = res.u[res.movers].ravel()
    assert kkt_holds(A, b, w, f.safety.slack_quadratic, un[res.movers].ravel(), u, tol=1e-5)


def test_qp_set_joins_a_group_through_a_satisfied_pair_row():
    """D0 drives into the end boards, D1 stands 1.2 m beside it (their pair row holds): the
    group of D0 is {0, 1} all the same, D2 far away stays out."""
    f = make()
    x = np.array([[1.0, 20.0], [1.0, 21.2], [40.0, 15.0]])
    un = np.array([[-2.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    rows = f.rows(x, np.zeros((0, 2)), np.zeros((0, 2)), None, np.full(3, -1))
    slack = rows.violation(un)
    pair = rows.kind == Kind.DEFENDERS
    assert pair.any() and not np.any(slack[pair] > 1e-6)
    assert f._qp_set(un, rows, slack).tolist() == [0, 1]


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8), spread=st.sampled_from([1.5, 4.0]))
def test_qp_set_bit_masks_match_the_components(seed, n, spread):
    """The QP set from the rows' bit masks (the builder's rows) is the set of defenders whose
    connected component of the pair rows holds a violated row or an over-fast command, computed
    here by a plain graph search over the same rows."""
    rng = np.random.default_rng(seed)
    f = make()
    x = rng.uniform(15.0, 15.0 + spread, (n, 2))
    un = rng.normal(0.0, 1.5, (n, 2))
    if rng.random() < 0.3:
        un[int(rng.integers(n))] = (3.5, 0.0)  # over the speed limit
    rows = f.rows(x, np.zeros((0, 2)), np.zeros((0, 2)), None, np.full(n, -1))
    assert rows.bits is not None
    slack = rows.violation(un)
    fast = np.hypot(un[:, 0], un[:, 1]) > f.params.vmax * (1.0 + 1e-12)
    seeds = set(rows.i1[slack > f.safety.tol].tolist()) | set(
        rows.i2[(slack > f.safety.tol) & (rows.i2 >= 0)].tolist()) | set(
        np.flatnonzero(fast).tolist())
    adj: dict[int, set[int]] = {i: set() for i in range(n)}
    for i, j in zip(rows.i1.tolist(), rows.i2.tolist(), strict=True):
        if j >= 0:
            adj[i].add(j)
            adj[j].add(i)
    reached, todo = set(seeds), list(seeds)
    while todo:
        for j in adj[todo.pop()] - reached:
            reached.add(j)
            todo.append(j)
    assert f._qp_set(un, rows, slack).tolist() == sorted(reached)


def test_messages_name_the_class():
    with pytest.raises(ValueError, match="^SafetyFilter: outline has repeated vertices$"):
        SafetyFilter(Params(), None, np.array([[0, 0], [1, 0], [1, 0], [1, 1], [0, 1.0]]))
    with pytest.raises(ValueError, match="^SafetyFilter: outline must be convex"):
        SafetyFilter(Params(), None, np.array([[0, 0], [0, 1], [1, 1], [1, 0.0]]))


@pytest.mark.parametrize("gap", [0.49, 0.51, 0.55, 0.6])
def test_screen_near_a_goal_frame_agrees_with_the_rows(gap):
    """A defender at distance ``gap`` from a goal-frame segment, still: the screen says safe
    exactly when the segment row (clearance r + r_post + m_b = 0.5 m) holds at u = 0."""
    f = make()
    x = np.array([[3.0 - gap, 15.0]])  # left of the segment x = 3, 13 <= y <= 17
    u = np.zeros((1, 2))
    rows = f.rows(x, np.zeros((0, 2)), np.zeros((0, 2)), None, np.full(1, -1))
    holds = not np.any(rows.violation(u)[rows.kind == Kind.SEGMENTS] > f.safety.tol)
    assert holds == (gap >= 0.5)
    assert f.already_safe(x, np.zeros((0, 2)), np.zeros((0, 2)), u) == holds


@pytest.mark.parametrize("bad", [-0.1, 2.5, math.inf, math.nan, True, "0.25"])
def test_lookahead_is_checked(bad):
    with pytest.raises(ValueError, match="SafetyParams.lookahead: got"):
        SafetyParams(lookahead=bad)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5), m=st.integers(0, 4),
       la=st.sampled_from([0.1, 0.25, 0.6]))
def test_lookahead_is_the_qp_of_the_predicted_positions(seed, n, m, la):
    """With lookahead L and the defenders' velocities v, the filter answers exactly as a filter
    without lookahead given the predicted positions x + L·v and a + L·v_a; without velocities
    it is the plain filter."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([1.0, 1.0], [12.0, 29.0], (n, 2))
    att = rng.uniform([1.0, 1.0], [12.0, 29.0], (m, 2))
    vel = rng.normal(0.0, 2.0, (m, 2))
    v = rng.normal(0.0, 2.0, (n, 2))
    un = rng.uniform(-2.0, 2.0, (n, 2))
    ahead = make(lookahead=la).filter(x, att, vel, None, un, def_vel=v)
    moved = make().filter(x + la * v, att + la * vel, vel, None, un)
    np.testing.assert_array_equal(ahead.u, moved.u)
    plain = make(lookahead=la).filter(x, att, vel, None, un)
    np.testing.assert_array_equal(plain.u, make().filter(x, att, vel, None, un).u)
