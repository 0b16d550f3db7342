"""The CBF filter (eq. 36 inside u = argmin ‖u − u_nom‖²): closed form, piqp, speed polygon."""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import cbf
from controllers.cbf import cbf_filter, cbf_slack, grad_h, h
from controllers.params import CbfSolver

D = 0.01


def v(x: float, y: float) -> np.ndarray:
    return np.array([x, y], dtype=float)


def scaled_row(X, X1, X2, V1, V2, d, gamma=1.0):
    """â, b̂ of eq. 36 built here from h and its gradients: ∂h/∂X·u ≥ −γh − ∂h/∂X1·V1 − ∂h/∂X2·V2."""
    g, g1, g2 = grad_h(X, X1, X2, d)
    b = -gamma * h(X, X1, X2, d) - g1 @ V1 - g2 @ V2
    norm = np.linalg.norm(g)
    return g / norm, b / norm


def random_case(rng: np.random.Generator, spread: float = 2.0):
    x1 = rng.uniform([0, 0], [30, 30])
    length = rng.uniform(1.0, 15.0)
    phi = rng.uniform(-math.pi, math.pi)
    e = np.array([math.cos(phi), math.sin(phi)])
    x2 = x1 + length * e
    d = rng.choice([0.01, 0.1, 0.5])
    # defender within a few metres of the pass line, most of the time outside the ellipse
    x = (
        (x1 + x2) / 2
        + rng.uniform(-0.7, 0.7) * length * e
        + rng.normal(0, spread) * e[::-1] * [-1, 1]
    )
    return {
        "u_nom": rng.normal(0, 2, 2),
        "X": x,
        "X1": x1,
        "X2": x2,
        "V1": rng.normal(0, 3, 2),
        "V2": rng.normal(0, 3, 2),
        "d": float(d),
        "alpha_gain": float(rng.choice([0.5, 1.0, 3.0])),
    }


def row_of(case):
    return scaled_row(
        case["X"], case["X1"], case["X2"], case["V1"], case["V2"], case["d"], case["alpha_gain"]
    )


# ---------------------------------------------------------------- one constraint


def test_closed_form_agrees_with_piqp_and_satisfies_kkt():
    rng = np.random.default_rng(20240601)
    n_active = 0
    for _ in range(200):
        case = random_case(rng)
        cf = cbf_filter(**case, solver=CbfSolver.CLOSED_FORM)
        qp = cbf_filter(**case, solver=CbfSolver.PIQP)
        assert not cf.failed and not qp.failed
        np.testing.assert_allclose(cf.u, qp.u, atol=1e-6)
        a, b = row_of(case)
        for res in (cf, qp):
            assert a @ res.u - b >= -1e-7
            assert res.constraint == pytest.approx(a @ res.u - b, abs=1e-9)
        # KKT of min ‖u − u_nom‖² s.t. a·u ≥ b: u − u_nom = λ a, λ ≥ 0, λ (a·u − b) = 0
        step = cf.u - case["u_nom"]
        lam = step @ a
        np.testing.assert_allclose(step, lam * a, atol=1e-9)
        assert lam >= -1e-12
        assert abs(lam * (a @ cf.u - b)) <= 1e-9
        assert cf.active == (a @ case["u_nom"] < b)
        n_active += cf.active
    assert 40 < n_active < 200  # both branches were exercised


def test_hand_made_case_projects_onto_the_constraint_line():
    # defender 1 m above the middle of a horizontal pass line, attackers still: h = 1 − (1/b)²,
    # ∂h/∂X = (0, −2/b²) → â = (0, −1), b̂ = −h/(2/b²) = (1/b² − 1)/(2/b²) ≈ 1/2
    X1, X2, X = v(0, 0), v(4, 0), v(2, 1)
    b2 = (D / 2) ** 2
    res = cbf_filter(v(0, 0), X, X1, X2, np.zeros(2), np.zeros(2), D)
    expected_speed = (1 / b2 - 1) / (2 / b2)
    np.testing.assert_allclose(res.u, [0.0, -expected_speed], atol=1e-12)
    assert res.active and not res.failed
    # a command already heading to the line by more than enough is left alone
    res = cbf_filter(v(0.3, -2.0), X, X1, X2, np.zeros(2), np.zeros(2), D)
    np.testing.assert_array_equal(res.u, [0.3, -2.0])
    assert not res.active


def test_attacker_velocity_enters_the_constraint():
    # the puck holder drifting up carries the ellipse towards a defender above it: less needed
    X1, X2, X = v(0, 0), v(4, 0), v(2, 1)
    still = cbf_filter(v(0, 1), X, X1, X2, np.zeros(2), np.zeros(2), D)
    rising = cbf_filter(v(0, 1), X, X1, X2, v(0, 0.5), v(0, 0.5), D)
    assert still.active and rising.active
    # both ends move up at 0.5 m/s: the ellipse translates, so the defender needs 0.5 m/s less
    assert rising.u[1] == pytest.approx(still.u[1] + 0.5, abs=1e-9)


def test_filter_keeps_the_defender_in_the_ellipse_forward_invariance():
    # Euler steps of Ẋ = u with moving attackers: h stays ≥ 0 up to the step's O(dt²) error
    X1, X2, V1, V2 = v(10, 10), v(18, 13), v(1.0, -0.5), v(-0.5, 1.2)
    d = 0.5
    X = (X1 + X2) / 2 + v(0.5, 0.0)
    dt = 1e-3
    worst = 1.0
    for _ in range(2000):
        res = cbf_filter(v(0, -3.0), X, X1, X2, V1, V2, d)  # u_nom pulls it out
        X, X1, X2 = X + dt * res.u, X1 + dt * V1, X2 + dt * V2
        worst = min(worst, h(X, X1, X2, d))
    assert worst >= -1e-3
    # without the filter it would leave: 6 m at 3 m/s along −y
    assert h(X + v(0, -6.0), X1, X2, d) < -1


def test_cbf_slack_matches_result_and_flags_a_clamped_command():
    X1, X2, X = v(0, 0), v(4, 0), v(2, 2)
    res = cbf_filter(v(0, 0), X, X1, X2, np.zeros(2), np.zeros(2), D)
    assert cbf_slack(res.u, X, X1, X2, np.zeros(2), np.zeros(2), D) == pytest.approx(
        res.constraint, abs=1e-12
    )
    assert res.constraint == pytest.approx(0.0, abs=1e-9)
    clamped = res.u * 0.5  # what a 3 m/s clamp does to a large CBF command
    assert cbf_slack(clamped, X, X1, X2, np.zeros(2), np.zeros(2), D) < 0


# ---------------------------------------------------------------- solver failure


@pytest.mark.parametrize("vmax", [None, 1.0])
@pytest.mark.parametrize("failure", ["raise", "none", "nan"])
def test_piqp_failure_falls_back_without_raising(monkeypatch, vmax, failure):
    def broken(*args, **kwargs):
        if failure == "raise":
            raise RuntimeError("solver exploded")
        return None if failure == "none" else np.array([np.nan, 0.0])

    monkeypatch.setattr(qpsolvers, "solve_qp", broken)
    u_nom = v(3.0, 4.0)
    res = cbf_filter(
        u_nom, v(2, 1), v(0, 0), v(4, 0), np.zeros(2), np.zeros(2), D, vmax=vmax, solver="piqp"
    )
    assert res.failed
    assert np.all(np.isfinite(res.u))
    if vmax is None:
        np.testing.assert_array_equal(res.u, u_nom)
    else:  # u_nom projected onto the speed polygon (the QP without its CBF row)
        assert np.max(cbf._NORMALS @ res.u) <= vmax * math.cos(math.pi / 32) + 1e-12
        t = np.linspace(0, 1, 201)[:, None]
        V = vmax * cbf._VERTS
        boundary = (V[:, None, :] + t * (np.roll(V, -1, axis=0) - V)[:, None, :]).reshape(-1, 2)
        nearest = np.min(np.linalg.norm(boundary - u_nom, axis=1))
        assert np.linalg.norm(res.u - u_nom) <= nearest + 1e-12


# ---------------------------------------------------------------- speed limit inside the QP


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), vmax=st.sampled_from([1.0, 3.0]))
def test_speed_polygon_result_never_exceeds_vmax_and_matches_piqp(seed, vmax):
    case = random_case(np.random.default_rng(seed), spread=1.0)
    cf = cbf_filter(**case, vmax=vmax)
    qp = cbf_filter(**case, vmax=vmax, solver=CbfSolver.PIQP)
    for res in (cf, qp):
        assert np.hypot(*res.u) <= vmax + 1e-9
    a, b = row_of(case)
    polygon_best = vmax * np.max(cbf._VERTS @ a)
    assert cf.failed == qp.failed == (polygon_best < b)
    if cf.failed:
        # fallback: the polygon point that does the most for the constraint
        assert a @ cf.u == pytest.approx(polygon_best, abs=1e-12)
    else:
        assert a @ cf.u - b >= -1e-7
        np.testing.assert_allclose(cf.u, qp.u, atol=1e-6)


def _grid_optimum(u_nom, a, b, vmax, n=601):
    g = np.linspace(-vmax, vmax, n)
    U = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    ok = (U @ a >= b) & np.all(U @ cbf._NORMALS.T <= vmax * math.cos(math.pi / 32), axis=1)
    f = np.sum((U[ok] - u_nom) ** 2, axis=1)
    return U[ok][np.argmin(f)], float(f.min())


@pytest.mark.parametrize("seed", range(8))
def test_speed_polygon_result_beats_a_brute_force_grid(seed):
    rng = np.random.default_rng(seed)
    while True:  # a feasible case whose nominal command is too fast or violates the CBF
        case = random_case(rng, spread=0.5)
        case["u_nom"] = rng.normal(0, 3, 2)
        res = cbf_filter(**case, vmax=2.0)
        if not res.failed and not np.allclose(res.u, case["u_nom"]):
            break
    a, b = row_of(case)
    u_grid, f_grid = _grid_optimum(case["u_nom"], a, b, 2.0)
    f_ours = float(np.sum((res.u - case["u_nom"]) ** 2))
    assert f_ours <= f_grid + 1e-9
    # strict convexity: f(y) − f* ≥ |y − u*|² for feasible y, so the grid point is close to ours
    assert np.linalg.norm(u_grid - res.u) <= math.sqrt(f_grid - f_ours + 1e-12) + 1e-9


def test_speed_polygon_keeps_a_slow_feasible_command():
    X1, X2, X = v(0, 0), v(4, 0), v(2, 0.001)  # inside the ellipse
    res = cbf_filter(v(0.2, -0.1), X, X1, X2, np.zeros(2), np.zeros(2), D, vmax=3.0)
    np.testing.assert_array_equal(res.u, [0.2, -0.1])
    assert not res.active and not res.failed


def test_speed_polygon_infeasible_case_goes_flat_out_towards_the_line():
    # 10 m above a still pass line with α(h) = h needs ~5 m/s downwards; 3 m/s is all there is
    X1, X2, X = v(0, 0), v(40, 0), v(20, 10)
    res = cbf_filter(v(1, 1), X, X1, X2, np.zeros(2), np.zeros(2), D, vmax=3.0)
    assert res.failed and res.active
    np.testing.assert_allclose(res.u, [0.0, -3.0], atol=1e-12)  # vertex 24 of 32 points down
    assert res.constraint < 0
