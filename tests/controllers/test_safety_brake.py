"""The braking-aware defender–defender rows (controllers/safety_brake.py) against their equations:
the barrier's time derivative by finite differences along the double integrator, a hand-computed
pair, forward invariance of h ≥ 0 under the rows' own condition (hypothesis), the rows' linear form
in the command, the tracking polygon, and the filter with the option on and off."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import safety_brake as sbk
from controllers.geometry import paper_outline
from controllers.params import Params
from controllers.safety import SafetyFilter, SafetyParams
from controllers.safety_rows import Kind

coord = st.floats(-6.0, 6.0, allow_nan=False)
vel = st.floats(-7.0, 7.0, allow_nan=False)
acc = st.floats(-4.0, 4.0, allow_nan=False)


def h_of(dp: np.ndarray, dv: np.ndarray, gap: float, accel: float) -> float:
    """The barrier written out: √(2A(‖Δp‖ − D_s)) + Δp·Δv/‖Δp‖."""
    d = math.hypot(*dp)
    assert d - gap >= sbk.NEAR
    return math.sqrt(2.0 * accel * (d - gap)) + float(dp @ dv) / d


@settings(max_examples=200, deadline=None)
@given(coord, coord, vel, vel, acc, acc, acc, acc, st.floats(1.0, 8.0))
def test_hdot_is_the_derivative_along_the_double_integrator(px, py, vx, vy, a0x, a0y, a1x,
                                                            a1y, accel):
    """ḣ = q + e·(aᵢ − aⱼ), checked by a central difference of h along the exact motion
    Δp(t) = Δp + tΔv + ½t²Δa, Δv(t) = Δv + tΔa."""
    gap = 0.95
    dp, dv = np.array([px, py]), np.array([vx, vy])
    norm = math.hypot(px, py)
    if norm < gap + 0.2:  # keep d − D_s ≥ 0.2 (the barrier's domain), same direction
        dp = (gap + 0.2 + norm) * (dp / norm if norm > 0 else np.array([1.0, 0.0]))
    da = np.array([a0x - a1x, a0y - a1y])
    h, q, e = sbk.brake_barrier(dp[None], dv[None], gap, accel)
    assert h[0] == pytest.approx(h_of(dp, dv, gap, accel), rel=1e-12, abs=1e-12)
    eps = 1e-5
    hp = h_of(dp + eps * dv + 0.5 * eps**2 * da, dv + eps * da, gap, accel)
    hm = h_of(dp - eps * dv + 0.5 * eps**2 * da, dv - eps * da, gap, accel)
    assert (hp - hm) / (2 * eps) == pytest.approx(q[0] + e[0] @ da, rel=1e-5, abs=1e-5)


def test_hand_computed_pair():
    """Δp = (2, 0), Δv = (−1, 1), D_s = 1, A = 2: d − D_s = 1, √(2·2·1) = 2, e = (1, 0),
    e·Δv = −1, so h = 2 − 1 = 1; q = A(e·Δv)/2 + (‖Δv‖² − (e·Δv)²)/d = −1 + 1/2 = −1/2. The row
    with γ = 1, τ = 0.25: (e/√2)·(uᵢ − uⱼ) ≥ (−1 − 0.25·(1 − 1/2))/√2 = −1.125/√2."""
    h, q, e = sbk.brake_barrier(np.array([[2.0, 0.0]]), np.array([[-1.0, 1.0]]), 1.0, 2.0)
    assert (h[0], q[0]) == (pytest.approx(1.0), pytest.approx(-0.5))
    np.testing.assert_allclose(e, [[1.0, 0.0]])
    x = np.array([[2.0, 0.0], [0.0, 0.0]])
    v = np.array([[-1.0, 1.0], [0.0, 0.0]])
    i1, i2, a1, a2, b, kind, tag = sbk.brake_rows(x, v, np.array([[0, 1]]), 1.0, 2.0, 1.0, 0.25)
    r2 = math.sqrt(2.0)
    np.testing.assert_allclose(a1, [[1 / r2, 0.0]])
    np.testing.assert_allclose(a2, [[-1 / r2, 0.0]])
    assert b[0] == pytest.approx(-1.125 / r2)
    assert (i1[0], i2[0], tag[0]) == (0, 1, 0)


def test_h_nonnegative_is_exactly_being_able_to_stop():
    """Closing at s from d, braking at A stops at d − s²/(2A): h ≥ 0 iff that is ≥ D_s."""
    gap, accel = 0.95, 4.4
    for d in (1.0, 2.0, 5.0):
        for s in (0.5, 2.0, 4.0, 7.0):
            h, _, _ = sbk.brake_barrier(np.array([[d, 0.0]]), np.array([[-s, 0.0]]), gap, accel)
            assert (h[0] >= 0) == (d - s * s / (2 * accel) >= gap - 1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(1.2, 8.0), st.floats(0.0, 7.0), st.floats(-3.0, 3.0), st.floats(2.0, 6.0),
       st.floats(0.5, 3.0))
def test_the_rows_condition_keeps_the_pair_apart(d0, closing, side, accel, gamma):
    """Forward invariance: a pair starting with h ≥ 0 and accelerating along e just enough for
    ``q + e·Δa ≥ −γ h`` never closes below D_s − NEAR (where the barrier's root, continued by its
    tangent below NEAR, reaches zero; integrated at 1 ms), and the acceleration that takes
    never exceeds A (the barrier's budget)."""
    gap = 0.95
    dp, dv = np.array([d0, 0.0]), np.array([-closing, side])
    h, _, _ = sbk.brake_barrier(dp[None], dv[None], gap, accel)
    if h[0] < 0:  # start inside the safe set only
        dv = np.array([-min(closing, 0.99 * math.sqrt(2 * accel * (d0 - gap))), side])
    dt, worst, used = 1e-3, math.inf, 0.0
    for _ in range(4000):
        h, q, e = sbk.brake_barrier(dp[None], dv[None], gap, accel)
        need = max(0.0, -gamma * h[0] - q[0])  # the least e·Δa the row allows
        used = max(used, need)
        da = need * e[0]
        dp = dp + dt * dv + 0.5 * dt * dt * da
        dv = dv + dt * da
        worst = min(worst, math.hypot(*dp))
    assert worst >= gap - sbk.NEAR - 1e-3
    assert used <= accel * (1 + 1e-3) + 1e-6


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(coord, coord, vel, vel, vel, vel), min_size=2, max_size=5))
def test_rows_are_the_condition_with_the_tracked_acceleration(pts):
    """a1·uᵢ + a2·uⱼ − b = (τ/√2)(q + e·Δa + γh) with a = (u − v)/τ, for any command."""
    arr = np.array(pts)
    x, v, u = arr[:, :2] + 3.0 * np.arange(len(arr))[:, None], arr[:, 2:4], arr[:, 4:6]
    n, tau, gamma, gap, accel = len(x), 0.25, 1.5, 0.95, 4.4
    pairs = np.column_stack(np.triu_indices(n, 1))
    i1, i2, a1, a2, b, _, _ = sbk.brake_rows(x, v, pairs, gap, accel, gamma, tau)
    lhs = (a1 * u[i1]).sum(1) + (a2 * u[i2]).sum(1) - b
    h, q, e = sbk.brake_barrier(x[i1] - x[i2], v[i1] - v[i2], gap, accel)
    da = (u[i1] - v[i1] - u[i2] + v[i2]) / tau
    want = tau / math.sqrt(2) * (q + (e * da).sum(1) + gamma * h)
    np.testing.assert_allclose(lhs, want, atol=1e-9)
    np.testing.assert_allclose(np.hypot(a1[:, 0], a1[:, 1]) ** 2 * 2, 1.0)


def test_tracking_polygon_is_inside_the_unsaturated_disc():
    """The polygon's vertices lie on |u − v| = τ a_max and its edges' midpoints at the apothem;
    inside it ``saturated`` is (u − v)/τ, outside it is clipped to a_max along u − v."""
    v = np.array([[1.0, -2.0]])
    reach = 0.25 * 4.4
    i, _, a, _, b, _, tag = sbk.track_rows(v, np.array([0]), reach)
    assert len(b) == sbk.SIDES and sorted(tag.tolist()) == list(range(1, sbk.SIDES + 1))
    ang = 2 * np.pi * (np.arange(sbk.SIDES) + 0.5) / sbk.SIDES
    verts = v + reach * np.column_stack([np.cos(ang), np.sin(ang)])
    slack = a @ verts.T - b[:, None]  # every vertex satisfies every edge, two with equality
    assert slack.min() >= -1e-12
    np.testing.assert_allclose(np.sort(slack, axis=1)[:, :2], 0.0, atol=1e-12)
    inside = v + 0.9 * reach * np.array([[0.6, 0.8]])
    np.testing.assert_allclose(sbk.saturated(inside, v, 0.25, 4.4), (inside - v) / 0.25)
    far = v + np.array([[3.0, 4.0]])
    np.testing.assert_allclose(sbk.saturated(far, v, 0.25, 4.4), [[4.4 * 0.6, 4.4 * 0.8]])


def test_failing_pairs_uses_the_real_accelerations():
    """A rear defender 3 m behind a front one, closing at 4 m/s (h = √(2·4.4·2.05) − 4 > 0), both
    commanded ahead along −x, the front one faster: the single-integrator view sees the
    commands separating them at 0.5 m/s, yet both accelerations saturate at a_max along −x,
    Δa = 0, and ``q + γh < 0``: the pair fails. The rear one commanded to stop (its real braking
    a_max) brings e·Δa to 2 a_max, which holds."""
    x = np.array([[0.0, 0.0], [3.0, 0.0]])
    v = np.array([[-1.0, 0.0], [-5.0, 0.0]])
    u = np.array([[-7.0, 0.0], [-6.5, 0.0]])
    h, q, e = sbk.brake_barrier(x[:1] - x[1:], v[:1] - v[1:], 0.95, 4.4)
    assert h[0] > 0 and q[0] + h[0] < 0
    np.testing.assert_allclose(sbk.saturated(u, v, 0.25, 4.4), [[-4.4, 0.0], [-4.4, 0.0]])
    got = sbk.failing_pairs(x, v, u, 0.95, 4.4, 1.0, 0.25, 4.4, 1e-6)
    np.testing.assert_array_equal(got, [[0, 1]])
    stop = np.array([[-7.0, 0.0], [0.0, 0.0]])
    assert len(sbk.failing_pairs(x, v, stop, 0.95, 4.4, 1.0, 0.25, 4.4, 1e-6)) == 0


def make(**kw) -> SafetyFilter:
    return SafetyFilter(Params(vmax=7.0), SafetyParams(**kw), paper_outline(), None)


def test_filter_with_brake_holds_the_pairs_rows_and_tracks():
    """The case above in the filter (front one stopping, rear one sent sideways at speed): with
    ``brake_accel`` the answer satisfies the pair's braking row and both defenders' tracking
    polygons (so the real accelerations are (u − v)/τ), and the condition then holds at those
    real accelerations; ``brake_accel = 0`` is the filter without the option."""
    x = np.array([[30.0, 15.0], [33.0, 15.0]])
    v = np.array([[-1.0, 0.0], [-5.0, 0.0]])
    un = np.array([[0.0, 0.0], [-5.0, 3.0]])
    assert len(sbk.failing_pairs(x, v, un, 0.95, 4.4, 1.0, 0.25, 4.4, 1e-6)) == 1
    none = np.zeros((0, 2))
    f = make(brake_accel=4.4, a_max=4.4)
    res = f.filter(x, none, none, None, un, def_vel=v)
    assert res.solved and not res.failed
    assert res.rows is not None and int((res.rows.tag >= 0).sum()) >= 1 + 2 * sbk.SIDES
    assert res.slack.max() <= 1e-6
    r = res.rows
    si = (r.kind == Kind.DEFENDERS) & (r.i2 == 1)
    assert r.tag[si].tolist() == [0]  # the braking row replaced the single-integrator one
    du = np.hypot(*(res.u - v).T)
    assert du.max() <= 0.25 * 4.4 + 1e-9
    assert len(sbk.failing_pairs(x, v, res.u, 0.95, 4.4, 1.0, 0.25, 4.4, 1e-6)) == 0
    assert f.stats.frames == 1
    plain = make().filter(x, none, none, None, un, def_vel=v)
    off = make(brake_accel=0.0).filter(x, none, none, None, un, def_vel=v)
    np.testing.assert_array_equal(plain.u, off.u)
    assert not np.allclose(plain.u, res.u)


def test_far_pairs_leave_the_command_alone():
    """Pairs far apart: no braking row fails, the command passes unchanged (no QP)."""
    x = np.array([[10.0, 10.0], [40.0, 20.0]])
    v = np.array([[3.0, 0.0], [-3.0, 0.0]])
    un = np.array([[5.0, 1.0], [-5.0, 0.0]])
    none = np.zeros((0, 2))
    res = make(brake_accel=4.4).filter(x, none, none, None, un, def_vel=v)
    assert not res.solved
    np.testing.assert_array_equal(res.u, un)


@pytest.mark.parametrize("bad", [-1.0, math.inf, math.nan, True, "1", 101.0])
def test_brake_accel_is_checked(bad):
    with pytest.raises(ValueError, match="SafetyParams.brake_accel: got"):
        SafetyParams(brake_accel=bad)
    for name in ("tau", "a_max"):
        with pytest.raises(ValueError, match=f"SafetyParams.{name}: got"):
            SafetyParams(**{name: 0.0})
