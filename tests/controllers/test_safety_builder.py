"""The one-pass row builder (:class:`controllers.safety_rows.RowBuilder`, the filter's hot path)
against the row families it replaces (each tested against finite differences of its barrier in
test_safety.py), and the filter's answers over warm-started frame sequences against the KKT
conditions of the QP built from those family rows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_safety_solve import kkt_holds

from controllers import safety_rows as sr
from controllers import safety_solve as ss
from controllers.geometry import paper_outline
from controllers.params import Params
from controllers.safety import SafetyFilter, SafetyParams

GOAL = np.array([[[4.0, 13.0], [3.0, 13.0]], [[3.0, 13.0], [3.0, 17.0]],
                 [[3.0, 17.0], [4.0, 17.0]]])


def family_rows(f: SafetyFilter, x, att, vel, holder, target) -> sr.Rows:
    """The rows of the module's family functions, stacked (the reference)."""
    s, prm = f.safety, f.params
    r, vmax = s.radius, prm.vmax
    alpha, alpha_d, alpha_a = s.gains
    return sr.all_rows([
        sr.board_rows(x, f.vertices, f.normals, r + s.margin_boards, alpha, vmax),
        sr.segment_rows(x, f.segments, r + s.post_radius + s.margin_boards, alpha, vmax),
        sr.defender_rows(x, 2 * r + s.margin_defenders, alpha_d, vmax),
        sr.attacker_rows(x, att, vel, 2 * r + s.margin_attackers, alpha_a, vmax),
        sr.passcut_rows(x, att, vel, target, holder, prm.d, prm.alpha_gain),
    ])


def scene(rng: np.random.Generator, n: int, m: int, spread: float, coincide: bool = True):
    """Bodies bunched near the goal frame and the corner (overlaps, coincident bodies)."""
    centre = rng.choice([[3.0, 15.0], [2.0, 2.0], [15.0, 15.0]])
    x = centre + rng.uniform(-spread, spread, (n, 2))
    if coincide and n > 1 and rng.random() < 0.2:
        x[1] = x[0]  # coincident defenders: the (1, 0) direction
    att = centre + rng.uniform(-spread, spread, (m, 2))
    vel = rng.normal(0.0, 2.0, (m, 2))
    holder = int(rng.integers(m)) if m and rng.random() < 0.7 else None
    target = np.full(n, -1, dtype=np.intp)
    if holder is not None and m > 1:
        for i in range(n):
            if rng.random() < 0.4:
                target[i] = int(rng.choice([j for j in range(m) if j != holder]))
    return np.clip(x, 0.1, 29.9), att, vel, holder, target


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6), m=st.integers(0, 6),
       spread=st.sampled_from([0.5, 2.0, 6.0]),
       gains=st.sampled_from([(None, None), (2.0, None), (None, 3.0), (0.5, 2.0)]))
def test_builder_makes_the_family_rows(seed, n, m, spread, gains):
    """The same rows in the same order (identities exact, coefficients to rounding), with one
    gain or per-kind gains (``alpha_defenders``, ``alpha_attackers``)."""
    sp = SafetyParams(alpha_defenders=gains[0], alpha_attackers=gains[1])
    f = SafetyFilter(Params(), sp, paper_outline(), GOAL)
    x, att, vel, holder, target = scene(np.random.default_rng(seed), n, m, spread)
    got, want = f.rows(x, att, vel, holder, target), family_rows(f, x, att, vel, holder, target)
    assert np.array_equal(got.keys(), want.keys())
    for name in ("i1", "i2", "kind", "tag"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    for name in ("a1", "a2", "b"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=1e-12)


def test_builder_without_segments_or_attackers():
    f = SafetyFilter(Params(), SafetyParams(), paper_outline(), None)
    x = np.array([[0.6, 0.6], [1.2, 0.9]])
    none = np.zeros((0, 2))
    got, want = f.rows(x, none, none, None, np.full(2, -1)), family_rows(
        f, x, none, none, None, np.full(2, -1))
    assert np.array_equal(got.keys(), want.keys()) and len(got) > 0
    np.testing.assert_allclose(got.b, want.b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_warm_frame_sequence_meets_the_kkt_conditions(seed):
    """A pile-up drifting over 25 frames (the warm start carried from frame to frame, as in a
    run; no coincident bodies, whose rows' b of ~1e11 leave no digits for the check): every
    frame's u meets the KKT conditions of the QP of the family rows over the QP's
    defenders with all 32 polygon edges, and the other defenders keep their command."""
    rng = np.random.default_rng(seed)
    f = SafetyFilter(Params(), SafetyParams(), paper_outline(), GOAL)
    x, att, vel, holder, target = scene(rng, 5, 5, 1.5, coincide=False)
    un = rng.normal(0.0, 2.0, (5, 2))
    solved = 0
    for _ in range(25):
        res = f.filter(x, att, vel, holder, un, target)
        assert not res.failed
        rest = np.setdiff1d(np.arange(5), res.movers)
        assert np.array_equal(res.u[rest], un[rest])
        if res.solved:
            solved += 1
            rows = family_rows(f, x, att, vel, holder, target)
            A, b, w, _ = ss.dense_qp(rows, res.movers, f.safety.weights(), f.params.vmax)
            assert kkt_holds(A, b, w, f.safety.slack_quadratic, un[res.movers].ravel(),
                             res.u[res.movers].ravel(), tol=1e-5)
        x = x + res.u / 25.0
        att = att + vel / 25.0
        un = un + rng.normal(0.0, 0.3, (5, 2))
    assert solved > 0


def test_member_is_isin():
    rng = np.random.default_rng(0)
    keys = rng.integers(-50, 50, 40)
    for ref in (np.zeros(0, np.int64), rng.integers(-50, 50, 7), np.array([49])):
        assert np.array_equal(ss.member(keys, ref), np.isin(keys, ref))


def test_per_kind_by_hand():
    kind = np.array([0, 0, 2, 4, 2])
    slack = np.array([0.0, 3.0, 1e-9, 0.5, 2.0])
    got = sr.per_kind(kind, slack, 1e-6)
    assert got[0] == (2, 3.0, 1) and got[2] == (2, 2.0, 1) and got[4] == (1, 0.5, 1)
    assert got[1][0] == 0 and got[1][1] == -np.inf and got[3] == (0, -np.inf, 0)
