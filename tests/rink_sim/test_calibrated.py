"""The calibrated defence: model JSON, predictions by hand, deterministic fit, runs, CV hygiene."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from scene_fixtures import tiny_scene  # noqa: E402

from rink_sim.calibrate import cv as cvmod  # noqa: E402
from rink_sim.calibrate.fit import design, fit_arrays, fit_model  # noqa: E402
from rink_sim.defences import DefenceSpec, defence_world  # noqa: E402
from rink_sim.defences.calibrated import (  # noqa: E402
    _PERMS,
    MAX_ENUMERATED,
    N_FEAT,
    FormationModel,
    assign,
    features,
    load_model,
)
from rink_sim.sim.scene import load_scene, save_scene, scene_from_dict  # noqa: E402
from rink_sim.sim.world import WorldParams  # noqa: E402


def real_scene(name: str = "tiny", n: int = 40, shift: float = 0.0):
    """A synthetic imported-like scene: two attackers in zone, two real killers goal-side."""
    t = [k / 10 for k in range(n)]
    att = [{"id": "A1", "t": t, "x": [12.0 + shift + 0.05 * k for k in range(n)],
            "y": [10.0 + 0.1 * k for k in range(n)]},
           {"id": "A2", "t": t, "x": [14.0 + shift] * n, "y": [20.0 - 0.1 * k for k in range(n)]}]
    real = [{"id": "K1", "t": t, "x": [8.0 + shift] * n, "y": [11.0 + 0.05 * k for k in range(n)]},
            {"id": "K2", "t": t, "x": [9.0 + shift] * n, "y": [18.0] * n}]
    return scene_from_dict(tiny_scene(name=name, n_frames=n, attackers=att, defenders_real=real,
                                      puck_holder=["A1"] * n))


def test_model_roundtrips_its_json(tmp_path):
    rng = np.random.default_rng(0)
    m = FormationModel(rng.normal(size=(N_FEAT, 8)), rng.normal(size=N_FEAT),
                       rng.uniform(0.5, 2, N_FEAT), {"kp": 3.0}, "test", {"a": 1})
    path = tmp_path / "m.json"
    path.write_text(m.dumps())
    back = load_model(path)
    assert back.dumps() == m.dumps()
    assert back.policy == {"kp": 3.0, "kv": 1.0, "hyst": 1.0, "mem": 0.0}
    np.testing.assert_allclose(back.W, np.round(m.W, 6))


def test_slots_by_hand():
    """W maps only the constant and the centroid's x: slot 0 = (c_x, 0 + 2) in the mirrored
    frame, i.e. y = yc + s·2 with s the side of the centroid."""
    W = np.zeros((N_FEAT, 4))
    W[0, 1] = 2.0        # slot 0 y offset +2 m (mirrored)
    W[1, 0] = 10.0       # slot 0 x = 10·(x/10) = centroid x (mu = 0, sd = 1)
    W[0, 2] = 5.0        # slot 1 at x = 5, y = yc
    m = FormationModel(W, np.zeros(N_FEAT), np.ones(N_FEAT))
    width = 30.0
    att = np.array([[10.0, 20.0], [14.0, 22.0]])          # centroid (12, 21): upper side
    phi, s = features(att, None, np.array([3.0, 15.0]), width)
    assert s == 1.0 and phi[1] == pytest.approx(1.2) and phi[19] == 0.0
    np.testing.assert_allclose(m.slots(phi, s, width), [[12.0, 17.0], [5.0, 15.0]])
    att_low = att.copy()
    att_low[:, 1] = width - att[:, 1]                     # mirror image: lower side
    phi2, s2 = features(att_low, None, np.array([3.0, 15.0]), width)
    assert s2 == -1.0
    np.testing.assert_allclose(phi2, phi)
    np.testing.assert_allclose(m.slots(phi2, s2, width), [[12.0, 13.0], [5.0, 15.0]])


def test_puck_features():
    phi, _ = features(np.array([[10.0, 20.0], [14.0, 22.0]]), np.array([10.0, 20.0]),
                      np.array([3.0, 15.0]), 30.0)
    assert phi[19] == 1.0
    assert phi[15] == pytest.approx(-0.2) and phi[16] == pytest.approx(-0.1)
    assert phi[17] == pytest.approx(0.7) and phi[18] == pytest.approx(0.5)


def test_fit_recovers_a_fixed_formation():
    """Killers always at fixed spots (mirrored frame) relative to nothing: the fit must put the
    slots on them (the constant carries it)."""
    rng = np.random.default_rng(1)
    n = 400
    Phi = np.column_stack([np.ones(n), rng.normal(size=(n, N_FEAT - 1))])
    S = np.ones(n)
    R = np.full((n, 6, 2), np.nan)
    spots = np.array([[5.0, 2.0], [8.0, -3.0]])
    R[:, :2] = spots + 15.0 * np.array([0.0, 1.0])        # y relative to yc = 15
    R[::2, :2] = R[::2, 1::-1]                            # killer order must not matter
    W, mu, sd = fit_arrays(Phi, S, R, 30.0, lam=1.0, K=2)
    sl = FormationModel(np.c_[W, np.zeros((N_FEAT, 0))], mu, sd).slots(Phi[0], 1.0, 30.0)
    got = sorted(map(tuple, np.round(sl, 2)))
    want = sorted(map(tuple, spots + [0.0, 15.0]))
    np.testing.assert_allclose(got, want, atol=0.05)


def test_fit_is_deterministic():
    scenes = [real_scene("a-p1-pp1"), real_scene("a-p1-pp2", shift=1.0)]
    assert fit_model(scenes).dumps() == fit_model(scenes).dumps()
    d = design(scenes)
    assert d.Phi.shape == (80, N_FEAT) and np.isfinite(d.R[:, :2]).all()
    assert d.zone.all() and d.win.all()


def test_world_defaults_apply_unless_the_user_set_them():
    wp = defence_world("calibrated", None)
    assert wp is not None and (wp.vmax, wp.a_max) == (7.0, 4.4)
    assert wp.vmax * wp.max_dt <= 0.1 * (wp.radius + min(wp.board_radius, wp.goal_post_radius))
    mine = WorldParams(vmax=5.0)
    kept = defence_world(DefenceSpec("calibrated", world_fixed=frozenset({"vmax"})), mine)
    assert kept is not None and (kept.vmax, kept.a_max) == (5.0, 4.4)
    assert defence_world("paper", mine) is mine


@pytest.mark.parametrize("r, c", [(3, 4), (5, 5), (7, 7), (8, 8), (10, 10), (6, 10)])
def test_assign_finds_a_planted_optimum_at_any_size(r, c):
    """A unique optimum planted in the costs (0 on one injective pairing, >= 1 elsewhere) is
    found both by the enumeration (<= 7! pairings) and, beyond it, by the solver, which must not
    enumerate (10 defenders would be 3.6 million pairings a frame)."""
    rng = np.random.default_rng(r * 100 + c)
    planted = rng.permutation(c)[:r]
    cost = 1.0 + rng.random((r, c)) * 9.0
    cost[np.arange(r), planted] = 0.0
    _PERMS.pop((r, c), None)
    np.testing.assert_array_equal(assign(cost), planted)
    assert ((r, c) in _PERMS) == (math.perm(c, r) <= MAX_ENUMERATED)


def test_run_calibrated_out_of_the_box(tmp_path):
    from rink_sim.cli.main import main

    for scene in ("finland", str(save_scene(real_scene(), tmp_path / "tiny.json"))):
        trace = tmp_path / "t.csv"
        assert main(["run", "--scene", scene, "--defence", "calibrated", "--no-video",
                     "--no-metrics", "-q", "--duration", "1.5", "--trace", str(trace)]) == 0
        meta = json.loads(trace.with_suffix(".meta.json").read_text())
        assert meta["defence"]["name"] == "calibrated+safety"
        assert (meta["world"]["vmax"], meta["world"]["a_max"]) == (7.0, 4.4)


def test_cv_never_fits_on_the_held_out_game():
    scenes = [real_scene(f"{g}-p1-pp{i}", shift=i) for g in ("ga", "gb", "gc") for i in (1, 2)]
    seen: list[set[str]] = []

    def fake_fit(train, budget, engine):
        seen.append({cvmod.game_of(s) for s in train})
        return fit_model(train)

    res = cvmod.cross_validate(scenes, budget=1, fit=fake_fit, fixed=("static",),
                               fitted_baselines=False)
    assert [sorted(s) for s in seen] == [["gb", "gc"], ["ga", "gc"], ["ga", "gb"]]
    assert res.games == ["ga", "gb", "gc"]
    assert set(res.sums) == {"static", "calibrated", "calibrated, no QP",
                             "calibrated slots, placed"}
    assert set(res.coach.per) == {s.name for s in scenes}


def test_shipped_model_loads_with_provenance():
    m = load_model()
    assert "Big Data Cup 2022" in m.provenance and m.K >= 4
    assert load_scene("finland")  # the built-in scene the model runs on


def test_deviation_by_hand():
    from rink_sim.analysis.deviation import deviation_rows, deviations

    sim = np.array([[[0.0, 0.0], [10.0, 0.0]], [[0.0, 0.0], [10.0, 0.0]]])
    real = np.array([[[9.0, 0.0], [0.0, 3.0]], [[np.nan, np.nan], [10.0, 4.0]]])
    dev = deviations(sim, real)
    np.testing.assert_allclose(dev, [[1.0, 3.0], [np.nan, 4.0]])
    rows = deviation_rows(["K1", "K2"], np.array([0.0, 0.1]), dev)
    assert [r["killer"] for r in rows] == ["K2", "K1"]
    assert rows[0]["mean_m"] == pytest.approx(3.5) and rows[0]["worst_t_s"] == pytest.approx(0.1)


def test_paper_fit_starts_from_the_defaults_and_is_seeded():
    pytest.importorskip("optuna")
    from controllers.params import Params
    from rink_sim.calibrate.baselines import PAPER_SPACE, fit_paper, paper_setting, score_paper
    from rink_sim.calibrate.fit import windows_of
    from rink_sim.sim.world import WorldParams

    train = [real_scene("a-p1-pp1", n=40)]
    one, s1 = fit_paper(train, budget=1)
    assert set(one) == set(PAPER_SPACE) and {"tau", "vmax", "goal_offset"} <= set(one)
    prm, wp = paper_setting(one)
    assert prm == Params() and wp == WorldParams()  # candidate 0: the defaults
    tot, cnt = score_paper(one, windows_of(train))
    assert s1 == pytest.approx(tot / cnt)
    assert fit_paper(train, budget=3) == fit_paper(train, budget=3)


def test_params_file_physics_win_over_the_defence_defaults(tmp_path):
    from rink_sim.cli.main import main

    prm = tmp_path / "v5.toml"
    prm.write_text("[physics]\nvmax = 5.0\n")
    trace = tmp_path / "t.csv"
    assert main(["run", "--scene", "finland", "--defence", "calibrated", "--params", str(prm),
                 "--duration", "0.5", "--no-video", "--no-metrics", "-q",
                 "--trace", str(trace)]) == 0
    world = json.loads(trace.with_suffix(".meta.json").read_text())["world"]
    assert (world["vmax"], world["a_max"]) == (5.0, 4.4)


def test_calibrate_checks_its_outputs_before_fitting(tmp_path, capsys, monkeypatch):
    from rink_sim.calibrate import cv
    from rink_sim.cli.main import main

    def never(*a, **k):
        raise AssertionError("fitting started before the outputs were checked")

    monkeypatch.setattr(cv, "cross_validate", never)
    monkeypatch.setattr(cv, "fit_fold", never)
    scene = save_scene(real_scene(), tmp_path / "tiny.json")
    missing = tmp_path / "no-such-folder" / "model.json"
    assert main(["calibrate", "--scenes", str(scene), "--cv", "game", "-o", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "no-such-folder" in err
    (tmp_path / "model.cv.png").mkdir()  # a folder where the CV chart would go
    assert main(["calibrate", "--scenes", str(scene), "--cv", "game",
                 "-o", str(tmp_path / "model.json")]) == 2
    assert "model.cv.png" in capsys.readouterr().err
    assert not (tmp_path / "model.json").exists()


def test_calibrate_never_writes_its_model_over_an_input_scene(tmp_path, capsys):
    from rink_sim.cli.main import main

    scene = save_scene(real_scene(), tmp_path / "tiny.json")
    before = scene.read_bytes()
    assert main(["calibrate", "--scenes", str(scene), "-o", str(scene)]) == 2
    assert "same file as the input scene" in capsys.readouterr().err
    assert scene.read_bytes() == before


def test_placed_cv_is_the_cv_placed_row_and_never_fits_on_the_held_out_game(monkeypatch):
    scenes = [real_scene(f"{g}-p1-pp{i}", shift=i + 3 * j)
              for j, g in enumerate(("ga", "gb", "gc")) for i in (1, 2)]
    full = cvmod.cross_validate(scenes, budget=1, fixed=(), fitted_baselines=False)
    seen: list[set[str]] = []

    def spy(train, *a, **k):
        seen.append({cvmod.game_of(s) for s in train})
        return fit_model(train, *a, **k)

    monkeypatch.setattr(cvmod, "fit_model", spy)
    quick = cvmod.placed_cv(scenes)
    assert [sorted(s) for s in seen] == [["gb", "gc"], ["ga", "gc"], ["ga", "gb"]]
    assert set(quick.sums) == {cvmod.PLACED}
    assert quick.sums[cvmod.PLACED] == full.sums[cvmod.PLACED]
    assert all(np.isfinite(quick.mean(cvmod.PLACED, [g])) for g in quick.games)
    with pytest.raises(ValueError, match="1 game"):
        cvmod.placed_cv(scenes[:2])


def test_calibrate_cv_placed_prints_the_folds_and_writes_the_model(tmp_path, capsys):
    from rink_sim.cli.main import main

    files = [str(save_scene(real_scene(f"{g}-p1-pp1", shift=s), tmp_path / f"{g}.json"))
             for g, s in (("ga", 0.0), ("gb", 1.0), ("gc", 2.0))]
    out = tmp_path / "m.json"
    assert main(["calibrate", "--scenes", *files, "--cv", "placed", "--budget", "1",
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| calibrated slots, placed |" in text and "| ga | gb | gc | total |" in text
    assert load_model(out).info["scenes"] == ["ga-p1-pp1", "gb-p1-pp1", "gc-p1-pp1"]
    assert not out.with_suffix(".cv.png").exists()
    assert main(["calibrate", "--scenes", files[0], "--cv", "placed", "-o", str(out)]) == 2
    assert "--cv placed: the scenes hold 1 game(s) ('ga'); need >= 2" in capsys.readouterr().err


def test_extra_defenders_get_distinct_targets_by_hand():
    """Up to K slots the slots themselves; one extra half way between the slots' mean and the goal
    point; more extras side by side across the goal, EXTRA_SPACING apart, centred there."""
    from rink_sim.defences.calibrated import EXTRA_SPACING, extend

    slots = np.array([[10.0, 10.0], [10.0, 20.0], [20.0, 10.0], [20.0, 20.0]])  # mean (15, 15)
    goal = np.array([3.0, 15.0])
    np.testing.assert_array_equal(extend(slots, 3, goal), slots[:3])
    np.testing.assert_array_equal(extend(slots, 5, goal)[4], [9.0, 15.0])
    got = extend(slots, 7, goal)
    np.testing.assert_array_equal(got[:4], slots)
    s = EXTRA_SPACING
    np.testing.assert_allclose(got[4:], [[9.0, 15.0 - s], [9.0, 15.0], [9.0, 15.0 + s]])
    d = np.hypot(*(got[:, None] - got[None]).transpose(2, 0, 1))
    assert d[np.triu_indices(7, 1)].min() >= s - 1e-12
