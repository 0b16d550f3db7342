"""Every WorldParams field at a value other than its default, against a physical law written here.

The force controller is a first-order lag ``v_k = v_{k-1} + (dt/tau)(u - v_{k-1})`` until the force
bound ``m a_max``, then a ramp ``v_k = d v_{k-1} + a_max dt`` with the ice drag ``d = damping**dt``;
contacts restitute ``e = e_1 e_2`` of the normal speed and take ``mu (1 + e) v_n`` (``mu = mu_1
mu_2``) of the tangential speed while sliding; Chipmunk removes ``overlap_correction`` of an
overlap beyond ``collision_slop`` per step. Each test also shows that its value changes the
answer, so a world that ignores the field fails it (``python tools/param_faults.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rink_sim.errors import ConfigError
from rink_sim.sim.rink import Rink
from rink_sim.sim.world import World, WorldParams

FPS = 40.0
FRAME = 1.0 / FPS
NONE = np.zeros((0, 2))


def world(n: int = 1, preset: str = "paper", **kw: float) -> World:
    return World(Rink.from_preset(preset), n, (), WorldParams(**kw))


def speeds_x(w: World, u: tuple[float, float], frames: int) -> list[float]:
    """x velocity after every physics step of ``frames`` frames commanding ``u``."""
    out: list[float] = []
    for _ in range(frames):
        w.step_frame(np.array([u]), NONE, FRAME, lambda w: out.append(w.defender_state()[1][0, 0]))
    return out


def lag(u: float, dt: float, tau: float, n: int) -> float:
    return u * (1 - (1 - dt / tau) ** n)


def ramp(a_max: float, dt: float, damping: float, n: np.ndarray) -> np.ndarray:
    d = damping**dt
    return a_max * dt * (1 - d**n) / (1 - d)


def test_tau_is_the_time_constant_of_the_step_response() -> None:
    tau, u, dt = 0.5, 0.6, 1 / 240  # m u / tau = 102 N < m a_max = 340 N: never saturated
    w = world(tau=tau)
    w.set_defender_positions(np.array([[30.0, 15.0]]))
    v = speeds_x(w, (u, 0.0), 20)  # 0.5 s = tau
    assert v[-1] == pytest.approx(lag(u, dt, tau, len(v)), rel=1e-9)
    assert v[-1] == pytest.approx(u * (1 - math.exp(-1)), rel=0.01)
    assert abs(v[-1] - lag(u, dt, 0.25, len(v))) > 0.1  # tau = 0.25 would be far ahead


def test_a_max_bounds_the_acceleration_and_mass_times_a_max_the_force() -> None:
    a_max, dt, mass = 2.0, 1 / 240, 60.0
    w = world(a_max=a_max, mass=mass)
    assert w.defender_bodies[0].mass == mass
    w.set_defender_positions(np.array([[20.0, 15.0]]))
    v = np.array(speeds_x(w, (3.0, 0.0), 10))  # 60 steps of 1/240 s
    np.testing.assert_allclose(v, ramp(a_max, dt, 0.97, np.arange(1, 61)), rtol=1e-9)
    assert v[-1] == pytest.approx(a_max * 0.25, rel=0.01)  # ~ a_max t
    assert w.max_force_applied == pytest.approx(mass * a_max, rel=1e-12)


def test_mass_sets_the_force_of_an_unsaturated_step() -> None:
    w = world(mass=60.0)
    w.set_defender_positions(np.array([[30.0, 15.0]]))
    speeds_x(w, (0.8, 0.0), 1)
    assert w.max_force_applied == pytest.approx(60.0 * 0.8 / 0.25, rel=1e-12)  # first step


def test_damping_is_the_drag_of_the_saturated_ramp() -> None:
    """With strong drag (damping 0.3: the ice keeps 30 % of the speed per second) the saturated
    ramp bends: v_k = d v_{k-1} + a_max dt, d = 0.3**dt."""
    w = world(damping=0.3)
    w.set_defender_positions(np.array([[20.0, 15.0]]))
    v = np.array(speeds_x(w, (3.0, 0.0), 20))
    n = np.arange(1, 121)
    np.testing.assert_allclose(v, ramp(4.0, 1 / 240, 0.3, n), rtol=1e-9)
    assert abs(v[-1] - ramp(4.0, 1 / 240, 0.97, n)[-1]) > 0.05


def test_vmax_caps_the_speed() -> None:
    w = world(vmax=2.0)
    w.set_defender_positions(np.array([[10.0, 15.0]]))
    v = speeds_x(w, (3.0, 0.0), 60)
    assert max(v) == pytest.approx(2.0, abs=1e-12) and v[-1] == pytest.approx(2.0, abs=1e-12)


def test_max_dt_sets_the_physics_step() -> None:
    """max_dt = 1/480 s: 12 steps per 1/40 s frame, and the discrete lag follows dt = 1/480."""
    w = world(max_dt=1 / 480)
    w.set_defender_positions(np.array([[30.0, 15.0]]))
    steps: list[int] = []
    w.step_frame(np.array([[0.6, 0.0]]), NONE, FRAME, lambda w: steps.append(1))
    assert len(steps) == 12
    v = speeds_x(w, (0.6, 0.0), 9)
    assert v[-1] == pytest.approx(lag(0.6, 1 / 480, 0.25, 120), rel=1e-9)
    assert abs(v[-1] - lag(0.6, 1 / 240, 0.25, 60)) > 1e-4


def bounce(**kw: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity one physics step before and after a defender at (1, -2) m/s hits the bottom
    boards (commanding the same velocity, so the controller adds nothing but drag)."""
    w = world(**kw)
    w.set_defender_positions(np.array([[30.0, 1.2]]))
    w.defender_bodies[0].velocity = (1.0, -2.0)
    vs: list[tuple[float, float]] = []
    for _ in range(30):
        w.step_frame(np.array([[1.0, -2.0]]), NONE, FRAME,
                     lambda w: vs.append(tuple(w.defender_bodies[0].velocity)))
    arr = np.array(vs)
    i = int(np.flatnonzero(arr[:, 1] > 0)[0])
    return arr[i - 1], arr[i]


@pytest.mark.parametrize(("field", "value", "e"), [
    ("player_elasticity", 1.0, 1.0 * 0.6), ("board_elasticity", 1.0, 0.5 * 1.0),
])
def test_elasticities_multiply_into_the_restitution(field: str, value: float, e: float) -> None:
    before, after = bounce(**{field: value})
    assert after[1] == pytest.approx(-e * before[1], abs=0.01)
    assert abs(e - 0.5 * 0.6) > 0.1


@pytest.mark.parametrize(("field", "value", "mu"), [
    ("player_friction", 0.5, 0.5 * 0.1), ("board_friction", 0.5, 0.1 * 0.5),
])
def test_frictions_multiply_into_the_sliding_impulse(field: str, value: float, mu: float) -> None:
    """Sliding (mu (1 + e) v_n below the sticking limit v_t / 3 of a solid disc): the tangential
    speed drops by mu (1 + e) v_n."""
    before, after = bounce(**{field: value})
    drop = mu * (1 + 0.3) * -before[1]
    assert drop < before[0] / 3
    assert before[0] - after[0] == pytest.approx(drop, abs=0.003)
    assert abs(drop - 0.01 * 1.3 * 2.0) > 0.05


def test_radius_is_where_a_defender_rests_against_the_boards() -> None:
    w = world(radius=0.6)
    w.set_defender_positions(np.array([[30.0, 2.0]]))
    for _ in range(80):
        w.step_frame(np.array([[0.0, -1.0]]), NONE, FRAME)
    assert w.defender_state()[0][0, 1] == pytest.approx(0.6, abs=0.005)
    assert w.n_projections == 0


def overlap_after_one_step(**kw: float) -> float:
    """Two defenders placed 0.5 m apart (radius 0.4: 0.3 m of overlap), at rest: the overlap
    after the first corrective step."""
    w = world(2, **kw)
    w.set_defender_positions(np.array([[30.0, 15.0], [30.5, 15.0]]))
    gaps: list[float] = []
    w.step_frame(np.zeros((2, 2)), NONE, FRAME,
                 lambda w: gaps.append(float(np.diff(w.defender_state()[0][:, 0])[0])))
    assert gaps[0] == pytest.approx(0.5)  # the first step only finds the contact
    return 0.8 - gaps[1]


@pytest.mark.parametrize(("field", "value"), [("overlap_correction", 0.5),
                                              ("collision_slop", 0.05)])
def test_overlap_is_corrected_by_its_fraction_beyond_the_slop(field: str, value: float) -> None:
    """overlap' = slop + (1 - c)(overlap - slop) per physics step."""
    c, slop = {"overlap_correction": (value, 0.005), "collision_slop": (0.2, value)}[field]
    expected = slop + (1 - c) * (0.3 - slop)
    assert overlap_after_one_step(**{field: value}) == pytest.approx(expected, abs=1e-6)
    assert abs(expected - (0.005 + 0.8 * 0.295)) > 5e-3


def test_board_radius_is_the_boards_half_thickness_outside_the_ice() -> None:
    """Each board segment has radius R_b and lies R_b outside its outline edge, so its inner face
    is the outline itself."""
    w = world(board_radius=0.8)
    outline = w.rink.outline
    boards = [s for s in w.space.shapes if getattr(s, "body", None) is w.space.static_body
              and math.isclose(s.radius, 0.8)]
    assert len(boards) == len(outline)
    for seg, a, b in zip(boards, outline, np.roll(outline, -1, axis=0), strict=True):
        for end in (seg.a, seg.b):
            assert w.rink.distance_to_boards(np.array([tuple(end)]))[0] == pytest.approx(
                -0.8, abs=1e-9)
        assert math.dist(tuple(seg.a), a) == pytest.approx(0.8, abs=1e-9)
        assert math.dist(tuple(seg.b), b) == pytest.approx(0.8, abs=1e-9)


def test_goal_post_radius_is_where_the_frame_stops_a_defender() -> None:
    w = world(preset="iihf", goal_post_radius=0.3)
    back_x = w.rink.goal_line - w.rink.markings.goal_depth
    w.set_defender_positions(np.array([[0.8, 15.0]]))
    xs: list[float] = []
    for _ in range(80):
        w.step_frame(np.array([[3.0, 0.0]]), NONE, FRAME,
                     lambda w: xs.append(w.defender_state()[0][0, 0]))
    assert max(xs) == pytest.approx(back_x - 0.3 - 0.4, abs=0.01)


def test_iterations_reach_the_solver() -> None:
    assert world(iterations=7).space.iterations == 7  # Chipmunk's own setting; no law to observe


def test_squeeze_tolerance_is_the_margin_a_start_position_needs() -> None:
    """Defender centres must be at least radius - squeeze_tolerance inside the boards."""
    at = np.array([[30.0, 0.2]])  # 0.2 m from the bottom boards
    world(squeeze_tolerance=0.3).set_defender_positions(at)  # margin 0.1: fine
    with pytest.raises(ConfigError, match="0.35"):
        world().set_defender_positions(at)  # margin 0.35


def test_max_step_caps_one_step_of_motion() -> None:
    """A contact impulse of 50 m/s (set directly) would move the defender 0.21 m in one step; the
    cap shortens the move to max_step along its direction."""
    w = world(max_step=0.05)
    w.set_defender_positions(np.array([[30.0, 15.0]]))
    w.defender_bodies[0].velocity = (30.0, 40.0)  # 50 m/s along (0.6, 0.8)
    w.step_frame(np.zeros((1, 2)), NONE, 1 / 240)  # one physics step
    np.testing.assert_allclose(w.defender_state()[0][0], [30.03, 15.04], atol=1e-9)
    assert w.n_step_caps == 1


def test_the_position_one_tau_ahead_moves_at_the_command() -> None:
    """The safety QP's lookahead (``SafetyParams.lookahead`` = τ): with the force controller
    unsaturated, v̇ = (u − v)/τ, so p = x + τ·v moves at ṗ = u whatever v is (to the explicit
    step's O(dt) error), while x itself lags."""
    tau = 0.25
    w = world(tau=tau)
    w.set_defender_positions(np.array([[30.0, 15.0]]))
    for u in ((0.8, 0.0), (0.8, 0.6), (-0.4, 0.6)):  # m |u − v| / tau <= 240 N < 340 N
        x0, v0 = w.defender_state()
        w.step_frame(np.array([u]), NONE, FRAME)
        x1, v1 = w.defender_state()
        p_rate = ((x1 + tau * v1) - (x0 + tau * v0))[0] / FRAME
        np.testing.assert_allclose(p_rate, u, atol=0.02 * np.hypot(*u) + 1e-9)
        x_rate = (x1 - x0)[0] / FRAME
        assert np.hypot(*(x_rate - u)) > 0.05  # the body itself lags the command
