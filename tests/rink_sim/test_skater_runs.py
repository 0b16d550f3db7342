"""Which physics a run uses and how a run starts its skaters, through :class:`Simulation`:
``WorldParams.skater`` (``auto`` takes the defence's ``default_skater``), the start headings and
the recorded killers' headings (docs/skating.md). The skater model's laws are in
test_skating_params.py; ``python tools/param_faults.py physics.skater`` checks that this file
notices an ignored ``skater`` field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scene_fixtures import tiny_scene

from controllers.command import State
from rink_sim.sim.defence import command_towards
from rink_sim.sim.scene import scene_from_dict
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.world import WorldParams

DT = 1.0 / 240.0


class Towards:
    """A defence commanding every defender at 0.8 m/s towards a fixed point."""

    name = "towards"
    last_phi = None
    default_skater = "disc"

    def __init__(self, point: np.ndarray) -> None:
        self.point = np.asarray(point, float)

    def command(self, state: State) -> object:
        x = state.defenders
        return command_towards(x, np.broadcast_to(self.point, x.shape), 1e6, 0.8)

    def describe(self) -> dict[str, str]:
        return {"name": self.name}


@pytest.mark.parametrize(("model", "declared", "physics"), [
    ("skater", "disc", "skater"), ("disc", "skater", "disc"), ("auto", "skater", "skater"),
    ("auto", "disc", "disc"),
])
def test_the_skater_field_chooses_the_physics_of_a_run(model: str, declared: str,
                                                       physics: str) -> None:
    """Defenders facing the attackers' centre (16, 15), commanded at 0.8 m/s towards it, with the
    disc's cap vmax = 0.5 m/s: skaters follow the tracking lag u (1 − (1 − dt/τ)^N) past 0.5 m/s
    (the disc's cap does not apply to them), discs stop at 0.5 m/s. ``auto`` takes the
    defence's ``default_skater``."""
    scene = scene_from_dict(tiny_scene(defenders_initial=[[5.0, 5.0], [5.0, 25.0], [40.0, 5.0],
                                                          [40.0, 25.0]]))
    defence = Towards(np.array([16.0, 15.0]))
    defence.default_skater = declared
    sim = Simulation(scene, world_params=WorldParams(skater=model, vmax=0.5), defence=defence)
    model = physics
    frames = list(sim)
    speed = np.array([np.hypot(f.def_vel[:, 0], f.def_vel[:, 1]) for f in frames])
    steps = 24 * np.arange(6)  # 10 fps: 24 steps of 1/240 s per frame
    lagged = 0.8 * (1 - (1 - DT / 0.25) ** steps)
    if model == "skater":
        np.testing.assert_allclose(speed, np.repeat(lagged[:, None], 4, axis=1), rtol=1e-9,
                                   atol=1e-12)
        assert frames[-1].def_heading is not None and lagged[-1] > 0.6
    else:
        np.testing.assert_allclose(speed, np.minimum(lagged, 0.5)[:, None].repeat(4, axis=1),
                                   rtol=1e-9, atol=1e-12)
        assert frames[-1].def_heading is None


@pytest.mark.parametrize(("extra", "point"), [
    ({"puck": {"t": [k / 10 for k in range(6)], "x": [30.0] * 6, "y": [5.0] * 6}}, (30.0, 5.0)),
    ({}, (16.0, 15.0)),  # no puck: the attackers' centre
    ({"attackers": [{"id": "A1", "t": [0.1], "x": [20.0], "y": [10.0]}],
      "puck_holder": [None] * 6}, (30.5, 15.0)),  # nobody on the ice at frame 0: the centre
])
def test_skaters_start_facing_the_play(extra: dict, point: tuple[float, float]) -> None:
    start = np.array([[5.0, 5.0], [5.0, 25.0], [40.0, 5.0], [40.0, 25.0]])
    scene = scene_from_dict(tiny_scene(defenders_initial=start.tolist(), **extra))
    first = next(iter(Simulation(scene, world_params=WorldParams(skater="skater"),
                                 defence=Towards(np.array([16.0, 15.0])))))
    d = np.asarray(point) - start
    off = first.def_heading - np.arctan2(d[:, 1], d[:, 0])  # the same angle, up to 2 pi
    np.testing.assert_allclose(np.angle(np.exp(1j * off)), 0.0, atol=1e-12)


def test_the_recorded_killers_headings_are_their_direction_of_motion() -> None:
    """A recorded killer skating +y at 2 m/s, then standing still: heading pi/2, then NaN
    (slower than 0.5 m/s)."""
    t = [k / 10 for k in range(6)]
    real = [{"id": "K1", "t": t, "x": [30.0] * 6, "y": [5.0, 5.2, 5.4, 5.6, 5.6, 5.6]}]
    scene = scene_from_dict(tiny_scene(defenders_real=real))
    frames = list(Simulation(scene, world_params=WorldParams(skater="skater"),
                             defence=Towards(np.array([16.0, 15.0]))))
    heads = np.array([f.real_def_heading[0] for f in frames])
    np.testing.assert_allclose(heads[:2], math.pi / 2, atol=1e-12)
    assert np.isnan(heads[-1])
