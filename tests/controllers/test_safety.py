"""The safety QP (controllers.safety): its rows against the barrier equations, its properties
(hard rows hold when they can, u = u_nom when nothing is active, the defenders' order does not
matter), the priority order and the fallback."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import cbf
from controllers import safety as safety_mod
from controllers import safety_rows as sr
from controllers.geometry import paper_outline
from controllers.params import Params
from controllers.safety import SafetyFilter, SafetyParams
from controllers.safety_rows import Kind

SP = SafetyParams()
R = SP.radius
GAP_D, GAP_A = 2 * R + SP.margin_defenders, 2 * R + SP.margin_attackers
CLEAR = R + SP.margin_boards
OUTLINE = paper_outline()
GOAL = np.array([[[4.0, 13.0], [3.0, 13.0]], [[3.0, 13.0], [3.0, 17.0]]])
HARD = (Kind.BOARDS, Kind.SEGMENTS, Kind.DEFENDERS, Kind.ATTACKERS)


GAINS = [(None, None), (2.0, None), (None, 3.0), (0.5, 2.0)]
"""(alpha_defenders, alpha_attackers) cases: None is the common ``alpha``."""


def make(**kw) -> SafetyFilter:
    return SafetyFilter(Params(), SafetyParams(**kw), OUTLINE, GOAL)


# ---------------------------------------------------------------------- rows = the equations
def seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def inward_normals() -> np.ndarray:
    e = np.roll(OUTLINE, -1, axis=0) - OUTLINE
    return np.column_stack([-e[:, 1], e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]


def h_boards(x):
    return [(i, k, float(n @ (x[i] - OUTLINE[k])) - CLEAR)
            for i in range(len(x)) for k, n in enumerate(inward_normals())]


def h_defenders(x):
    return [(i, j, float(np.sum((x[i] - x[j]) ** 2)) - GAP_D**2)
            for i in range(len(x)) for j in range(i + 1, len(x))]


def h_attackers(x, att):
    return [(i, j, float(np.sum((x[i] - att[j]) ** 2)) - GAP_A**2)
            for i in range(len(x)) for j in range(len(att))]


def h_segments(x):
    clear = R + SP.post_radius + SP.margin_boards
    return [(i, s, seg_dist(x[i], *GOAL[s]) ** 2 - clear**2)
            for i in range(len(x)) for s in range(len(GOAL))]


BIG = 1e9  # a speed limit that drops no row


def family(name, x, att, vel):
    if name == "boards":
        n = inward_normals()
        return sr.board_rows(x, OUTLINE, n, CLEAR, SP.alpha, BIG), h_boards
    if name == "defenders":
        return sr.defender_rows(x, GAP_D, SP.alpha, BIG), h_defenders
    if name == "segments":
        clear = R + SP.post_radius + SP.margin_boards
        return sr.segment_rows(x, GOAL, clear, SP.alpha, BIG), h_segments
    return sr.attacker_rows(x, att, vel, GAP_A, SP.alpha, BIG), lambda y, a=None: h_attackers(
        y, att if a is None else a)


@pytest.mark.parametrize("name", ["boards", "defenders", "attackers", "segments"])
@pytest.mark.parametrize("seed", range(4))
def test_rows_are_hdot_plus_alpha_h(name, seed):
    """Each row's ``lhs(u) − b`` is ``(ḣ + α h) / N`` with the same N > 0 for every u, where h is
    the barrier computed here by brute force and ḣ its central finite difference along the
    defenders' u and the attackers' v."""
    rng = np.random.default_rng(seed)
    x = np.array([[1.2, 14.0], [2.4, 14.5], [3.6, 12.6]]) + rng.normal(0, 0.1, (3, 2))
    att = np.array([[2.0, 15.5], [3.5, 13.5]]) + rng.normal(0, 0.1, (2, 2))
    vel = rng.normal(0, 2, (2, 2))
    parts, hfun = family(name, x, att, vel)
    rows = sr.all_rows([parts])
    assert len(rows) == len(hfun(x))  # nothing dropped with an unbounded speed limit
    eps = 1e-6
    ratios = []
    for _ in range(3):
        u = rng.normal(0, 2, (3, 2))
        if name == "attackers":
            hp = h_attackers(x + eps * u, att + eps * vel)
            hm = h_attackers(x - eps * u, att - eps * vel)
        else:
            hp, hm = hfun(x + eps * u), hfun(x - eps * u)
        h0 = hfun(x)
        rate = np.array([(p[2] - m[2]) / (2 * eps) + SP.alpha * c[2]
                         for p, m, c in zip(hp, hm, h0, strict=True)])
        ratios.append((rows.lhs(u) - rows.b) / rate)
    assert np.all(ratios[0] > 0)
    np.testing.assert_allclose(ratios[1], ratios[0], rtol=1e-5)
    np.testing.assert_allclose(ratios[2], ratios[0], rtol=1e-5)


def test_passcut_row_is_eq_36():
    x = np.array([[5.0, 12.0], [9.0, 9.0]])
    att = np.array([[8.0, 10.0], [12.0, 18.0]])
    vel = np.array([[0.5, -1.0], [1.0, 0.2]])
    rows = sr.all_rows([sr.passcut_rows(x, att, vel, np.array([0, -1]), 1, 0.01, 1.0)])
    g, g1, g2 = cbf.grad_h(x[0], att[0], att[1], 0.01)
    b = -cbf.h(x[0], att[0], att[1], 0.01) - g1 @ vel[0] - g2 @ vel[1]
    np.testing.assert_allclose(rows.a1[0], g / np.linalg.norm(g), rtol=1e-12)
    assert rows.b[0] == pytest.approx(b / np.linalg.norm(g), rel=1e-12)
    assert rows.i1.tolist() == [0]


def test_rows_no_speed_can_violate_are_left_out():
    x = np.array([[30.0, 15.0], [50.0, 15.0]])  # far from everything
    rows = make().rows(x, np.zeros((0, 2)), np.zeros((0, 2)), None, np.full(2, -1))
    assert len(rows) == 0


# ---------------------------------------------------------------------- the QP's properties
def safe_configuration(rng: np.random.Generator, n: int, m: int):
    """Defenders and static attackers in a corner pile-up, every barrier h >= 0 (rejection)."""
    pts: list[np.ndarray] = []
    while len(pts) < n + m:
        p = np.array([rng.uniform(0.3, 6.0), rng.uniform(0.3, 6.0)])
        if boards_ok(p) and all(np.linalg.norm(p - q) >= max(GAP_D, GAP_A) for q in pts):
            pts.append(p)
    pts_a = np.array(pts)
    return pts_a[:n], pts_a[n:]


def boards_ok(p: np.ndarray) -> bool:
    gap = np.einsum("kj,kj->k", p[None] - OUTLINE, inward_normals()).min()
    segs = min(seg_dist(p, *s) for s in GOAL)
    return bool(gap >= CLEAR and segs >= R + SP.post_radius + SP.margin_boards)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 5), m=st.integers(0, 4))
def test_hard_rows_hold_when_feasible(seed, n, m):
    """With every barrier h >= 0 and the attackers still, u = 0 satisfies every collision row,
    so they can all hold: the solution satisfies each within 1e-6 m/s, and |u| <= vmax."""
    rng = np.random.default_rng(seed)
    x, att = safe_configuration(rng, n, m)
    un = rng.normal(0, 3, (n, 2))
    res = make().filter(x, att, np.zeros((m, 2)), None, un, force_qp=True)
    assert not res.failed
    hard = np.isin(res.rows.kind, HARD)
    assert np.all(res.slack[hard] <= 1e-6)
    assert np.all(np.hypot(res.u[:, 0], res.u[:, 1]) <= 3.0 + 1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4))
def test_u_is_u_nom_when_nothing_is_active(seed, n):
    """Far from the boards and each other, with slow commands: the filter returns u_nom itself
    (no QP), and the QP, forced to run, returns it to solver tolerance."""
    rng = np.random.default_rng(seed)
    x = np.column_stack([10.0 + 8.0 * np.arange(n), np.full(n, 15.0)]) + rng.normal(0, 0.5, (n, 2))
    att = np.array([[10.0, 25.0]])
    un = rng.uniform(-0.5, 0.5, (n, 2))
    f = make()
    res = f.filter(x, att, np.zeros((1, 2)), None, un)
    assert not res.solved
    np.testing.assert_array_equal(res.u, un)
    forced = f.filter(x, att, np.zeros((1, 2)), None, un, force_qp=True)
    np.testing.assert_allclose(forced.u, un, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 6), m=st.integers(0, 4))
def test_solution_does_not_depend_on_the_defenders_order(seed, n, m):
    """Permute the defenders (and their commands), filter, permute back: the same u."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([0.5, 0.5], [5.0, 5.0], (n, 2))  # a pile-up: overlaps allowed
    att = rng.uniform([0.5, 0.5], [5.0, 5.0], (m, 2))
    vel = rng.normal(0, 2, (m, 2))
    un = rng.normal(0, 3, (n, 2))
    perm = rng.permutation(n)
    a = make().filter(x, att, vel, None, un, force_qp=True)
    b = make().filter(x[perm], att, vel, None, un[perm], force_qp=True)
    assert not (a.failed or b.failed)
    back = np.empty_like(b.u)
    back[perm] = b.u
    np.testing.assert_allclose(back, a.u, atol=1e-5)


# ---------------------------------------------------------------------- priorities, fallback
def test_collision_rows_win_over_the_pass_cut():
    """The pass cut pulls defender 0 (+x) onto the lane x = 10 through an attacker standing in
    its way, which the attacker row forbids: the attacker row holds, the pass cut gives way."""
    x = np.array([[8.6, 15.0]])
    att = np.array([[10.0, 20.0], [10.0, 8.0], [9.5, 15.0]])  # receiver, holder, obstacle
    res = make().filter(x, att, np.zeros((3, 2)), 1, np.zeros((1, 2)), np.array([0]))
    kinds = res.rows.kind
    assert np.all(res.slack[np.isin(kinds, HARD)] <= 1e-6)
    assert np.max(res.slack[kinds == Kind.PASSCUT]) > 0.1
    assert res.u[0, 0] < 0  # backs off the attacker instead of cutting the lane


def test_boards_win_over_an_attacker():
    """An attacker drives a defender into the corner boards: the boards hold; the attacker row
    gives way."""
    x = np.array([[0.6, 15.0]])
    att = np.array([[1.5, 15.0]])
    res = make().filter(x, att, np.array([[-3.0, 0.0]]), None, np.zeros((1, 2)))
    kinds = res.rows.kind
    assert np.all(res.slack[kinds == Kind.BOARDS] <= 1e-6)
    assert np.max(res.slack[kinds == Kind.ATTACKERS]) > 0.1


class _BrokenPiqp:
    """A stand-in for piqp.SparseSolver that fails as ``mode`` says."""

    mode = "raise"

    def __init__(self):
        import types

        self.settings = types.SimpleNamespace()
        self.result = types.SimpleNamespace(x=None)

    def setup(self, *a):
        if self.mode == "raise":
            raise RuntimeError("solver crashed")
        self.result.x = np.full(a[0].shape[0], np.nan)

    def solve(self):
        import piqp

        return piqp.PIQP_MAX_ITER_REACHED if self.mode == "status" else piqp.PIQP_SOLVED


@pytest.mark.parametrize("mode", ["raise", "none", "nan", "status"])
@pytest.mark.parametrize("solver", ["piqp", "qpsolvers:piqp"])
def test_solver_failure_brakes_and_is_counted(monkeypatch, mode, solver):
    import piqp
    import qpsolvers

    def broken(*a, **k):
        if mode == "raise":
            raise RuntimeError("solver crashed")
        return None if mode == "none" else np.full(len(a[1]), np.nan)

    monkeypatch.setattr(qpsolvers, "solve_qp", broken)
    monkeypatch.setattr(_BrokenPiqp, "mode", "raise" if mode == "none" else mode)
    monkeypatch.setattr(piqp, "SparseSolver", _BrokenPiqp)
    f = make(solver=solver, warm_start=False)
    x = np.array([[5.0, 5.0], [5.6, 5.0], [30.0, 15.0]])
    un = np.array([[1.0, 0.0], [-1.0, 0.0], [2.0, 0.0]])
    res = f.filter(x, np.zeros((0, 2)), np.zeros((0, 2)), None, un)
    assert res.failed and f.stats.failures == 1
    np.testing.assert_array_equal(res.u[:2], 0.0)  # the pair brakes
    np.testing.assert_array_equal(res.u[2], un[2])  # the far defender keeps its command


def test_bad_settings_and_outline_are_rejected():
    with pytest.raises(ValueError, match="SafetyParams.alpha"):
        SafetyParams(alpha=0.0)
    with pytest.raises(ValueError, match="margin_boards"):
        SafetyParams(margin_boards=-1.0)
    with pytest.raises(ValueError, match="convex"):
        SafetyFilter(Params(), None, np.array([[0, 0], [2, 0], [1, 0.2], [2, 2], [0, 2.0]]))


def test_module_documents_the_priority_order():
    doc = (safety_mod.__doc__ or "").split("Priority order")[1]
    order = [doc.index(w) for w in ("speed limit", "boards", "defender–defender",
                                    "defender–attacker", "pass cut")]
    assert order == sorted(order)


@pytest.mark.parametrize("seed", range(3))
def test_segment_prefilter_drops_only_rows_that_cannot_bind(seed):
    """The midpoint pre-filter of the goal-frame rows keeps exactly the rows with b > −vmax."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([0.0, 5.0], [15.0, 25.0], (40, 2))
    clear = R + SP.post_radius + SP.margin_boards
    fast = sr.all_rows([sr.segment_rows(x, GOAL, clear, SP.alpha, 3.0)])
    full = sr.all_rows([sr.segment_rows(x, GOAL, clear, SP.alpha, BIG)])
    keep = full.b > -3.0
    assert 0 < keep.sum() < len(full)
    np.testing.assert_array_equal(fast.i1, full.i1[keep])
    np.testing.assert_allclose(fast.b, full.b[keep], rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), m=st.integers(0, 5),
       spread=st.sampled_from([3.0, 10.0, 25.0]), gains=st.sampled_from(GAINS))
def test_screen_agrees_with_the_rows(seed, n, m, spread, gains):
    """``already_safe`` (whole distance matrices) says safe exactly when no collision row built
    by :mod:`controllers.safety_rows` needs slack at u_nom, with one gain or per-kind gains."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([0.3, 0.3], [spread, min(spread, 29.7)], (n, 2))
    att = rng.uniform([0.3, 0.3], [spread, min(spread, 29.7)], (m, 2))
    vel = rng.normal(0, 2, (m, 2))
    un = rng.uniform(-2.0, 2.0, (n, 2))
    f = make(alpha_defenders=gains[0], alpha_attackers=gains[1])
    rows = f.rows(x, att, vel, None, np.full(n, -1))
    assert f.already_safe(x, att, vel, un) == (not np.any(rows.violation(un) > SP.tol))
