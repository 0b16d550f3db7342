"""The loop's bookkeeping on a tiny scene: frame clock, ids, the recorded attackers, the counters,
duration, keep_phi and run-once; each against values written here or recounted from the frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scene_fixtures import tiny_scene

from controllers.params import ClampMode, Params
from rink_sim.errors import ConfigError, SceneError, SimulationError
from rink_sim.sim.rink import Rink
from rink_sim.sim.scene import scene_from_dict
from rink_sim.sim.simulation import RunStats, Simulation, defender_ids
from rink_sim.sim.world import World, WorldParams

PRM = Params(grid=0.5)


@pytest.fixture(scope="module")
def scene():
    return scene_from_dict(tiny_scene())  # 10 fps, 6 frames, A1 (holder) and A2


def test_frames_follow_the_scene_clock_and_the_recorded_attackers(scene):
    sim = Simulation(scene, PRM)
    frames = list(sim)
    assert [f.frame for f in frames] == list(range(6))
    assert [f.t for f in frames] == pytest.approx([k / 10 for k in range(6)])
    assert defender_ids(4) == ("D1", "D2", "D3", "D4") == frames[0].defender_ids
    assert frames[0].attacker_ids == ("A1", "A2")
    for f in frames:
        k = f.frame
        np.testing.assert_allclose(f.att_pos, [[20.0 - k, 10.0], [12.0, 20.0 - 0.5 * k]],
                                   atol=1e-9)
        np.testing.assert_allclose(f.att_vel, [[-10.0, 0.0], [0.0, -5.0]], atol=1e-9)
        assert f.puck_holder == "A1" and f.phi is None
    np.testing.assert_allclose(frames[0].def_pos, scene.initial_defenders())
    assert np.all(frames[0].def_vel == 0.0)
    # the defenders moved under the commands: frame k+1 is frame k advanced by the world
    assert np.abs(frames[-1].def_pos - frames[0].def_pos).max() > 0.01
    with pytest.raises(RuntimeError, match="runs once"):
        list(sim)


def test_counters_recount_the_frames(scene):
    sim = Simulation(scene, Params(grid=0.5, vmax=0.2))  # a low limit: the clamp acts
    frames = list(sim)
    s = sim.stats
    assert s.frames == 6
    assert s.passcut_frames == sum(int((f.command.target >= 0).sum()) for f in frames)
    assert s.clamp_overrides == sum(int(f.command.clamp_overrode.sum()) for f in frames)
    assert s.qp_failures == sum(int(f.command.qp_failed.sum()) for f in frames)
    assert s.passcut_frames > 0 and s.clamp_overrides > 0
    assert s.as_dict() == {"frames": 6, "passcut_defender_frames": s.passcut_frames,
                           "clamp_overrides": s.clamp_overrides, "qp_failures": s.qp_failures}
    extra = RunStats(frames=2, extra={"n_projections": 3})
    assert extra.as_dict()["n_projections"] == 3 and extra.as_dict()["frames"] == 2


def test_qp_mode_counts_no_clamp_overrides(scene):
    sim = Simulation(scene, Params(grid=0.5, vmax=0.2, clamp_mode=ClampMode.QP))
    list(sim)
    assert sim.stats.clamp_overrides == 0 and sim.stats.passcut_frames > 0


def test_duration_and_keep_phi(scene):
    sim = Simulation(scene, PRM, duration=0.2, keep_phi=True)
    assert sim.n_frames == 3  # t = 0, 0.1, 0.2
    frames = list(sim)
    assert len(frames) == 3
    shape = sim.defence.controller.grid.layout.shape  # type: ignore[attr-defined]
    assert all(f.phi is not None and f.phi.shape == shape for f in frames)
    assert Simulation(scene, PRM, duration=100.0).n_frames == 6
    for bad in (0.0, -1.0):
        with pytest.raises(ConfigError, match="--duration must be > 0"):
            Simulation(scene, PRM, duration=bad)


def test_a_start_too_near_the_boards_names_the_scene_field():
    data = tiny_scene(defenders_initial=[[10.0, 10.0], [20.0, 15.0], [30.0, 0.2], [40.0, 15.0]])
    with pytest.raises(SceneError, match=r"scene 'tiny': defenders_initial: defender 2 position"):
        Simulation(scene_from_dict(data), PRM)


def test_a_default_formation_that_does_not_fit_names_n_defenders():
    # players of radius 8 m (margin 7.95 m): the low pair at x = 7.5 m is too near the end boards
    with pytest.raises(SceneError, match=r"scene 'tiny': n_defenders: defender 0 position"):
        Simulation(scene_from_dict(tiny_scene()), PRM, world_params=WorldParams(radius=8.0))


def test_world_names_bad_attacker_input_and_a_non_finite_defender():
    w = World(Rink.from_preset("paper"), 1, ("A", "B"))
    with pytest.raises(ConfigError, match=r"^defender positions: expected shape \(1, 2\)"):
        w.set_defender_positions(np.zeros((2, 2)))
    with pytest.raises(ConfigError, match=r"inside the boards of rink 'paper'$"):
        w.set_defender_positions(np.array([[30.0, 0.1]]))
    with pytest.raises(ConfigError, match=r"^defender commands: expected shape \(1, 2\), got "
                                          r"\(0, 2\)$"):
        w.step_frame(np.zeros((0, 2)), np.full((2, 2), np.nan), 0.1)
    with pytest.raises(SimulationError, match=r"^defender commands: row 0 is \[nan, 0.0\]; "
                                              r"allowed: finite numbers$"):
        w.step_frame(np.array([[math.nan, 0.0]]), np.full((2, 2), np.nan), 0.1)
    with pytest.raises(SimulationError, match=r"^attacker targets: row 1 is \[inf, 0.0\]; "
                                              r"allowed: finite numbers or NaN for absent$"):
        w.step_frame(np.zeros((1, 2)), np.array([[1.0, 1.0], [math.inf, 0.0]]), 0.1)
    with pytest.raises(ConfigError, match=r"^attacker targets: expected shape \(0, 2\), got "):
        World(Rink.from_preset("paper"), 1, ()).step_frame(np.zeros((1, 2)), np.zeros((1, 2)),
                                                            0.1)
    with pytest.raises(ConfigError, match=r"attacker positions: expected shape \(2, 2\)"):
        w.set_attacker_positions(np.zeros((3, 2)))
    with pytest.raises(ConfigError, match=r"attacker targets: expected shape \(2, 2\)"):
        w.step_frame(np.zeros((1, 2)), np.zeros((1, 2)), 0.1)
    w.set_defender_positions(np.array([[30.0, 15.0]]))
    w.defender_bodies[0].velocity = (math.nan, 0.0)
    with pytest.raises(SimulationError, match=r"defender 0: non-finite velocity \(nan, "):
        w.step_frame(np.zeros((1, 2)), np.full((2, 2), np.nan), 0.1)


def test_the_puck_reaches_the_state_only_in_flight_mode_with_its_velocity():
    """Puck known in frames 0-2 (x += 0.2 m a frame, 2 m/s) and 4 (a run of one frame: 0 m/s);
    unknown in 3 and 5. No holder in frames 1-3."""
    puck = {"t": [0.0, 0.1, 0.2, 0.4], "x": [15.0, 15.2, 15.4, 14.0], "y": [12.0] * 4}
    data = tiny_scene(puck=puck, puck_holder=["A1", None, None, None, "A1", "A1"])
    scene = scene_from_dict(data)
    on = Simulation(scene, Params(grid=0.5, puck_in_flight=True))
    off = Simulation(scene, PRM)
    want = {0: ((15.0, 12.0), (2.0, 0.0)), 1: ((15.2, 12.0), (2.0, 0.0)),
            2: ((15.4, 12.0), (2.0, 0.0)), 4: ((14.0, 12.0), (0.0, 0.0))}
    for k in range(6):
        att = scene.attackers[k]
        s_on, s_off = on.state_at(k, scene.initial_defenders(), att), off.state_at(
            k, scene.initial_defenders(), att)
        assert s_off.puck is None and s_off.puck_vel is None
        if k in want:
            np.testing.assert_allclose(s_on.puck, want[k][0], atol=1e-12)
            np.testing.assert_allclose(s_on.puck_vel, want[k][1], atol=1e-9)
        else:
            assert s_on.puck is None and s_on.puck_vel is None
    frames = list(on)
    np.testing.assert_allclose(frames[1].puck_vel, (2.0, 0.0), atol=1e-9)
    assert frames[3].puck_vel is None
    for f in frames:  # the recorded puck rides along in every frame, NaN where unknown
        np.testing.assert_array_equal(f.puck, scene.puck[f.frame])
    assert np.isnan(frames[3].puck).all() and frames[2].puck.tolist() == [15.4, 12.0]


def test_the_recorded_goalie_rides_along():
    goalie = {"t": [0.0, 0.1, 0.2], "x": [2.0, 2.1, 2.2], "y": [15.0, 15.0, 15.0]}
    scene = scene_from_dict(tiny_scene(goalie=goalie))
    frames = list(Simulation(scene, PRM))
    assert frames[1].goalie.tolist() == [2.1, 15.0] and np.isnan(frames[4].goalie).all()
    assert list(Simulation(scene_from_dict(tiny_scene()), PRM))[0].goalie is None


def test_the_squeeze_net_counts_each_projection_and_no_attackers_may_be_an_empty_list():
    w = World(Rink.from_preset("paper"), 1, ())
    w.set_defender_positions(np.array([[30.0, 5.0]]))
    body = w.defender_bodies[0]
    body.position = (30.0, 0.2)  # pressed 0.2 m into its radius, past the 0.35 m margin
    w.space.reindex_shapes_for_body(body)
    w.step_frame(np.zeros((1, 2)), [], 1 / 240)  # one physics step
    assert w.n_projections == 1
    assert w.defender_state()[0][0, 1] >= 0.35 - 1e-9  # back on the ice by the margin


def test_a_projection_removes_only_the_outward_velocity_and_the_next_step_tracks_from_it():
    """At (30, 0.2), moving (1, -2) m/s into the bottom boards: the net puts the centre back on
    the safe region's edge, the 0.35 m margin above the corner arcs' chord line (y = 0.35 + R (1 -
    cos(pi/64)), R = 8.5 m: Rink.clamp_inside), and keeps only the velocity along the boards,
    (1, 0); the limits hand that velocity to the next physics step (two steps, no observer)."""
    w = World(Rink.from_preset("paper"), 1, ())
    w.set_defender_positions(np.array([[30.0, 5.0]]))
    body = w.defender_bodies[0]
    body.position, body.velocity = (30.0, 0.2), (1.0, -2.0)
    w.space.reindex_shapes_for_body(body)
    pos, vel = w._enforce_limits([(30.0, 0.2)])
    assert w.rink.corner_radius == 8.5
    assert pos[0] == (30.0, pytest.approx(0.35 + 8.5 * (1 - math.cos(math.pi / 64)), abs=1e-12))
    assert vel == [(1.0, 0.0)]
    assert tuple(body.velocity) == (1.0, 0.0) and w.n_projections == 1
    body.position, body.velocity = (30.0, 0.2), (1.0, -2.0)
    w.space.reindex_shapes_for_body(body)
    w.step_frame(np.zeros((1, 2)), [], 1 / 120)  # two physics steps, projected in the first
    assert w.n_projections >= 2 and w.defender_state()[0][0, 1] >= 0.35 - 1e-9


def test_the_observer_sees_every_physics_step():
    seen: list[int] = []
    sim = Simulation(scene_from_dict(tiny_scene()), PRM, observer=lambda w: seen.append(1))
    list(sim)
    assert len(seen) == 5 * 24  # five frame steps of 24 physics steps (10 fps, 1/240 s)


@pytest.mark.parametrize("in_flight", [False, True])
def test_the_loop_hands_the_controller_the_states_the_checked_constructor_builds(in_flight):
    """The loop builds its states with State.trusted (no checks, no copies): each must be the
    State the checking constructor makes of the same frame, field for field and bit for bit,
    read-only and owning its arrays (the trace frame's defenders are not the state's)."""
    from controllers.command import State

    puck = {"t": [0.0, 0.1, 0.2, 0.4], "x": [15.0, 15.2, 15.4, 14.0], "y": [12.0] * 4}
    scene = scene_from_dict(tiny_scene(puck=puck,
                                       puck_holder=["A1", None, None, None, "A1", "A1"]))
    sim = Simulation(scene, Params(grid=0.5, puck_in_flight=in_flight))
    seen = []
    inner = sim.defence.command

    def command(state):
        seen.append(state)
        return inner(state)

    sim.defence.command = command
    frames = list(sim)
    assert len(seen) == len(frames) == 6
    assert any(s.puck is not None for s in seen) == in_flight
    for fr, got in zip(frames, seen, strict=True):
        want = sim.state_at(fr.frame, fr.def_pos, fr.att_pos)
        for name in ("defenders", "attackers", "attacker_vel", "puck", "puck_vel"):
            a, b = getattr(got, name), getattr(want, name)
            assert (a is None) == (b is None), name
            if a is not None:
                assert a.dtype == np.float64 and a.shape == b.shape and not a.flags.writeable
                assert a.tobytes() == b.tobytes(), name
        assert got.puck_holder == want.puck_holder and type(got) is State
        assert not np.shares_memory(got.defenders, fr.def_pos) and fr.def_pos.flags.writeable
        if got.puck is not None:
            assert not np.shares_memory(got.puck, scene.puck)
