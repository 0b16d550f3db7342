"""phi against eqs. 21-29 and Alg. 3, computed by hand at chosen points.

Constants written out: Gaussians N(q; c, 15 I) = exp(-|q - c|^2 / 30) / (30 pi); distance gain
(25 - |q - (6, 15)|) / 25 clamped at 0; p = 2; the goal weight is N(q; (6, 15)) * 3 inside Y.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.density import Alg3Case, DensityGrid, alg3_case, phi_points
from controllers.geometry import DensityGeometry
from controllers.params import Params

G = (6.0, 15.0)


def n(q: tuple[float, float], c: tuple[float, float]) -> float:
    return math.exp(-((q[0] - c[0]) ** 2 + (q[1] - c[1]) ** 2) / 30.0) / (30.0 * math.pi)


def gain(q: tuple[float, float]) -> float:
    return max(0.0, (25.0 - math.hypot(q[0] - G[0], q[1] - G[1])) / 25.0)


def phi_at(q: tuple[float, float], att: list[tuple[float, float]], pu: int | None,
           vel: list[tuple[float, float]] | None = None) -> float:
    a = np.array(att, dtype=float).reshape(-1, 2)
    v = np.zeros_like(a) if vel is None else np.array(vel, dtype=float)
    return float(phi_points(np.array([q]), a, v, pu)[0])


def test_goal_weight_alone() -> None:
    # inside Y: 1.5 p N(q; goal), no distance gain; outside Y: 0
    assert phi_at((6.0, 15.0), [], None) == pytest.approx(3.0 / (30.0 * math.pi), rel=1e-12)
    assert phi_at((12.0, 17.0), [], None) == pytest.approx(3.0 * n((12, 17), G), rel=1e-12)
    assert phi_at((4.0, 15.0), [], None) == 0.0  # behind the apex, outside Y
    assert phi_at((10.0, 24.0), [], None) == 0.0  # above y = x + 10


def test_attacker_in_house_and_blue_box_without_puck_holder() -> None:
    # attacker (20, 15): centre one metre goal-side, (19, 15); (19, 15) is in Y and the blue box.
    # Without a puck holder every attacker is a non-puck-holder, so the blue gain applies.
    q = (19.0, 15.0)
    expected = n(q, (19, 15)) * (12 / 25) * 2 * 0.1 + 3 * n(q, G)
    assert phi_at(q, [(20.0, 15.0)], None) == pytest.approx(expected, rel=1e-12)


def test_puck_holder_is_exempt_from_the_blue_gain() -> None:
    q = (19.0, 15.0)
    expected = n(q, (19, 15)) * (12 / 25) * 2 + 3 * n(q, G)
    assert phi_at(q, [(20.0, 15.0)], 0) == pytest.approx(expected, rel=1e-12)


def test_outside_house_and_blue_box() -> None:
    # attacker (20, 26): unit vector to the goal (-14, -11)/sqrt(317); q = (14, 25) is outside Y
    # (above y = x + 10) and outside the box (y > 20): only the distance gain applies
    a = (20.0, 26.0)
    d = math.hypot(-14, -11)
    c = (20 - 14 / d, 26 - 11 / d)
    q = (14.0, 25.0)
    assert phi_at(q, [a], None) == pytest.approx(n(q, c) * gain(q), rel=1e-12)


def test_velocity_shifts_the_weight_centre() -> None:
    q = (19.0, 17.0)  # in Y (x - y + 10 = 12), in the box
    expected = n(q, (19, 17)) * gain(q) * 2 * 0.1 + 3 * n(q, G)
    assert phi_at(q, [(20.0, 15.0)], None, vel=[(0.0, 2.0)]) == pytest.approx(expected,
                                                                              rel=1e-12)


PU_LOW, OTHER = (8.0, 12.0), (12.0, 20.0)


def _centre(a: tuple[float, float]) -> tuple[float, float]:
    d = math.hypot(G[0] - a[0], G[1] - a[1])
    return (a[0] + (G[0] - a[0]) / d, a[1] + (G[1] - a[1]) / d)


def _att(q: tuple[float, float], a: tuple[float, float], in_y: bool) -> float:
    return n(q, _centre(a)) * gain(q) * (2.0 if in_y else 1.0)


@pytest.mark.parametrize(
    ("q", "in_y", "other_gain", "goal_kept"),
    [
        ((7.0, 13.0), True, 0.1, True),  # y < 15, x < 10: puck side
        ((7.0, 17.0), True, 0.05, False),  # y >= 15: far side, goal zeroed
        ((7.0, 15.0), True, 0.05, False),  # y == 15 counts as the far side
        ((12.0, 13.0), True, 0.1, False),  # x >= 10: goal zeroed, others still 0.1
        ((20.0, 5.0), False, 0.1, False),  # outside Y
    ],
)
def test_alg3_lower_branch(q: tuple[float, float], in_y: bool, other_gain: float,
                           goal_kept: bool) -> None:
    # puck holder (8, 12): x <= 10 and y <= 15
    expected = _att(q, PU_LOW, in_y) + _att(q, OTHER, in_y) * other_gain
    if goal_kept:
        expected += 3 * n(q, G)
    assert phi_at(q, [PU_LOW, OTHER], 0) == pytest.approx(expected, rel=1e-12)


PU_HIGH, OTHER_LOW = (8.0, 18.0), (12.0, 10.0)


@pytest.mark.parametrize(
    ("q", "in_y", "other_gain", "goal_kept"),
    [
        ((7.0, 17.0), True, 0.1, True),  # y > 15, x < 10: puck side
        ((7.0, 15.0), True, 0.1, False),  # y == 15: others 0.1 (y >= 15), goal zeroed (y <= 15)
        ((7.0, 13.0), True, 0.05, False),  # far side
        ((11.0, 17.0), True, 0.1, False),  # x >= 10
    ],
)
def test_alg3_upper_branch(q: tuple[float, float], in_y: bool, other_gain: float,
                           goal_kept: bool) -> None:
    expected = _att(q, PU_HIGH, in_y) + _att(q, OTHER_LOW, in_y) * other_gain
    if goal_kept:
        expected += 3 * n(q, G)
    assert phi_at(q, [PU_HIGH, OTHER_LOW], 0) == pytest.approx(expected, rel=1e-12)


def test_alg3_needs_the_puck_holder_low_in_the_zone() -> None:
    g = DensityGeometry.paper()
    a = np.array([[10.0, 15.0], [10.5, 15.0], [10.0, 15.0000001], [20.0, 2.0]])
    assert alg3_case(a, 0, g) is Alg3Case.LOWER  # x == 10, y == 15: both "<="
    assert alg3_case(a, 1, g) is Alg3Case.NONE
    assert alg3_case(a, 2, g) is Alg3Case.UPPER
    assert alg3_case(a, 3, g) is Alg3Case.NONE
    assert alg3_case(a, None, g) is Alg3Case.NONE
    # x_pu > 10: phi equals the no-Alg. 3 formula (puck holder still exempt from the blue gain)
    q = (7.0, 13.0)
    pu, other = (10.5, 12.0), (12.0, 20.0)
    expected = _att(q, pu, True) + _att(q, other, True) + 3 * n(q, G)
    assert phi_at(q, [pu, other], 0) == pytest.approx(expected, rel=1e-12)


def test_zero_beyond_half_line_off_ice_and_beyond_the_distance_radius() -> None:
    att = [(29.0, 15.0), (2.0, 2.0)]
    assert phi_at((30.05, 15.0), att, None) == 0.0  # x > 30
    assert phi_at((0.3, 0.3), att, None) == 0.0  # in the rounded corner, off the ice
    assert phi_at((29.9, 0.2), att, None) == 0.0  # |q - goal| > 25: gain clamped, outside Y
    assert phi_at((30.0, 15.0), att, None) > 0.0  # x == 30 still counts


def test_attacker_exactly_on_the_goal_point_is_finite() -> None:
    # unit vector taken as 0: the weight sits on the attacker (shifted by its velocity)
    q = (6.0, 15.0)
    expected = n(q, G) * 1.0 * 2 + 3 * n(q, G)
    assert phi_at(q, [G], None) == pytest.approx(expected, rel=1e-12)
    # as puck holder it triggers Alg. 3 (x <= 10, y <= 15): the goal weight is zeroed at y = 15
    assert phi_at(q, [G], 0) == pytest.approx(n(q, G) * 2, rel=1e-12)
    assert phi_at((7.0, 14.0), [G], 0, vel=[(1.0, -1.0)]) == pytest.approx(
        n((7, 14), (7, 14)) * gain((7, 14)) * 2 + 3 * n((7, 14), G), rel=1e-12)


@pytest.mark.parametrize(
    ("att", "vel", "pu", "match"),
    [
        ([[np.nan, 1.0]], [[0.0, 0.0]], None, "attackers"),
        ([[1.0, 1.0]], [[np.inf, 0.0]], None, "attacker_vel"),
        ([[1.0, 1.0]], [[0.0, 0.0], [0.0, 0.0]], None, "attacker_vel"),
        ([[1.0, 1.0]], [[0.0, 0.0]], 1, "puck_holder"),
        ([[1.0, 1.0]], [[0.0, 0.0]], True, "puck_holder"),
        ([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], None, "attackers"),
    ],
)
def test_bad_inputs_name_the_field(att: list, vel: list, pu: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        phi_points(np.zeros((1, 2)), np.array(att), np.array(vel), pu)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def coarse() -> DensityGrid:
    return DensityGrid(params=Params(grid=0.25))


@pytest.mark.parametrize("pu", [None, 0, 1, 2])
@pytest.mark.parametrize("seed", [0, 1])
def test_grid_equals_points_at_the_nodes(coarse: DensityGrid, pu: int | None, seed: int) -> None:
    rng = np.random.default_rng(seed)
    att = rng.uniform([2, 2], [35, 28], size=(4, 2))
    att[0, 0] = rng.uniform(4, 10)  # often low in the zone: exercises Alg. 3
    vel = rng.normal(size=(4, 2))
    grid = coarse.phi(att, vel, pu)
    ref = phi_points(coarse.layout.points(), att, vel, pu).reshape(coarse.layout.shape)
    assert grid.shape == coarse.layout.shape and grid.dtype == np.float32
    np.testing.assert_allclose(grid, ref, rtol=2e-5, atol=1e-6 * ref.max())


def test_grid_without_attackers_is_the_goal_term(coarse: DensityGrid) -> None:
    grid = coarse.phi(np.zeros((0, 2)), np.zeros((0, 2)), None)
    ref = phi_points(coarse.layout.points(), np.zeros((0, 2)), np.zeros((0, 2)), None)
    np.testing.assert_allclose(grid, ref.reshape(grid.shape), rtol=1e-6, atol=1e-12)


def test_mapped_rink_is_the_paper_density_rescaled() -> None:
    # q_r = G_r + s (q_p - G_p): every gain and mask agrees, the normalised Gaussians scale by 1/s^2
    goal_r, half_r = (4.0, 12.0), 34.0
    s = (half_r - goal_r[0]) / 24.0
    geo = DensityGeometry.mapped(goal_r, half_r)

    def to_r(q: np.ndarray) -> np.ndarray:
        return np.asarray(goal_r) + s * (q - np.asarray(G))

    big = np.array([[-50.0, -50.0], [200.0, -50.0], [200.0, 200.0], [-50.0, 200.0]])  # no walls
    rng = np.random.default_rng(4)
    att = rng.uniform([3, 3], [28, 27], size=(4, 2))
    att[0] = (8.0, 11.0)
    vel = rng.normal(size=(4, 2))
    q = rng.uniform([0, 0], [29, 30], size=(400, 2))
    paper = phi_points(q, att, vel, 0, outline=big)
    mapped = phi_points(to_r(q), to_r(att), s * vel, 0, geometry=geo, outline=big)
    np.testing.assert_allclose(mapped, paper / s**2, rtol=1e-9, atol=1e-15)
