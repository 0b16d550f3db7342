"""The safety filter's compiled path (controllers.safety_jit, safety_dual, safety_frame) against
the QP's own optimality conditions, hand-solved cases and the numpy reference path."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import safety_dual, safety_jit, safety_solve
from controllers.geometry import paper_outline
from controllers.params import Params
from controllers.safety import SafetyFilter, SafetyParams

pytestmark = pytest.mark.skipif(not safety_jit.ENABLED, reason="numba is not installed")

GOAL_FRAMES = np.array([[[4.0, 13.0], [3.0, 13.0]], [[3.0, 13.0], [3.0, 17.0]],
                        [[3.0, 17.0], [4.0, 17.0]]])


def _dual(A, b, w, un):
    return safety_dual.solve(A, b, w, 1.0, un, 48, 400, 1e-10)


def test_dual_one_row_held_exactly():
    # min ½|u|² s.t. u_x ≥ 1 (weight far above the multiplier 1): u = (1, 0), the row active
    status, u, E, V = _dual(np.array([[1.0, 0.0]]), np.array([1.0]), np.array([1e6]),
                            np.zeros(2))
    assert status == 0
    np.testing.assert_allclose(u, [1.0, 0.0], atol=1e-12)
    assert E.tolist() == [True] and V.tolist() == [False]


def test_dual_one_row_given_way_by_its_slack():
    # weight 0.5 < the multiplier holding the row would need (1): with s = 1 − u_x the cost
    # ½u_x² + 0.5 s + ½ s² is least at u_x − 0.5 − (1 − u_x) = 0, u_x = 0.75, slack 0.25
    status, u, E, V = _dual(np.array([[1.0, 0.0]]), np.array([1.0]), np.array([0.5]),
                            np.zeros(2))
    assert status == 0
    np.testing.assert_allclose(u, [0.75, 0.0], atol=1e-12)
    assert V.tolist() == [True] and E.tolist() == [False]


def test_dual_hard_rows_with_a_dependent_pair():
    # u_x ≥ 1 twice (the second row the first's multiple, both hard) and u_y ≥ −1 inactive
    A = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    status, u, E, _ = _dual(A, np.array([1.0, 1.0, -1.0]), np.full(3, np.inf), np.zeros(2))
    assert status == 0
    np.testing.assert_allclose(u, [1.0, 0.0], atol=1e-12)
    assert not E[2]


@st.composite
def qps(draw):
    """Random QPs of the filter's form: unit rows, soft weights of every tier, hard rows that
    u = 0 satisfies (as the speed polygon's), so the QP is always feasible."""
    p = 2 * draw(st.integers(1, 5))
    k = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, p))
    A /= np.linalg.norm(A, axis=1)[:, None]
    w = rng.choice([1e2, 1e4, 1e5, 1e6, np.inf], size=k)
    b = rng.normal(size=k) * 2
    b[~np.isfinite(w)] = -np.abs(b[~np.isfinite(w)])
    return A, b, w, rng.normal(size=p) * 4


@settings(max_examples=150)
@given(qps())
def test_dual_meets_the_kkt_conditions_and_agrees_with_piqp(qp):
    A, b, w, un = qp
    status, u, E, V = _dual(A, b, w, un)
    assert status == 0
    assert safety_solve.kkt_residual(A, b, w, 1.0, un, u) < 1e-7
    ref = safety_solve.solve_piqp(A, b, w, 1.0, un)
    if ref is not None:
        np.testing.assert_allclose(u, ref, atol=1e-4)
    # its active rows are a guess the active-set kernel certifies at once
    got = safety_jit.active_set(A, b, w, 1.0, un, E, V, 1, 1e-9)
    assert got[0] == 0
    np.testing.assert_allclose(got[1], u, atol=1e-9)


@settings(max_examples=100)
@given(qps(), st.integers(0, 2**31 - 1))
def test_the_active_set_kernel_is_the_reference_iteration(qp, seed):
    from controllers import safety_active

    A, b, w, un = qp
    rng = np.random.default_rng(seed)
    E0, V0 = rng.random(len(b)) < 0.2, rng.random(len(b)) < 0.1
    status, u, _, _ = safety_jit.active_set(A, b, w, 1.0, un, E0, V0, 6, 1e-9)
    ref = safety_active.active_set(A, b, w, 1.0, un, E0, V0, 6, 1e-9)
    if status == 0:
        assert safety_solve.kkt_residual(A, b, w, 1.0, un, u) < 1e-7
    if ref is not None and status == 0:
        np.testing.assert_allclose(u, ref[0], atol=1e-8)
    if ref is None:
        assert status != 0 or safety_solve.kkt_residual(A, b, w, 1.0, un, u) < 1e-7


def _frames(seed: int, n: int, m: int, steps: int):
    """A short random sequence of frames: defenders and attackers crowding one corner."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([1.0, 1.0], [8.0, 8.0], size=(n, 2))
    att = rng.uniform([1.0, 1.0], [8.0, 8.0], size=(m, 2))
    for _ in range(steps):
        vel = rng.normal(size=(m, 2))
        un = rng.normal(size=(n, 2)) * 2.5
        target = np.where(rng.random(n) < 0.3, rng.integers(0, m, n), -1).astype(np.intp)
        yield x.copy(), att.copy(), vel, int(rng.integers(0, m)), un, target
        x = np.clip(x + 0.05 * un, 0.5, 29.0)
        att = np.clip(att + 0.05 * vel, 0.5, 29.0)


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_frame_is_the_reference_filter(monkeypatch, seed):
    """Frame after frame (each QP warm-started from the last), the compiled path and the numpy
    reference give the same command, the same decisions and the same counters."""
    fast = SafetyFilter(Params(), SafetyParams(), paper_outline(), GOAL_FRAMES)
    ref = SafetyFilter(Params(), SafetyParams(), paper_outline(), GOAL_FRAMES)
    n, m = 2 + seed % 4, 1 + seed % 5
    for x, att, vel, h, un, tgt in _frames(seed, n, m, 40):
        a = fast.filter(x, att, vel, h, un, tgt)
        monkeypatch.setattr(safety_jit, "ENABLED", False)
        r = ref.filter(x, att, vel, h, un, tgt)
        monkeypatch.setattr(safety_jit, "ENABLED", True)
        assert (a.solved, a.failed) == (r.solved, r.failed)
        np.testing.assert_allclose(a.u, r.u, atol=1e-7)
        assert (a.rows is None) == (r.rows is None)
        if a.rows is not None and r.rows is not None:
            np.testing.assert_array_equal(a.rows.keys(), r.rows.keys())
            np.testing.assert_allclose(a.rows.b, r.rows.b, atol=1e-12)
            np.testing.assert_allclose(a.rows.dense, r.rows.dense, atol=1e-12)
            np.testing.assert_allclose(a.slack, r.slack, atol=1e-7)
            np.testing.assert_array_equal(a.movers, r.movers)
    assert fast.stats.solves == ref.stats.solves and fast.stats.frames == ref.stats.frames
    assert fast.stats.solves > 0 and fast.stats.active_set + fast.stats.dual > 0  # it ran
    assert fast.stats.failures == ref.stats.failures == 0
    assert fast.stats.slack_rows == ref.stats.slack_rows
    np.testing.assert_allclose(fast.stats.slack_max, ref.stats.slack_max, atol=1e-7)


def test_a_qp_beyond_the_compiled_solvers_goes_to_piqp():
    """One defender among 60 touching attackers: more soft rows need a slack than the dual
    method keeps (48), so the frame falls back to the reference path and piqp, counted as
    such, with the same answer as the reference path alone."""
    ang = np.linspace(0.0, 2 * np.pi, 60, endpoint=False)
    att = np.column_stack([30.0 + 0.7 * np.cos(ang), 15.0 + 0.7 * np.sin(ang)])
    x = np.array([[30.0, 15.0]])
    f = SafetyFilter(Params(), SafetyParams(), paper_outline())
    res = f.filter(x, att, np.zeros_like(att), None, np.array([[1.0, 0.5]]))
    assert res.solved and not res.failed
    st_ = f.stats
    assert (st_.active_set, st_.dual, st_.solves) == (0, 0, 1)  # piqp's
    assert safety_solve.kkt_residual(*_qp_of(f, res), res.u.reshape(-1)) < 1e-6


def _qp_of(f: SafetyFilter, res):
    A, b, w, _ = f.dense(res.rows, res.movers)
    return A, b, w, f.safety.slack_quadratic, np.array([1.0, 0.5])



@pytest.mark.parametrize("where", ["defender", "attacker", "velocity", "command"])
@pytest.mark.parametrize("enabled", [True, False])
def test_non_finite_input_is_refused_by_name(monkeypatch, where, enabled):
    """A NaN anywhere in the frame is a one-line error naming the input and its row, on the
    compiled path and on the reference path alike."""
    x, att = np.array([[5.0, 5.0], [5.5, 5.0]]), np.array([[6.0, 5.0]])
    vel, un = np.zeros((1, 2)), np.array([[1.0, 0.0], [0.0, 0.0]])
    {"defender": x, "attacker": att, "velocity": vel, "command": un}[where][0, 0] = np.nan
    name = {"defender": "defender positions", "attacker": "attacker positions",
            "velocity": "attacker velocities", "command": "u_nom"}[where]
    monkeypatch.setattr(safety_jit, "ENABLED", enabled)
    f = SafetyFilter(Params(), SafetyParams(), paper_outline())
    with pytest.raises(ValueError, match=f"{name} row 0 is \\[nan, "):
        f.filter(x, att, vel, 0, un, np.array([-1, -1]))
