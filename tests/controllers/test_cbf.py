"""The ellipsoidal CBF (paper §5.2, eqs. 30-36) against hand-computed values and the maths."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.cbf import cbf_filter, ellipse, grad_h, h
from controllers.params import CbfSolver

D = 0.01  # the paper's minor axis
SQ2 = math.sqrt(2.0)
Z = np.zeros(2)


def v(x: float, y: float) -> np.ndarray:
    return np.array([x, y], dtype=float)


# ---------------------------------------------------------------- h and P (eqs. 30-35)

# (X1, X2, d, X, expected h) worked by hand from h = 1 − α²/(l/2)² − β²/(d/2)²
HAND = [
    # axis-aligned, l = 4 (a = 2)
    (v(0, 0), v(4, 0), D, v(2, 0), 1.0),  # centre
    (v(0, 0), v(4, 0), D, v(0, 0), 0.0),  # vertex X1
    (v(0, 0), v(4, 0), D, v(4, 0), 0.0),  # vertex X2
    (v(0, 0), v(4, 0), D, v(2, D / 2), 0.0),  # minor-axis extreme
    (v(0, 0), v(4, 0), D, v(2, -D / 2), 0.0),
    (v(0, 0), v(4, 0), D, v(3, 0), 0.75),  # α = 1: 1 − 1/4
    (v(0, 0), v(4, 0), D, v(2, D), -3.0),  # β = d: 1 − 4
    (v(0, 0), v(4, 0), 2.0, v(3, 0.5), 0.5),  # 1 − 1/4 − 1/4
    (v(0, 0), v(4, 0), 2.0, v(6, 0), -3.0),  # beyond the vertex: 1 − 16/4
    # rotated 45°: l = 2√2, a = √2, e = (1, 1)/√2, n = (−1, 1)/√2
    (v(1, 1), v(3, 3), D, v(2, 2), 1.0),
    (v(1, 1), v(3, 3), D, v(1, 1), 0.0),
    (v(1, 1), v(3, 3), D, v(3, 3), 0.0),
    (v(1, 1), v(3, 3), D, v(2 - D / 2 / SQ2, 2 + D / 2 / SQ2), 0.0),
    (v(1, 1), v(3, 3), D, v(2.5, 2.5), 0.75),  # α = √2/2: 1 − 0.5/2
    (v(1, 1), v(3, 3), D, v(2 + D / SQ2, 2 - D / SQ2), -3.0),
    (v(1, 1), v(3, 3), 1.0, v(2.5, 1.5), -1.0),  # β = −1/√2: 1 − 0.5/0.25
    # x1 = x2 (where the paper's arctan breaks)
    (v(5, 0), v(5, 6), D, v(5, 3), 1.0),
    (v(5, 0), v(5, 6), D, v(5, 6), 0.0),
    (v(5, 0), v(5, 6), D, v(5 + D / 2, 3), 0.0),
    (v(5, 0), v(5, 6), D, v(5, 4.5), 0.75),
]


@pytest.mark.parametrize(("X1", "X2", "d", "X", "expected"), HAND)
def test_h_hand_computed(X1, X2, d, X, expected):
    assert h(X, X1, X2, d) == pytest.approx(expected, abs=1e-9)
    # the ellipse is the same with the two players swapped
    assert h(X, X2, X1, d) == pytest.approx(expected, abs=1e-9)


def test_h_negative_outside_and_positive_inside_between_the_players():
    X1, X2 = v(10, 10), v(20, 14)
    assert h(v(15, 12), X1, X2, D) > 0  # on the pass line, between the players
    assert h(v(15, 12.1), X1, X2, D) < 0  # 10 cm off the line
    assert h(v(22, 14.8), X1, X2, D) < 0  # on the line's extension beyond the puck holder


@pytest.mark.parametrize(
    ("X1", "X2", "d"),
    [
        (v(0, 0), v(4, 0), D),
        (v(1, 1), v(3, 3), D),
        (v(5, 0), v(5, 6), 0.3),
        (v(7, 2), v(1, 9), 1.0),
    ],
)
def test_P_matches_eq31_and_is_spd_with_the_axes_eigenvalues(X1, X2, d):
    el = ellipse(X1, X2, d)
    length = float(np.hypot(*(X2 - X1)))
    theta = math.atan2(X2[1] - X1[1], X2[0] - X1[0])  # eq. 33, fine in a test
    ia, ib = 1 / (length / 2) ** 2, 1 / (d / 2) ** 2
    eq31 = np.array(
        [
            [
                math.cos(theta) ** 2 * ia + math.sin(theta) ** 2 * ib,
                math.sin(2 * theta) / 2 * (ia - ib),
            ],
            [
                math.sin(2 * theta) / 2 * (ia - ib),
                math.sin(theta) ** 2 * ia + math.cos(theta) ** 2 * ib,
            ],
        ]
    )
    np.testing.assert_allclose(el.P, eq31, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(el.P, el.P.T)
    np.testing.assert_allclose(np.linalg.eigvalsh(el.P), sorted([ia, ib]), rtol=1e-10)
    np.testing.assert_allclose(el.centre, (X1 + X2) / 2)
    assert el.l == pytest.approx(length)
    assert (el.cos, el.sin) == pytest.approx((math.cos(theta), math.sin(theta)))
    # eq. 30 from the matrix agrees with h
    X = v(3.3, 2.1)
    r = X - el.centre
    assert h(X, X1, X2, d) == pytest.approx(1 - r @ el.P @ r, rel=1e-12)


def test_ellipse_is_frozen():
    el = ellipse(v(0, 0), v(4, 0), D)
    with pytest.raises(dataclasses.FrozenInstanceError):
        el.l = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        el.P[0, 0] = 0.0


# ---------------------------------------------------------------- gradients


def _fd(X, X1, X2, d, eps):
    pts = [X, X1, X2]
    out = []
    for which in range(3):
        g = np.zeros(2)
        for k in range(2):
            plus = [p.copy() for p in pts]
            minus = [p.copy() for p in pts]
            plus[which][k] += eps
            minus[which][k] -= eps
            g[k] = (h(*plus, d) - h(*minus, d)) / (2 * eps)
        out.append(g)
    return out


@st.composite
def near_ellipse(draw, min_length=1.0):
    """X1, X2 with l well above d, and X within about two axes of the ellipse."""
    x1 = np.array([draw(st.floats(0, 60)), draw(st.floats(0, 30))])
    length = draw(st.floats(min_length, 20))
    phi = draw(st.floats(-math.pi, math.pi))
    e = np.array([math.cos(phi), math.sin(phi)])
    n = np.array([-e[1], e[0]])
    d = draw(st.sampled_from([0.01, 0.05, 0.3]))
    x2 = x1 + length * e
    s, t = draw(st.floats(-2, 2)), draw(st.floats(-2, 2))
    x = (x1 + x2) / 2 + s * (length / 2) * e + t * (d / 2) * n
    return x, x1, x2, d


@settings(max_examples=150, deadline=None)
@given(near_ellipse())
def test_gradients_match_central_differences(case):
    X, X1, X2, d = case
    g = grad_h(X, X1, X2, d)
    fd = _fd(X, X1, X2, d, eps=1e-4 * d)
    scale = 8.0 / d  # |∂h/∂X| ≈ 2|β|/b² ≤ 2·2b/b² = 8/d here
    for gi, fi in zip(g, fd, strict=True):
        np.testing.assert_allclose(gi, fi, rtol=1e-5, atol=1e-6 * scale)


@settings(max_examples=100, deadline=None)
@given(near_ellipse())
def test_gradients_sum_to_zero_translation_invariance(case):
    g, g1, g2 = grad_h(*case)
    np.testing.assert_allclose(g + g1 + g2, 0.0, atol=1e-9 * (1 + np.abs(g).max()))


def test_gradient_wrt_X_is_minus_2Pr():
    X1, X2, X = v(1, 2), v(7, 5), v(4.1, 3.6)
    el = ellipse(X1, X2, D)
    np.testing.assert_allclose(grad_h(X, X1, X2, D)[0], -2 * el.P @ (X - el.centre), rtol=1e-12)


# ---------------------------------------------------------------- degenerate inputs


@pytest.mark.parametrize("X1", [v(3, 4), v(0, 0)])
def test_receiver_on_puck_holder_is_a_circle_of_diameter_d(X1):
    # documented rule: l is floored at d, the ellipse becomes the circle of diameter d
    for X, expected in [(X1, 1.0), (X1 + v(D / 2, 0), 0.0), (X1 + v(0, -D), -3.0)]:
        assert h(X, X1, X1.copy(), D) == pytest.approx(expected, abs=1e-9)
    el = ellipse(X1, X1.copy(), D)
    np.testing.assert_allclose(el.P, np.eye(2) * 4 / D**2)
    assert (el.l, el.cos, el.sin) == (D, 1.0, 0.0)
    for g in grad_h(X1 + v(0.003, 0.001), X1, X1.copy(), D):
        assert np.all(np.isfinite(g))


def test_floored_length_gradients_match_differences_and_h_is_continuous_at_l_equal_d():
    X1, X2 = v(2, 2), v(2 + D / 3, 2)  # l < d: circle around the midpoint
    X = (X1 + X2) / 2 + v(0.004, -0.002)
    for gi, fi in zip(grad_h(X, X1, X2, D), _fd(X, X1, X2, D, eps=1e-7), strict=True):
        np.testing.assert_allclose(gi, fi, rtol=1e-5, atol=1e-3)
    X = v(0.006, 2.003)  # near the circle/ellipse of l = d around (d/2, 2)
    below = h(X, v(0, 2), v(D * (1 - 1e-9), 2), D)
    above = h(X, v(0, 2), v(D * (1 + 1e-9), 2), D)
    assert below == pytest.approx(0.6, abs=1e-6)
    assert below == pytest.approx(above, abs=1e-7)


@pytest.mark.parametrize(
    ("X", "X1", "X2", "d", "V"),
    [
        (v(3, 4), v(3, 4), v(3, 4), D, 0.0),  # all three on top of each other
        (v(0, 0), v(0, 0), v(5, 5), D, 0.0),  # X on the receiver
        (v(0, 0), v(0, 0), v(5, 5), D, 1e6),  # huge attacker speeds
        (v(1, 9), v(0, 0), v(5, 5), 1e6, 30.0),  # huge d
        (v(2.5, 2.5), v(0, 0), v(5, 5), D, 50.0),  # X at the centre
        (v(40, -3), v(0, 0), v(1e-9, 0), D, 5.0),  # nearly coincident pair, far defender
    ],
)
@pytest.mark.parametrize("vmax", [None, 3.0])
@pytest.mark.parametrize("solver", list(CbfSolver))
def test_degenerate_inputs_give_finite_output(X, X1, X2, d, V, vmax, solver):
    V1, V2 = v(V, -V), v(-V / 3, V / 2)
    res = cbf_filter(v(1, -2), X, X1, X2, V1, V2, d, vmax=vmax, solver=solver)
    assert np.all(np.isfinite(res.u)) and math.isfinite(res.h) and math.isfinite(res.constraint)
    if vmax is not None:
        assert np.hypot(*res.u) <= vmax + 1e-9
    assert all(np.all(np.isfinite(g)) for g in grad_h(X, X1, X2, d))


def test_defender_at_the_centre_keeps_u_nom():
    # ∂h/∂X = 0 there and h = 1, so the row reads 0·u ≥ −γ: always satisfied
    X1, X2 = v(0, 0), v(6, 2)
    res = cbf_filter(v(2, 1), (X1 + X2) / 2, X1, X2, v(1, 1), v(-1, 0), D)
    np.testing.assert_array_equal(res.u, v(2, 1))
    assert (res.h, res.active, res.failed) == (1.0, False, False)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"d": 0.0}, "d must be"),
        ({"d": 1e-9}, "d must be"),
        ({"d": float("nan")}, "d must be"),
        ({"X": v(np.nan, 1)}, "X must be"),
        ({"V1": np.zeros(3)}, "V1 must be"),
        ({"alpha_gain": -1.0}, "alpha_gain"),
        ({"vmax": 0.0}, "vmax"),
        ({"solver": "osqp"}, "solver"),
    ],
)
def test_invalid_inputs_raise_value_error(kwargs, match):
    args = {"u_nom": v(1, 0), "X": v(1, 1), "X1": v(0, 0), "X2": v(4, 0), "V1": Z, "V2": Z}
    args["d"] = D
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        cbf_filter(**args)
