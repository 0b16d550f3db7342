"""Every skater-model parameter at a value other than its default, against the model's laws
written here (docs/skating.md), through the real world (pymunk bodies, 1/240 s steps).

Laws, per physics step of ``dt`` (pymunk integrates ``v += F/m · dt``; the skaters get no space
damping), for a skater moving straight along its line of motion at speed ``s``:

* passive drag ``D(s) = μ g + ½ ρ C_dA s² / m`` (0 at rest, never more than ``s / dt``);
* the wanted acceleration ``(u − s)/τ + D(s)``, clipped to ``[−a_plow, a_stride(s)]`` with
  ``a_stride(s) = min(a, p / s) · max(0, 1 − s / v_0)`` (``a_push, p_push, v_stride`` forward,
  ``a_back, p_back, v_stride_back`` backward), then the drag:
  ``s' = s + dt · (clip(...) − D(s))``;
* a hockey stop with the body across the motion: ``s' = s − dt · (clip(s/τ − D, ±g) + D)`` with
  the grip ``g = a_stop`` while the blade skids (``s > v_skid``), ``a_edge`` while it carves;
  the stop starts above ``stop_speed`` and ends at ``stop_speed / 2``;
* the heading turns towards its target by at most ``yaw_rate · dt``.

Each test also shows that its value changes the answer, so a model that ignores the field fails
it (``python tools/param_faults.py physics.skating.a_push ...``).
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest

from rink_sim.sim.rink import Rink
from rink_sim.sim.skater import BACKWARD, FORWARD, STOP, SkaterControl, SkaterParams
from rink_sim.sim.skater_world import SkaterWorld
from rink_sim.sim.world import WorldParams

FPS = 40.0
FRAME = 1.0 / FPS
DT = 1.0 / 240.0  # 6 physics steps per frame
NONE = np.zeros((0, 2))
RINK = Rink.from_preset("nhl")  # 61 x 26 m
DEFAULT = dict(a_push=4.0, p_push=20.0, v_stride=9.1, a_back=2.5, p_back=10.0,
               v_stride_back=6.6, a_edge=7.0, a_stop=5.0, a_plow=1.0, v_skid=0.5, yaw_rate=6.0,
               mu_glide=0.005, cda=0.4, rho_air=1.2, gravity=9.81, v_pivot=1.0, stop_speed=2.0,
               stop_angle=1.92, back_angle=2.1, back_command=2.5, v_cap=10.0)
"""docs/skating.md's table, as literals."""


def test_the_defaults_are_the_documented_values() -> None:
    assert asdict(SkaterParams()) == DEFAULT


def skater(field: str | None = None, value: float | None = None, *, heading: float = 0.0,
           velocity: tuple[float, float] = (0.0, 0.0), start: tuple[float, float] = (20.0, 13.0),
           **world: float) -> SkaterWorld:
    skating = SkaterParams(**({field: value} if field else {}))
    w = SkaterWorld(RINK, 1, (), WorldParams(skater="skater", skating=skating, **world))
    w.set_defender_positions(np.array([start]))
    w.defender_bodies[0].velocity = velocity
    w.control.face([heading])
    return w


def record(w: SkaterWorld, u: tuple[float, float], n: int) -> dict[str, np.ndarray]:
    """Velocity, speed, heading and mode after each of ``n`` physics steps commanding ``u``
    (whole frames are stepped: ``steps`` is how many ran)."""
    rows: list[tuple[float, float, float, int]] = []

    def observe(w: SkaterWorld) -> None:
        v = w.defender_state()[1][0]
        rows.append((v[0], v[1], float(w.headings[0]), w.control.mode[0]))

    while len(rows) < n:
        w.step_frame(np.array([u]), NONE, FRAME, observe)
    r = np.array(rows[:n])
    return {"vel": r[:, :2], "speed": np.hypot(r[:, 0], r[:, 1]), "heading": r[:, 2],
            "mode": r[:, 3].astype(int), "steps": np.array(len(rows))}


# ---------------------------------------------------------------------- the laws, by hand
def passive(c: dict[str, float], s: float, mass: float = 85.0) -> float:
    if s <= 0:
        return 0.0
    return min(c["mu_glide"] * c["gravity"] + 0.5 * c["rho_air"] * c["cda"] * s * s / mass,
               s / DT)


def stride(s: float, a: float, p: float, v0: float) -> float:
    return (min(a, p / s) if s > 0 else a) * max(0.0, 1.0 - s / v0)


def line(c: dict[str, float], s0: float, u: float, n: int, backward: bool = False,
         tau: float = 0.25, mass: float = 85.0) -> np.ndarray:
    """Speeds along a straight line after each of ``n`` steps, commanding ``u`` along it."""
    a, p, v0 = ((c["a_back"], c["p_back"], c["v_stride_back"]) if backward
                else (c["a_push"], c["p_push"], c["v_stride"]))
    out, s = [], s0
    for _ in range(n):
        d = passive(c, s, mass)
        acc = min(max((u - s) / tau + d, -c["a_plow"]), stride(s, a, p, v0))
        s += DT * (acc - d)
        out.append(s)
    return np.array(out)


def skid(c: dict[str, float], s0: float) -> np.ndarray:
    """Speeds of a hockey stop with the body across the motion, until it ends."""
    out, s = [], s0
    while s > 0.5 * c["stop_speed"]:
        d = passive(c, s)
        grip = c["a_edge"] if s <= c["v_skid"] else c["a_stop"]
        s -= DT * (min(max(s / 0.25 - d, -grip), grip) + d)
        out.append(s)
    return np.array(out)


def hand(field: str, value: float) -> dict[str, float]:
    return {**DEFAULT, field: value}


# ---------------------------------------------------------------------- strides and drag
@pytest.mark.parametrize(("field", "value", "s0"), [
    ("a_push", 2.5, 0.0),  # the strength bound, from rest
    ("p_push", 12.0, 5.0),  # the power bound p/s (at 5 m/s: 2.4 against a_push 4)
    ("v_stride", 7.5, 5.0),  # the stride's own limit (1 − s/7.5)
])
def test_forward_strides_follow_the_stride_law(field: str, value: float, s0: float) -> None:
    """A flat-out sprint along the heading: s' = s + dt (a_stride(s) − D(s)), for 1 s."""
    t = record(skater(field, value, velocity=(s0, 0.0)), (30.0, 0.0), 240)
    expected = line(hand(field, value), s0, 30.0, 240)
    np.testing.assert_allclose(t["vel"][:, 0], expected, rtol=1e-9)
    assert np.all(t["mode"] == FORWARD) and np.all(t["heading"] == 0.0)
    assert abs(expected[-1] - line(DEFAULT, s0, 30.0, 240)[-1]) > 0.1


@pytest.mark.parametrize(("field", "value", "mass"), [
    ("mu_glide", 0.05, 85.0), ("cda", 0.8, 85.0), ("rho_air", 2.4, 85.0),
    ("gravity", 30.0, 85.0), (None, None, 60.0),  # the body mass in the air drag
])
def test_above_the_stride_limit_only_the_drag_acts(field: str | None, value: float | None,
                                                   mass: float) -> None:
    """At 9.8 m/s, above v_stride = 9.1 m/s, a stride no longer pushes: the skater glides,
    s' = s − dt (μ g + ½ ρ C_dA s² / m), for 0.5 s (it stays above 9.1 m/s)."""
    t = record(skater(field, value, velocity=(9.8, 0.0), start=(5.0, 13.0), mass=mass),
               (30.0, 0.0), 120)
    c = hand(field, value) if field else DEFAULT
    expected, s = [], 9.8
    for _ in range(120):
        s -= DT * (c["mu_glide"] * c["gravity"] + 0.5 * c["rho_air"] * c["cda"] * s * s / mass)
        expected.append(s)
    np.testing.assert_allclose(t["vel"][:, 0], expected, rtol=1e-9)
    assert min(expected) > 9.1
    assert abs(expected[-1] - line(DEFAULT, 9.8, 30.0, 120)[-1]) > 0.01


@pytest.mark.parametrize(("field", "value", "u"), [
    ("a_back", 1.5, 0.8), ("p_back", 2.0, 2.0), ("v_stride_back", 2.2, 2.0),
])
def test_backward_strides_follow_the_stride_law(field: str, value: float, u: float) -> None:
    """Facing −x at rest, a slow command towards +x (behind the body): C-cuts along +x with the
    backward stride law, the body kept facing −x, for 1 s."""
    t = record(skater(field, value, heading=math.pi), (u, 0.0), 240)
    expected = line(hand(field, value), 0.0, u, 240, backward=True)
    np.testing.assert_allclose(t["vel"][:, 0], expected, rtol=1e-9)
    assert np.all(t["mode"] == BACKWARD)
    assert np.all(np.abs(np.abs(t["heading"]) - math.pi) < 1e-12)
    assert np.abs(expected - line(DEFAULT, 0.0, u, 240, backward=True)).max() > 0.05


def test_a_plow_is_the_braking_along_the_blade() -> None:
    """At 1.8 m/s (below stop_speed: no stop) commanded to slow to 0.3 m/s, the blades along the
    motion brake with at most a_plow: s' = s + dt (max((0.3 − s)/τ + D, −a_plow) − D)."""
    t = record(skater("a_plow", 2.0, velocity=(1.8, 0.0)), (0.3, 0.0), 240)
    expected = line(hand("a_plow", 2.0), 1.8, 0.3, 240)
    np.testing.assert_allclose(t["vel"][:, 0], expected, rtol=1e-9)
    assert np.all(t["mode"] == FORWARD)
    assert abs(expected[60] - line(DEFAULT, 1.8, 0.3, 240)[60]) > 0.1


def test_tau_is_the_time_constant_of_the_skaters_tracking() -> None:
    """Below every limit the skater tracks like the disc: v_N = u (1 − (1 − dt/τ)^N)."""
    t = record(skater(tau=0.5), (0.3, 0.0), 120)
    n = np.arange(1, 121)
    np.testing.assert_allclose(t["vel"][:, 0], 0.3 * (1 - (1 - DT / 0.5) ** n), rtol=1e-9)
    assert abs(t["vel"][-1, 0] - 0.3 * (1 - (1 - DT / 0.25) ** 120)) > 0.05


def test_v_cap_caps_the_skaters_speed() -> None:
    t = record(skater("v_cap", 6.0, velocity=(5.95, 0.0), start=(5.0, 13.0)), (30.0, 0.0), 120)
    assert t["speed"][-1] == pytest.approx(6.0, abs=1e-12) and t["speed"].max() <= 6.0 + 1e-12
    assert line(DEFAULT, 5.95, 30.0, 120)[-1] > 6.2  # uncapped, it would go on accelerating


# ---------------------------------------------------------------------- edges and the stop
def test_a_edge_bounds_the_across_blade_acceleration_and_the_turn() -> None:
    """At 4 m/s along the heading, a command straight to the left: the first step's lateral gain
    is a_edge dt, the braking a_plow + D; a steady carve has radius v² / a_edge."""
    w = skater("a_edge", 3.0, velocity=(4.0, 0.0))
    w.step_frame(np.array([[0.0, 4.0]]), NONE, DT)  # one physics step
    c = hand("a_edge", 3.0)
    v = w.defender_state()[1][0]
    assert v[1] == pytest.approx(3.0 * DT, rel=1e-9)
    assert v[0] == pytest.approx(4.0 - DT * (1.0 + passive(c, 4.0)), rel=1e-12)
    assert w.max_force_applied == pytest.approx(85.0 * math.hypot(1.0 + passive(c, 4.0), 3.0),
                                                rel=1e-12)
    # a carve: the command leads the motion by 60 deg with the magnitude that keeps the speed
    w = skater("a_edge", 3.0, velocity=(4.0, 0.0), start=(30.5, 4.0))
    xy: list[np.ndarray] = []
    for _ in range(160):  # 4 s
        v = w.defender_state()[1][0]
        th = math.atan2(v[1], v[0]) + math.pi / 3
        w.step_frame(np.array([[8.0 * math.cos(th), 8.0 * math.sin(th)]]), NONE, FRAME,
                     lambda w: xy.append(w.defender_state()[0][0]))
    pts = np.array(xy[len(xy) // 2:])
    a = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    cx, cy, k = np.linalg.lstsq(a, (pts**2).sum(axis=1), rcond=None)[0]
    assert math.sqrt(k + cx * cx + cy * cy) == pytest.approx(4.0**2 / 3.0, rel=0.03)
    assert abs(4.0**2 / 3.0 - 4.0**2 / 7.0) > 2


@pytest.mark.parametrize(("field", "value", "s0"), [
    ("a_stop", 3.0, 4.0),  # the skid's braking
    ("v_skid", 3.0, 2.5),  # a slip of 2.5 m/s still carves: the grip is a_edge
    ("stop_speed", 3.0, 4.0),  # the stop ends at 1.5 m/s, not 1.0
])
def test_a_hockey_stop_brakes_with_the_skid_until_half_the_stop_speed(
        field: str, value: float, s0: float) -> None:
    """Moving +x with the body across the motion (facing +y), commanded to stand still."""
    c = hand(field, value)
    expected = skid(c, s0)
    w = skater(field, value, heading=math.pi / 2, velocity=(s0, 0.0))
    t = record(w, (0.0, 0.0), len(expected) + 1)
    np.testing.assert_allclose(t["vel"][:-1, 0], expected, rtol=1e-9)
    assert np.all(t["mode"][:-1] == STOP) and t["mode"][-1] == FORWARD  # it ends on time
    stop, ran = len(expected), int(t["steps"])
    assert w.mode_seconds(DT) == {"forward": round((ran - stop) / 240, 6), "backward": 0.0,
                                  "stop": round(stop / 240, 6)}
    default = skid(DEFAULT, s0)
    n = min(len(default), len(expected))
    assert len(default) != len(expected) or abs(default[n - 1] - expected[n - 1]) > 0.05


def test_a_skater_slower_than_stop_speed_does_not_stop() -> None:
    """2.5 m/s along the heading, commanded to stand still: with stop_speed 3 the skater
    snowploughs, body along the motion (s' = s − dt (a_plow + D)); with 2 it would turn across."""
    t = record(skater("stop_speed", 3.0, velocity=(2.5, 0.0)), (0.0, 0.0), 12)
    np.testing.assert_allclose(t["vel"][:, 0], line(DEFAULT, 2.5, 0.0, 12), rtol=1e-9)
    assert np.all(t["heading"] == 0.0) and np.all(t["mode"] == FORWARD)


# ---------------------------------------------------------------------- heading and modes
def test_yaw_rate_is_the_largest_turning_rate() -> None:
    """At rest facing +x, a slow command towards +y (below v_pivot: turn on the spot to face it):
    the heading after step k is min(k yaw_rate dt, pi/2)."""
    t = record(skater("yaw_rate", 3.0), (0.0, 0.5), 144)
    k = np.arange(1, 145)
    np.testing.assert_allclose(t["heading"], np.minimum(k * 3.0 * DT, math.pi / 2), rtol=1e-9)
    assert t["speed"].max() < 1.0  # below v_pivot throughout


def test_v_pivot_is_the_speed_below_which_the_body_faces_the_command() -> None:
    """1.5 m/s along +x, commanded towards +y: below v_pivot = 2 the body turns towards the
    command at the yaw rate; at the default 1 it would follow its motion (heading 0 after the
    first step)."""
    t = record(skater("v_pivot", 2.0, velocity=(1.5, 0.0)), (0.0, 1.5), 12)
    np.testing.assert_allclose(t["heading"], np.arange(1, 13) * 6.0 * DT, rtol=1e-9)
    assert t["speed"].max() < 2.0


def test_stop_angle_is_how_far_from_the_motion_a_command_stops() -> None:
    """3 m/s along +x, a 3 m/s command 100 deg to the left: beyond stop_angle = 1.5 rad (86 deg)
    it is a hockey stop, the body turning across at the yaw rate; within the default 110 deg the
    body would keep following the motion (heading 0 after the first step)."""
    u = (3.0 * math.cos(math.radians(100)), 3.0 * math.sin(math.radians(100)))
    t = record(skater("stop_angle", 1.5, velocity=(3.0, 0.0)), u, 6)
    assert np.all(t["mode"] == STOP)
    np.testing.assert_allclose(t["heading"], np.arange(1, 7) * 6.0 * DT, rtol=1e-9)


def test_back_angle_is_how_far_behind_a_command_is_skated_backward() -> None:
    """At rest facing +x, a 1.5 m/s command at 110 deg: beyond back_angle = 1.8 rad (103 deg)
    the skater goes backward, turning its back to the command (towards 110 − 180 deg, i.e.
    clockwise); within the default 120 deg it would turn to face it (anticlockwise)."""
    u = (1.5 * math.cos(math.radians(110)), 1.5 * math.sin(math.radians(110)))
    t = record(skater("back_angle", 1.8), u, 24)
    assert np.all(t["mode"] == BACKWARD)
    np.testing.assert_allclose(t["heading"], -np.arange(1, 25) * 6.0 * DT, rtol=1e-9)


def test_back_command_is_the_fastest_command_skated_backward() -> None:
    """At rest facing +x, a 2.8 m/s command towards −x: with back_command = 3 it is skated
    backward, body kept, C-cuts from rest at a_back (the backward stride law); with the default
    2.5 the skater would snowplough at a_plow and turn round."""
    t = record(skater("back_command", 3.0), (-2.8, 0.0), 24)
    assert np.all(t["mode"] == BACKWARD) and np.all(t["heading"] == 0.0)
    np.testing.assert_allclose(-t["vel"][:, 0], line(DEFAULT, 0.0, 2.8, 24, backward=True),
                               rtol=1e-9)
    assert t["vel"][0, 0] == pytest.approx(-2.5 * DT, rel=1e-12)  # a_back, not a_plow = 1


def test_yaw_rate_also_bounds_a_turn_towards_a_command_along_x() -> None:
    """Facing +y at rest, a slow command towards +x: heading pi/2 − k yaw_rate dt."""
    t = record(skater("yaw_rate", 3.0, heading=math.pi / 2), (0.5, 0.0), 48)
    np.testing.assert_allclose(t["heading"], math.pi / 2 - np.arange(1, 49) * 3.0 * DT,
                               rtol=1e-9)


def test_a_stop_turns_the_body_across_on_the_side_nearer_its_heading() -> None:
    """Moving +x facing −y (across, on the right-hand side), commanded to stand still: the body
    stays at −pi/2 and brakes as in the stop above (the braking is symmetric)."""
    expected = skid(DEFAULT, 4.0)
    t = record(skater(heading=-math.pi / 2, velocity=(4.0, 0.0)), (0.0, 0.0), len(expected))
    np.testing.assert_allclose(t["vel"][:, 0], expected, rtol=1e-9)
    np.testing.assert_allclose(t["heading"], -math.pi / 2, atol=1e-12)


def one_step(mode: int, v: tuple[float, float], u: tuple[float, float], heading: float = 0.0,
             **skating: float) -> tuple[int, tuple[float, float]]:
    """``SkaterControl.step`` once from ``mode``: the new mode and the force [N]."""
    c = SkaterControl(1, SkaterParams(**skating), 85.0, 0.25)
    c.face([heading])
    c.mode[0] = mode
    f = c.step(0, v[0], v[1], u[0], u[1], DT)
    return c.mode[0], f


def test_the_mode_thresholds_at_equality() -> None:
    """The documented bounds: a stop ends at (not above) stop_speed / 2 and when the command
    wants at least 3/4 of the speed along the motion; a command of exactly half the speed does
    not stop; backward takes commands of at most back_command."""
    assert one_step(STOP, (1.0, 0.0), (0.0, 0.0))[0] == FORWARD  # 1.0 = stop_speed / 2
    assert one_step(STOP, (1.01, 0.0), (0.0, 0.0))[0] == STOP
    assert one_step(STOP, (2.0, 0.0), (1.5, 0.0))[0] == FORWARD  # 1.5 = 0.75 x 2
    assert one_step(STOP, (2.0, 0.0), (1.49, 0.0))[0] == STOP
    assert one_step(FORWARD, (3.0, 0.0), (1.5, 0.0))[0] == FORWARD  # |u| = speed / 2
    assert one_step(FORWARD, (3.0, 0.0), (1.49, 0.0))[0] == STOP
    assert one_step(FORWARD, (0.0, 0.0), (-2.5, 0.0))[0] == BACKWARD  # |u| = back_command
    assert one_step(FORWARD, (0.0, 0.0), (-2.51, 0.0))[0] == FORWARD


def test_a_sideways_slip_of_exactly_v_skid_still_carves() -> None:
    """Facing +y, sliding +x at 0.5 m/s = v_skid, no command: the across-blade grip is a_edge
    (7 m/s², not a_stop = 1), so the wanted 2 m/s² (0.5/τ) is applied in full: F_x = −2 m."""
    mode, (fx, _) = one_step(FORWARD, (0.5, 0.0), (0.0, 0.0), heading=math.pi / 2, a_stop=1.0)
    assert mode == FORWARD and fx == pytest.approx(-2.0 * 85.0, rel=1e-12)
    _, (fx, _) = one_step(FORWARD, (0.51, 0.0), (0.0, 0.0), heading=math.pi / 2, a_stop=1.0)
    d = passive(DEFAULT, 0.51)
    assert fx == pytest.approx(-(1.0 + d) * 85.0, rel=1e-12)  # skidding: a_stop


def test_face_turns_each_body_towards_the_point_or_up_the_rink_when_on_it() -> None:
    w = SkaterWorld(RINK, 3, (), WorldParams(skater="skater"))
    np.testing.assert_array_equal(w.headings, [math.pi / 2] * 3)  # before: up the rink
    w.set_defender_positions(np.array([[20.0, 13.0], [25.0, 13.0], [25.0, 10.0]]))
    w.face(np.array([25.0, 13.0]))
    np.testing.assert_allclose(w.headings, [0.0, math.pi / 2, math.pi / 2], atol=1e-12)
    w.face(np.array([20.0, 10.0]))
    np.testing.assert_allclose(w.headings, [-math.pi / 2, math.atan2(-3.0, -5.0), -math.pi],
                               atol=1e-12)
