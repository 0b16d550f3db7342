"""WorldParams' ranges at their boundaries: the last allowed value passes, the first refused one
names the field (the rules are in WorldParams' docstring and docs/ARCHITECTURE.md)."""

from __future__ import annotations

import math

import pytest

from rink_sim.errors import ConfigError
from rink_sim.sim.skater import SkaterParams
from rink_sim.sim.world import WorldParams

SLOW = SkaterParams(v_cap=3.0)  # the skater's own bound then allows what the disc's does
POSITIVE = ["max_dt", "radius", "mass", "a_max", "tau", "vmax", "board_radius",
            "goal_post_radius", "collision_slop", "iterations", "squeeze_tolerance", "max_step"]


@pytest.mark.parametrize("name", POSITIVE)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan])
def test_positive_fields(name: str, bad: float) -> None:
    with pytest.raises(ConfigError, match=rf"world parameter {name}: must be finite and > 0"):
        WorldParams(**{name: bad})


@pytest.mark.parametrize("name", ["damping", "player_elasticity", "board_elasticity"])
def test_unit_interval_fields(name: str) -> None:
    WorldParams(**{name: 1.0})
    if name != "damping":
        WorldParams(**{name: 0.0})
    for bad in (1.0001, -0.0001):
        with pytest.raises(ConfigError, match=rf"world parameter {name}: must be in \[0, 1\]"):
            WorldParams(**{name: bad})


def test_damping_zero_would_stop_everything() -> None:
    with pytest.raises(ConfigError, match="damping: must be > 0"):
        WorldParams(damping=0.0)


@pytest.mark.parametrize("name", ["player_friction", "board_friction"])
def test_friction_fields(name: str) -> None:
    WorldParams(**{name: 0.0})
    for bad in (-0.0001, math.inf, math.nan):
        with pytest.raises(ConfigError, match=rf"world parameter {name}: must be finite and >= 0"):
            WorldParams(**{name: bad})


def test_overlap_correction_is_an_open_interval() -> None:
    WorldParams(overlap_correction=0.999)
    WorldParams(overlap_correction=0.001)
    for bad in (0.0, 1.0):
        with pytest.raises(ConfigError, match="overlap_correction: must be in \\(0, 1\\)"):
            WorldParams(overlap_correction=bad)


def test_squeeze_tolerance_below_the_radius() -> None:
    WorldParams(squeeze_tolerance=0.399)
    with pytest.raises(ConfigError, match="squeeze_tolerance: must be < radius=0.4"):
        WorldParams(squeeze_tolerance=0.4)


def test_max_step_below_a_post_plus_a_radius() -> None:
    # radius + min(board_radius, goal_post_radius) = 0.4 + 0.05
    WorldParams(max_step=0.45)
    with pytest.raises(ConfigError, match="max_step: 0.4501 m would let a defender pass"):
        WorldParams(max_step=0.4501)
    WorldParams(max_step=0.6, goal_post_radius=0.3, board_radius=0.2)  # min is the board: 0.6


def test_non_tunnelling_bound_on_vmax_times_max_dt() -> None:
    # 0.1 * (0.4 + 0.05) = 0.045 m per step; vmax 3 m/s -> max_dt up to 0.015 s
    WorldParams(max_dt=0.0149, skating=SLOW)
    with pytest.raises(ConfigError, match=r"vmax·max_dt = 0.04503 m must be <= .* = 0.045 m"):
        WorldParams(max_dt=0.01501, skating=SLOW)
    WorldParams(vmax=4.5, max_dt=0.0099, skating=SLOW)  # 0.04455 m: within
    with pytest.raises(ConfigError, match="non-tunnelling"):
        WorldParams(vmax=4.5, max_dt=0.0101, skating=SLOW)
    WorldParams(max_dt=0.0199, goal_post_radius=0.2, board_radius=0.5,
                skating=SLOW)  # bound 0.06 m
    with pytest.raises(ConfigError, match=r"skating.v_cap·max_dt = 0.1 m must be <= 0.045 m"):
        WorldParams(max_dt=0.01)  # the skater's 10 m/s cap binds first


def test_substeps_and_physics_dt() -> None:
    p = WorldParams(max_dt=0.01, skating=SLOW)
    assert p.substeps(100) == 1 and p.substeps(50) == 2 and p.substeps(30) == 4
    assert p.physics_dt(30) == pytest.approx(1 / 120)
    assert WorldParams(max_dt=1 / 240).substeps(240) == 1  # exact multiples need no extra step
    for bad in (0.0, -30.0, math.inf, math.nan):
        with pytest.raises(ConfigError, match="fps: must be finite and > 0"):
            p.substeps(bad)


def test_the_non_tunnelling_bounds_include_equality() -> None:
    """0.8 m/s x 0.125 s = 0.1 m = 0.1 x (0.5 + 0.5), exactly in floating point: allowed."""
    assert 0.8 * 0.125 == 0.1 * (0.5 + 0.5)
    WorldParams(max_dt=0.125, vmax=0.8, radius=0.5, goal_post_radius=0.5,
                skating=SkaterParams(v_cap=0.8))


def test_the_messages_name_the_value_and_what_is_allowed() -> None:
    with pytest.raises(ConfigError,
                       match=r"^world parameter damping: must be > 0 \(1 = no drag\), got 0$"):
        WorldParams(damping=0.0)
    with pytest.raises(ConfigError,
                       match=r"^world parameter overlap_correction: must be in \(0, 1\), got 1.0$"):
        WorldParams(overlap_correction=1.0)
    with pytest.raises(ConfigError, match=r"skater: got 'ice'; allowed one of 'auto', 'disc', "
                                          r"'skater'$"):
        WorldParams(skater="ice")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"skating: must be SkaterParams, got dict$"):
        WorldParams(skating={"a_edge": 5.0})  # type: ignore[arg-type]
    SkaterParams(stop_angle=math.pi, back_angle=math.pi)  # "<= pi"
    with pytest.raises(ConfigError, match=r"^skating parameter back_angle: must be <= pi rad, "
                                          r"got 4.0$"):
        SkaterParams(back_angle=4.0)
