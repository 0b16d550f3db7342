"""The calibrated defence's inputs against hand-computed cases: the attacker memory (held,
extrapolated, faded), the puck filter, the soft mirror's weight, prediction and fit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.command import State
from rink_sim.calibrate.fit import fit_arrays
from rink_sim.defences.attack_memory import AttackerMemory, PuckFilter, blend_weight
from rink_sim.defences.calibrated import N_FEAT, CalibratedDefence, FormationModel, features

NAN = [np.nan, np.nan]


def test_memory_holds_then_drops_an_attacker_out_of_view():
    m = AttackerMemory(hold=0.25, extrap=0.0, dt=0.1)
    np.testing.assert_allclose(m.update(np.array([[1.0, 2.0], [5.0, 6.0]])),
                               [[1.0, 2.0], [5.0, 6.0]])
    for _ in range(2):                                     # 0.1 s, 0.2 s out of view: held
        np.testing.assert_allclose(m.update(np.array([[1.5, 2.0], NAN])),
                                   [[1.5, 2.0], [5.0, 6.0]])
    assert m.update(np.array([[2.0, 2.0], NAN])).tolist() == [[2.0, 2.0]]   # 0.3 s > hold


def test_memory_extrapolates_for_at_most_extrap_seconds():
    m = AttackerMemory(hold=10.0, extrap=0.2, dt=0.1)
    m.update(np.array([[0.0, 0.0]]))
    m.update(np.array([[1.0, 0.0]]))                       # 10 m/s along x
    for x in (2.0, 3.0, 3.0, 3.0):                         # +0.1 s, +0.2 s, then capped
        np.testing.assert_allclose(m.update(np.array([NAN])), [[x, 0.0]])


def test_weighted_memory_ramps_in_and_out():
    m = AttackerMemory(0.0, 0.0, dt=0.25, fade=1.0)        # 0.25 per frame
    pts, w = m.update_weighted(np.array([[1.0, 1.0], NAN]))
    assert pts.tolist() == [[1.0, 1.0]] and w.tolist() == [1.0]   # seen at the start: 1
    pts, w = m.update_weighted(np.array([NAN, [4.0, 4.0]]))
    assert pts.tolist() == [[1.0, 1.0], [4.0, 4.0]] and w.tolist() == [0.75, 0.25]
    for _ in range(3):
        pts, w = m.update_weighted(np.array([NAN, [4.0, 4.0]]))
    assert pts.tolist() == [[4.0, 4.0]] and w.tolist() == [1.0]


def test_weighted_features_use_the_weighted_centroid_and_count():
    a = np.array([[10.0, 20.0], [20.0, 26.0]])
    phi, s = features(a, None, np.array([3.0, 15.0]), 30.0, weights=np.array([1.0, 0.5]))
    c = (a[0] + 0.5 * a[1]) / 1.5                          # (13.33, 22)
    assert s == 1.0
    assert phi[1] == pytest.approx(c[0] / 10) and phi[2] == pytest.approx((c[1] - 15) / 10)
    assert phi[10] == pytest.approx(1.5 / 5)
    # the half-weighted attacker is drawn half way to the centroid: x max = (20 + 13.33) / 2
    assert phi[14] == pytest.approx((20.0 + c[0]) / 2 / 10)
    phi1, _ = features(a, None, np.array([3.0, 15.0]), 30.0, weights=np.ones(2))
    np.testing.assert_allclose(phi1, features(a, None, np.array([3.0, 15.0]), 30.0)[0])


def test_puck_filter_is_a_first_order_low_pass():
    f = PuckFilter(tau=0.5, dt=0.1)
    a = 1.0 - math.exp(-0.2)
    assert f.update(np.array([0.0, 0.0])).tolist() == [0.0, 0.0]
    assert f.update(np.array([10.0, 0.0]))[0] == pytest.approx(10 * a)
    assert f.update(None) is None
    assert f.update(np.array([3.0, 4.0])).tolist() == [3.0, 4.0]   # restarts
    assert PuckFilter(0.0, 0.1).update(np.array([7.0, 1.0])).tolist() == [7.0, 1.0]


def test_blend_weight_is_the_logistic_of_the_offset():
    assert blend_weight(0.0, 3.0) == pytest.approx(0.5)
    assert blend_weight(3.0, 3.0) == pytest.approx(1 / (1 + math.exp(-1)))
    assert blend_weight(-3.0, 3.0) == pytest.approx(1 / (1 + math.exp(1)))
    assert (blend_weight(0.0, 0.0), blend_weight(-1e-9, 0.0)) == (1.0, 0.0)


def _const_model(soft: float) -> FormationModel:
    W = np.zeros((N_FEAT, 2))
    W[0] = [5.0, 4.0]                  # one slot at x = 5, 4 m up (in the centroid's frame)
    return FormationModel(W, np.zeros(N_FEAT), np.ones(N_FEAT), inputs={"soft": soft})


def test_soft_mirror_moves_the_slot_smoothly_across():
    """y − yc = (w − (1 − w))·4 = (2w − 1)·4 with w the logistic weight of the centroid's
    offset: 0 on the middle line, ±4·tanh(dy / 2·soft) either side; hard: ±4."""
    goal = np.array([3.0, 15.0])
    for dy in (-6.0, -1.0, 0.0, 2.0):
        a = np.array([[12.0, 15.0 + dy - 1.0], [14.0, 15.0 + dy + 1.0]])
        got = _const_model(4.0).predict(a, None, goal, 30.0)
        assert got[0] == pytest.approx([5.0, 15.0 + 4.0 * math.tanh(dy / 8.0)])
        hard = _const_model(0.0).predict(a, None, goal, 30.0)
        assert hard[0] == pytest.approx([5.0, 15.0 + (4.0 if dy >= 0 else -4.0)])


def test_soft_fit_with_a_tiny_scale_is_the_hard_fit():
    """w is 0 or 1 on every frame, so the soft design rows are the hard ones (Ay = S·Z against
    targets on the rink = Z against mirrored targets): the same W."""
    rng = np.random.default_rng(3)
    n = 300
    Phi = np.column_stack([np.ones(n), rng.normal(size=(n, N_FEAT - 1))])
    S = np.where(rng.uniform(size=n) < 0.5, 1.0, -1.0)
    Phi[:, 2] = np.abs(Phi[:, 2])
    R = np.full((n, 6, 2), np.nan)
    R[:, :2] = rng.uniform(0, 30, (n, 2, 2))
    Alt = Phi.copy()
    Alt[:, 2] *= -1
    Dy = S * 10 * Phi[:, 2] + S * 1e-3
    hard = fit_arrays(Phi, S, R, 30.0, lam=5.0, K=2, iters=4)[0]
    soft = fit_arrays(Phi, S, R, 30.0, lam=5.0, K=2, iters=4, Alt=Alt, Dy=Dy, soft=1e-9)[0]
    np.testing.assert_allclose(soft, hard, atol=1e-8)


def test_defence_remembers_attackers_by_their_track():
    """The track says which attackers the state holds; the one out of view at frame 1 is kept
    at its frame-0 position, so the features (the centroid) do not jump."""
    W = np.zeros((N_FEAT, 2))
    W[1, 0] = 10.0                     # slot x = the centroid's x
    track = np.array([[[10.0, 20.0], [20.0, 20.0]], [[11.0, 20.0], NAN]])
    out = []
    for hold in (0.0, 1.0):
        m = FormationModel(W, np.zeros(N_FEAT), np.ones(N_FEAT), inputs={"hold": hold})
        d = CalibratedDefence(m, np.array([3.0, 15.0]), 30.0, 7.0, 10.0, None,
                              attacker_track=track)
        for k in range(2):
            pres = np.all(np.isfinite(track[k]), axis=1)
            d.k = k
            t = d.targets(State(np.zeros((1, 2)), track[k, pres], np.zeros((pres.sum(), 2))))
        assert t is not None
        out.append(t[0, 0])
    assert out == pytest.approx([11.0, 15.5])


def test_old_models_load_with_the_hard_mirror_and_no_memory():
    m = FormationModel.from_dict({"format": "formation_model/2", "W": np.zeros((N_FEAT, 2)),
                                  "mu": np.zeros(N_FEAT), "sd": np.ones(N_FEAT)})
    assert m.inputs == {"hold": 0.0, "extrap": 0.0, "soft": 0.0, "fade": 0.0, "puck_tau": 0.0}
    with pytest.raises(ValueError, match="inputs: unknown key 'x'"):
        FormationModel(np.zeros((N_FEAT, 2)), np.zeros(N_FEAT), np.ones(N_FEAT),
                       inputs={"x": 1.0})


def test_the_fit_stores_its_inputs_and_the_cli_rejects_a_negative_scale(tmp_path, capsys):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_calibrated import real_scene

    from rink_sim.calibrate.fit import fit_model
    from rink_sim.cli.main import main
    from rink_sim.sim.scene import save_scene

    scenes = [real_scene("a-p1-pp1"), real_scene("a-p1-pp2", shift=1.0)]
    m = fit_model(scenes, inputs={"soft": 4.0})
    assert m.inputs["soft"] == 4.0
    assert FormationModel.from_dict(m.to_dict()).inputs == m.inputs
    scene = save_scene(scenes[0], tmp_path / "s.json")
    out = tmp_path / "m.json"
    assert main(["calibrate", "--scenes", str(scene), "--soft-mirror", "-1", "-o", str(out)]) == 2
    assert "--soft-mirror -1.0: allowed a finite value >= 0" in capsys.readouterr().err
    assert not out.exists()
