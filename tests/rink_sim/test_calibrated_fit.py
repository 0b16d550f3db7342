"""The calibrated defence's fit and policy against hand-computed cases: the robust (IRLS) slot
fit, the matching with more killers than slots, the per-frame score, the fading memory of the
start, its safety settings and the coach's per-power-play deviations."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))
from test_calibrated import real_scene  # noqa: E402

from controllers.command import State  # noqa: E402
from controllers.params import Params  # noqa: E402
from rink_sim.calibrate.coach import Deviations, window_origin  # noqa: E402
from rink_sim.calibrate.fit import fit_arrays, frame_scores, match, placed  # noqa: E402
from rink_sim.calibrate.windows import matched_distance, sub_scene  # noqa: E402
from rink_sim.defences import defence_safety, make_defence  # noqa: E402
from rink_sim.defences.calibrated import N_FEAT, CalibratedDefence, FormationModel  # noqa: E402


def test_robust_fit_is_the_median_not_the_mean():
    """One slot, one killer per frame at y = 0 (90 %) or y = 10 (10 %), nothing to explain it:
    least squares puts the slot at the mean (1.0), the sum of distances is smallest at the
    median (0)."""
    n = 400
    rng = np.random.default_rng(0)
    Phi = np.column_stack([np.ones(n), rng.normal(size=(n, N_FEAT - 1)) * 1e-3])
    R = np.full((n, 6, 2), np.nan)
    R[:, 0] = [5.0, 15.0]
    R[::10, 0, 1] = 25.0                                   # 10 % of frames 10 m off
    S = np.ones(n)
    for eps, want in ((1e6, 16.0), (0.05, 15.0)):          # eps huge: equal weights = ridge
        W, mu, sd = fit_arrays(Phi, S, R, 30.0, lam=1.0, K=1, eps=eps)
        sl = FormationModel(np.c_[W], mu, sd).slots(mu.copy(), 1.0, 30.0)  # mean frame
        assert sl[0] == pytest.approx([5.0, want], abs=0.1)


def test_match_with_more_killers_than_slots():
    """Two slots, three killers seen: each slot takes one killer (the pair of least total
    distance); the third is left over (-1)."""
    slots = np.array([[[0.0, 0.0], [10.0, 0.0]]])
    R = np.full((1, 6, 2), np.nan)
    R[0, :3] = [[9.0, 0.0], [0.5, 0.0], [3.0, 0.0]]
    assert match(R, slots)[0, :3].tolist() == [1, 0, -1]
    assert frame_scores(R, slots)[0] == pytest.approx(0.75)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 6), st.integers(1, 5))
def test_frame_scores_equal_the_hungarian_matched_distance(seed, v, k):
    rng = np.random.default_rng(seed)
    slots = rng.uniform(0, 30, (1, k, 2))
    R = np.full((1, 6, 2), np.nan)
    R[0, :v] = rng.uniform(0, 30, (v, 2))
    assert frame_scores(R, slots)[0] == pytest.approx(matched_distance(slots[0], R[0, :v]))


def test_frame_scores_nan_without_killers():
    assert np.isnan(frame_scores(np.full((1, 6, 2), np.nan), np.zeros((1, 2, 2)))[0])


def const_model(points, policy=None):
    """Slots at fixed mirrored points (the constant only): y relative to the rink's middle."""
    W = np.zeros((N_FEAT, 2 * len(points)))
    W[0] = np.ravel(points)
    return FormationModel(W, np.zeros(N_FEAT), np.ones(N_FEAT), policy)


def test_memory_holds_the_start_offset_then_fades():
    """mem > 0: the first target is where the defender starts (u = 0 there), the offset then
    fades as exp(-t/mem); mem = 0 goes straight to the slot."""
    goal = np.array([3.0, 15.0])
    att = np.array([[12.0, 20.0], [14.0, 22.0]])
    d0 = np.array([[10.0, 15.0], [4.0, 15.0]])             # slots at x = 8 and x = 2 (y = 15)
    for mem in (0.0, 2.0):
        m = const_model([[8.0, 0.0], [2.0, 0.0]], {"kp": 1.0, "kv": 0.0, "hyst": 0.0, "mem": mem})
        dfn = CalibratedDefence(m, goal, 30.0, 7.0, 10.0)
        u0 = dfn.command(State(d0, att, np.zeros((2, 2)))).u
        if mem == 0:
            np.testing.assert_allclose(u0, [[-2.0, 0.0], [-2.0, 0.0]])
        else:
            np.testing.assert_allclose(u0, 0.0, atol=1e-12)
            for _ in range(19):                            # frame 20: t = 2 s = mem
                dfn.command(State(d0, att, np.zeros((2, 2))))
            u = dfn.command(State(d0, att, np.zeros((2, 2)))).u
            np.testing.assert_allclose(u, [[-2.0 * (1 - np.exp(-1.0)), 0.0]] * 2, atol=1e-9)


def test_policy_keys_are_checked():
    with pytest.raises(ValueError, match="unknown key 'kd'"):
        const_model([[8.0, 0.0]], {"kd": 1.0})
    with pytest.raises(ValueError, match="allowed finite values >= 0"):
        const_model([[8.0, 0.0]], {"mem": -1.0})


def test_placed_matches_fixed_slots_by_hand():
    """Slots fixed at (8, 15) and (9, 15): the placed score is the hand-made optimal matching
    of the two real killers to them, frame by frame."""
    sc = real_scene(n=20)
    m = const_model([[8.0, 0.0], [9.0, 0.0], [40.0, 0.0], [40.0, 1.0]])
    md = placed(m, sc)
    assert sc.defenders_real is not None
    slots = np.array([[8.0, 15.0], [9.0, 15.0], [40.0, 15.0], [40.0, 16.0]])
    for k in range(20):
        r = sc.defenders_real[k]
        best = min(np.mean([np.hypot(*(r[i] - slots[p[i]])) for i in range(2)])
                   for p in itertools.permutations(range(4), 2))
        assert md[k] == pytest.approx(best)


def test_calibrated_runs_behind_its_own_safety_settings():
    sc = real_scene()
    built = make_defence("calibrated", sc, Params())
    assert defence_safety("calibrated").gains == (1.0, 1.0, 2.0)  # attackers approached at 2/s
    assert defence_safety("paper").gains == (1.0, 1.0, 1.0)
    assert built.filter.safety.gains == (1.0, 1.0, 2.0)  # type: ignore[attr-defined]
    assert built.filter._builder.alpha_attackers == 2.0  # type: ignore[attr-defined]


def test_coach_deviations_per_power_play_by_hand():
    sc = real_scene("g-p1-pp1", n=20)
    w = sub_scene(sc, 5, 20)
    assert window_origin(w) == ("g-p1-pp1", 5)
    assert w.defenders_real is not None
    sim = np.zeros((15, 4, 2))
    sim[:, 0] = w.defenders_real[:, 0] + [3.0, 4.0]        # K1 5 m off
    sim[:, 1] = w.defenders_real[:, 1] + [1.0, 0.0]        # K2 1 m off
    sim[:, 2:] = [60.0, 1.0]                               # the others far away
    dv = Deviations()
    md = dv.add(w, sim)
    np.testing.assert_allclose(md, 3.0)
    rows = {r["killer"]: r for r in dv.rows()}
    assert rows["K1"]["mean_m"] == pytest.approx(5.0) and rows["K2"]["mean_m"] == pytest.approx(1.0)
    assert rows["K1"]["worst_t_s"] == pytest.approx(0.5)   # frame 5 of the power play, 10 fps
    table = dv.pp_table()
    assert "| g-p1-pp1 | 15 | 3.00 | 3.00 | K1 (5.00) | K1 5.0 m at 0.5 s |" in table


def _design(seed: int, n: int, windows: bool):
    from rink_sim.calibrate.fit import Design

    rng = np.random.default_rng(seed)
    Phi = np.column_stack([np.ones(n), rng.normal(size=(n, N_FEAT - 1))])
    R = np.full((n, 6, 2), np.nan)
    R[:, :4] = rng.uniform(0, 30, (n, 4, 2))
    S = np.ones(n)
    return Design(Phi, S, R, np.ones(n, bool), np.full(n, windows), Phi.copy(), np.zeros(n))


def test_choose_lam_never_holds_out_a_game_without_window_frames():
    """A training game with no in-zone window frames has nothing to score: it is fitted on but
    never held out (it used to end the inner CV with a ValueError), and with no game to hold
    out the grid's middle value is taken."""
    from rink_sim.calibrate.fit import LAM_GRID, choose_lam

    parts = {"a": _design(1, 120, True), "b": _design(2, 120, True), "c": _design(3, 120, False)}
    lam, scores = choose_lam(parts, 30.0)
    assert lam in LAM_GRID and sorted(scores) == sorted(f"{v:g}" for v in LAM_GRID)
    assert all(np.isfinite(v) and v > 0 for v in scores.values())
    none = {g: _design(i, 120, False) for i, g in enumerate("ab")}
    assert choose_lam(none, 30.0) == (LAM_GRID[len(LAM_GRID) // 2], {})
