"""Absent attackers: the controller sees only the attackers present, and its answers come back on
the right rows. The puck holder's index, the velocities around a gap, the pass-cut target and
its h are checked against the scene's recorded tracks, by hand.

Scene (paper rink, 10 fps, 8 frames), attackers in the order A2, A1, A3: A2 is present in frames
0-2 and 5-7 only and holds the puck after its gap (frames 5-7); A1 skates +x at 1 m/s near the
goal (the receiver; scene row 1, but row 0 of the present attackers while A2 is away); A3 holds the
puck before (frames 0-4); A4 stands far out (scene row 3), so a holder index that ignored the gap
would silently name A4 instead of A3. Defender D1 starts on the lane A1 -> A3.
"""

from __future__ import annotations

import numpy as np
import pytest
from hand_formulas import h_hand

from controllers.params import Params
from rink_sim.sim.scene import scene_from_dict
from rink_sim.sim.simulation import Simulation

FPS = 10
K = range(8)
A1 = [(9.0 + 0.1 * k, 14.5) for k in K]  # 1 m/s in x
A2 = ({k: (20.0 + 0.2 * k, 24.0) for k in (0, 1, 2)}
      | {k: (14.0 - 0.1 * (k - 5), 21.0 + 0.05 * (k - 5)) for k in (5, 6, 7)})
A3 = [(13.0, 18.0 - 0.05 * k) for k in K]  # -0.5 m/s in y
A4 = [(35.0, 8.0)] * 8
HOLDER = ["A3"] * 5 + ["A2"] * 3
DEFENDERS = [(11.0, 16.4), (25.0, 5.0), (28.0, 27.0), (40.0, 15.0)]


def track(name: str, pts: dict[int, tuple[float, float]]) -> dict:
    ks = sorted(pts)
    return {"id": name, "t": [k / FPS for k in ks], "x": [pts[k][0] for k in ks],
            "y": [pts[k][1] for k in ks]}


@pytest.fixture(scope="module")
def scene():
    return scene_from_dict({
        "format": "rink_sim.scene/1", "name": "gap", "description": "A2 leaves and comes back",
        "provenance": "hand-written for the tests", "rink": "paper", "fps": FPS, "n_frames": 8,
        "n_defenders": 4, "defenders_initial": [list(d) for d in DEFENDERS],
        "attackers": [track("A2", A2), track("A1", dict(enumerate(A1))),
                      track("A3", dict(enumerate(A3))), track("A4", dict(enumerate(A4)))],
        "puck_holder": HOLDER,
    })


@pytest.fixture(scope="module")
def frames(scene):
    return list(Simulation(scene, Params(grid=0.25)))


# velocities by hand: centred differences of half-width <= 2 inside a run, one-sided at its ends
V_A2 = {0: (2.0, 0.0), 1: (2.0, 0.0), 2: (2.0, 0.0), 5: (-1.0, 0.5), 6: (-1.0, 0.5),
        7: (-1.0, 0.5)}


@pytest.mark.parametrize("k", list(K))
def test_state_holds_the_present_attackers_in_order_with_the_holder_reindexed(scene, k):
    sim = Simulation(scene, Params(grid=0.25))
    state = sim.state_at(k, np.array(DEFENDERS), scene.attackers[k])
    present = [*([A2[k]] if k in A2 else []), A1[k], A3[k], A4[k]]
    np.testing.assert_allclose(state.attackers, present, atol=1e-12)
    vel = [*([V_A2[k]] if k in A2 else []), (1.0, 0.0), (0.0, -0.5), (0.0, 0.0)]
    np.testing.assert_allclose(state.attacker_vel, vel, atol=1e-9)
    # the holder's row among the present: A3 is row 1 while A2 is away, row 2 before; A2 row 0
    expected = {"A3": 2 if k in A2 else 1, "A2": 0}[HOLDER[k]]
    assert state.puck_holder == expected
    assert tuple(state.attackers[expected]) == pytest.approx(A2[k] if HOLDER[k] == "A2" else A3[k])


def test_pass_cut_targets_and_h_come_back_on_the_scene_rows(scene, frames):
    """Every paired defender cuts the lane of a present attacker other than the holder, named by
    its scene id, with command.target its scene row, and h computed against that attacker."""
    ids = scene.attacker_ids
    pos = {"A1": dict(enumerate(A1)), "A2": A2, "A3": dict(enumerate(A3)),
           "A4": dict(enumerate(A4))}
    seen = set()
    for fr in frames:
        k = fr.frame
        assert fr.puck_holder == HOLDER[k]
        paired = np.flatnonzero(fr.command.target >= 0)
        for di in paired.tolist():
            name = fr.passcut_target[di]
            assert name == ids[fr.command.target[di]] and name != HOLDER[k] and k in pos[name]
            expected = h_hand(fr.def_pos[di], pos[name][k], pos[HOLDER[k]][k], 0.01)
            assert fr.command.h[di] == pytest.approx(expected, rel=1e-9, abs=1e-9)
            seen.add((k, name))
        unpaired = [i for i in range(len(DEFENDERS)) if i not in paired]
        assert all(fr.passcut_target[i] is None for i in unpaired)
        assert all(fr.command.target[i] == -1 for i in unpaired)
        assert all(np.isnan(fr.command.h[i]) for i in unpaired)
    # A1 is cut while A2 is away (A3's lane) and after A2 is back holding the puck (A2's lane)
    assert {(3, "A1"), (4, "A1"), (5, "A1"), (6, "A1")} <= seen


def test_the_trace_velocity_is_nan_exactly_while_absent(frames):
    for fr in frames:
        absent = fr.frame not in A2
        assert np.isnan(fr.att_vel[0]).all() == absent and np.isnan(fr.att_pos[0]).all() == absent
        if not absent:
            np.testing.assert_allclose(fr.att_vel[0], V_A2[fr.frame], atol=1e-9)
        np.testing.assert_allclose(fr.att_vel[1:], [(1.0, 0.0), (0.0, -0.5), (0.0, 0.0)],
                                   atol=1e-9)
