"""The compiled grid terms (rink_sim.analysis.frame_jit) are the numpy reference's very bits.

* :func:`frame_jit.array_sum` against numpy's own ``sum`` of float64 arrays of every size that
  exercises a branch of numpy's pairwise algorithm (fewer than 8, one block, several levels of
  halves): any reordered addition changes the last bits of these wide-range sums;
* :meth:`CoverageFrames.grid_terms` with the kernel against :meth:`CoverageFrames.frame` and
  :func:`centroid_error` (the numpy reference) on real frames (finland, a Big Data Cup power
  play when the data is present), on degenerate frames (defenders on cell centres, two defenders
  on one spot, a bisector through cell centres, defenders off the grid, 1 and 7 defenders) and on
  hypothesis' frames;
* :func:`evaluate` gives the same metrics with and without the kernel.

The grid-terms tests run against both builds of the kernel: numba's JIT and the module compiled
ahead of time (:mod:`rink_sim.aot`) that the metrics process loads.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from real_data import REAL, require_real

from controllers import safety_jit
from controllers.density import DensityGrid
from controllers.params import Params
from rink_sim.analysis import frame_terms
from rink_sim.analysis.frame_terms import CoverageFrames, centroid_error
from rink_sim.analysis.grid_pass import coverage_inputs
from rink_sim.analysis.metrics import _frames, evaluate
from rink_sim.sim.rink import Rink
from rink_sim.sim.scene import Scene, load_scene
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.trace import trace_from_frames

pytestmark = pytest.mark.skipif(not safety_jit.ENABLED, reason="numba is not installed")

LONG_PP = "2022-02-12 Switzerland at ROC/2022-02-12 Switzerland at ROC P3 PP3.csv"


def bits(v: float) -> bytes:
    return struct.pack("<d", v)


@pytest.fixture(scope="module")
def jit():
    mod = frame_terms.kernel()
    assert mod is not None
    return mod


@pytest.fixture(params=["jit", "ahead"])
def grid_kernel(request, jit):
    """The module whose ``grid_terms`` a test checks: numba's JIT, or the ahead-of-time build."""
    return jit if request.param == "jit" else request.getfixturevalue("ahead_kernel")


# ---------------------------------------------------------------- numpy's pairwise sum
def wide(rng: np.random.Generator, n: int) -> np.ndarray:
    """Positive float64 values over ~20 orders of magnitude: no two summation orders agree."""
    return rng.random(n) * 10.0 ** rng.uniform(-10, 10, n)


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 15, 16, 17, 127, 128, 129, 136, 255, 256, 257,
                               1000, 1024, 1031, 4099, 8192, 20000, 79300, 90000])
def test_array_sum_is_numpys_sum(jit, n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        a = wide(rng, n)
        assert bits(jit.array_sum(a, n)) == bits(float(a.sum())), n


@given(st.lists(st.floats(0.0, 1e12, allow_subnormal=False), min_size=0, max_size=700),
       st.integers(0, 2**32 - 1))
def test_array_sum_is_numpys_sum_hypothesis(values, seed):
    a = np.array(values, float)
    a = a * 10.0 ** np.random.default_rng(seed).uniform(-8, 8, len(a))  # wide range
    assert bits(jit_module().array_sum(a, len(a))) == bits(float(a.sum()))


def jit_module():
    mod = frame_terms.kernel()
    assert mod is not None
    return mod


# ---------------------------------------------------------------- grid terms vs frame()
# ``cover``: tests/rink_sim/conftest.py
def check(cover: CoverageFrames, jit, att, vel, holder, d, cent, puck=None) -> None:
    """The kernel's grid terms are frame()'s J and house protection and the centroid error of
    frame()'s exact moments, bit for bit (and the numpy path of grid_terms agrees too)."""
    d = np.asarray(d, float).reshape(-1, 2)
    cent = np.asarray(cent, float).reshape(-1, 2)
    cost, prot, cm, mx, my = cover.frame(att, vel, holder, d, puck)
    want = (cost, prot, centroid_error(cm, mx, my, cent))
    got = cover.grid_terms(att, vel, holder, d, puck, cent, jit=jit)
    ref = cover.grid_terms(att, vel, holder, d, puck, cent, jit=None)
    for w, g, r in zip(want, got, ref, strict=True):
        assert bits(w) == bits(g) == bits(r), (want, got)


def true_centroids(cover: CoverageFrames, att, vel, holder, d) -> np.ndarray:
    """frame()'s centroids, perturbed a little (a realistic self-check error), NaN without
    mass."""
    _, _, cm, mx, my = cover.frame(att, vel, holder, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.column_stack([mx / cm, my / cm])
    return c + 1e-7 * np.arange(1, 2 * len(d) + 1).reshape(-1, 2)


ATT = np.array([[8.0, 12.0], [14.0, 20.0], [22.0, 9.0], [5.0, 24.0], [27.0, 16.0]])
VEL = np.array([[1.0, 0.5], [-0.5, 0.2], [0.0, 0.0], [0.3, -1.0], [-2.0, 0.1]])


@pytest.mark.parametrize("name, d", [
    ("on cell centres", [[10.05, 12.05], [15.05, 15.05], [20.05, 8.05], [4.05, 20.05],
                         [25.05, 25.05]]),
    ("two on one spot", [[10.0, 12.0], [10.0, 12.0], [20.0, 20.0]]),  # a tie in every cell
    # ties inside the kernel's two-defender pass: its first comparison and its second
    ("three on one spot", [[20.0, 20.0], [10.0, 12.0], [10.0, 12.0], [10.0, 12.0]]),
    ("bisector through centres", [[10.0, 13.05], [10.0, 17.05], [20.0, 15.0]]),
    ("mirrored in x", [[13.05, 15.0], [17.05, 15.0]]),
    ("off the grid", [[-5.0, 15.0], [40.0, -3.0], [15.0, 15.0]]),
    ("one defender", [[12.0, 14.0]]),
    ("seven defenders", [[3, 3], [9, 27], [15, 15], [21, 6], [27, 24], [6, 15], [24, 12]]),
    ("twelve defenders", [[x, y] for x in (4.0, 12.0, 20.0, 28.0) for y in (5.0, 15.0, 25.0)]),
])
def test_degenerate_frames(cover, grid_kernel, name, d):
    d = np.asarray(d, float)
    for holder in (None, 1):
        cent = true_centroids(cover, ATT, VEL, holder, d)
        check(cover, grid_kernel, ATT, VEL, holder, d, cent)
        check(cover, grid_kernel, ATT, VEL, holder, d, np.full_like(cent, np.nan))  # none finite
        cent[0] = [np.nan, 3.0]  # one axis only
        check(cover, grid_kernel, ATT, VEL, holder, d, cent)


def test_lowest_index_wins_a_tie(cover, grid_kernel):
    # two defenders on one spot: the first takes every cell, so only its centroid counts;
    # a wrong trace centroid for the second (which has no mass) must not show in the error
    d = np.array([[10.0, 12.0], [10.0, 12.0]])
    _, _, cm, mx, my = cover.frame(ATT, VEL, None, d)
    assert cm[0] > 0 and cm[1] == 0
    cent = np.array([[mx[0] / cm[0], my[0] / cm[0]], [1000.0, 1000.0]])
    got = cover.grid_terms(ATT, VEL, None, d, None, cent, jit=grid_kernel)
    assert got[2] == centroid_error(cm, mx, my, cent) < 1e-9


def test_empty_house_gives_nan(grid_kernel):
    prm = Params()
    rink = Rink.from_preset("paper")
    geom = rink.density_geometry(prm)
    cov = CoverageFrames(DensityGrid(rink.outline, prm, geom), geom)
    cov.house_idx = cov.house_idx[:0]  # a house of no cells holds no mass
    cov._house_runs = cov._house_runs[:0]
    d = np.array([[5.0, 5.0], [25.0, 25.0]])
    cent = true_centroids(cov, ATT, VEL, None, d)
    check(cov, grid_kernel, ATT, VEL, None, d, cent)
    assert math.isnan(cov.grid_terms(ATT, VEL, None, d, None, cent, jit=grid_kernel)[1])


@given(st.lists(st.tuples(st.floats(-3, 33), st.floats(-3, 33)), min_size=1, max_size=8),
       st.lists(st.tuples(st.floats(0, 30), st.floats(0, 30)), min_size=0, max_size=6),
       st.integers(-1, 5), st.booleans())
def test_grid_terms_hypothesis(cover, ahead_or_none, d, att, holder, snap):
    d = np.array(d, float)
    if snap:  # on cell centres: ties between defenders become likely
        d = np.round(d * 2) / 2 + 0.05
    att = np.array(att, float).reshape(-1, 2)
    h = holder if 0 <= holder < len(att) else None
    vel = np.zeros_like(att)
    cent = true_centroids(cover, att, vel, h, d)
    check(cover, jit_module(), att, vel, h, d, cent)
    if ahead_or_none is not None:
        check(cover, ahead_or_none, att, vel, h, d, cent)


def with_house(cov: CoverageFrames, mask: np.ndarray) -> CoverageFrames:
    """``cov`` with the (ny, nx) ``mask`` as its house, in both the reference and the kernel."""
    cov.house_idx = np.flatnonzero(mask)
    cov._house_runs = frame_terms.house_runs(mask)
    cov._hbuf = np.empty(len(cov.house_idx))
    cov._sbuf = np.empty(len(cov.house_idx))
    return cov


def test_house_runs_are_the_masks_cells_in_order():
    rng = np.random.default_rng(7)
    for mask in (np.zeros((3, 4), bool), np.ones((3, 4), bool), rng.random((9, 13)) < 0.5,
                 np.eye(5, dtype=bool), np.array([[True, False, True, True, False, True]])):
        runs = frame_terms.house_runs(mask)
        assert runs.dtype == np.int64 and runs.shape[1:] == (3,)
        cells = [r * mask.shape[1] + c for r, c0, c1 in runs for c in range(c0, c1)]
        assert cells == np.flatnonzero(mask).tolist()
        assert all(c0 < c1 for _, c0, c1 in runs)


def test_a_house_of_many_runs_a_row(grid_kernel):
    # the paper's house is one run a row; the kernel's gather must hold for any shape: several
    # runs a row, runs at either edge, empty and full rows, in every row's cell order
    prm = Params()
    rink = Rink.from_preset("paper")
    geom = rink.density_geometry(prm)
    ny, nx = DensityGrid(rink.outline, prm, geom).layout.shape
    rng = np.random.default_rng(3)
    mask = rng.random((ny, nx)) < 0.3
    mask[:, 0] = mask[:, -1] = True
    mask[5] = False
    mask[6] = True
    cov = with_house(CoverageFrames(DensityGrid(rink.outline, prm, geom), geom), mask)
    assert max(np.bincount(cov._house_runs[:, 0])) > 3
    for d in ([[10.0, 12.0], [20.0, 20.0], [4.0, 27.0]], [[15.05, 15.05]]):
        d = np.asarray(d)
        check(cov, grid_kernel, ATT, VEL, 1, d, true_centroids(cov, ATT, VEL, 1, d))


# ---------------------------------------------------------------- real frames
def frames_of(scene: Scene, duration: float) -> tuple[object, list[tuple], np.ndarray, object]:
    tr = trace_from_frames(list(Simulation(scene, duration=duration)))
    prm = Params()
    fr = _frames(tr, scene)
    vel = np.nan_to_num(scene.attacker_velocities(), nan=0.0)
    inputs = [coverage_inputs(fr.att[k], int(fr.holder[k]), fr.defenders[k], fr.puck[k],
                              vel[fr.frames[k]], prm.puck_in_flight) for k in range(len(fr.t))]
    geom = scene.rink.density_geometry(prm)
    return tr, inputs, fr.cent, CoverageFrames(DensityGrid(scene.rink.outline, prm, geom), geom)


def check_real(scene: Scene, duration: float, jit, ahead=None) -> None:
    tr, inputs, cents, cov = frames_of(scene, duration)
    for args, cent in zip(inputs, cents, strict=True):
        check(cov, jit, *args[:4], cent, args[4])
        if ahead is not None:
            check(cov, ahead, *args[:4], cent, args[4])
    with_kernel = evaluate(tr, scene)
    frame_terms.USE_KERNEL = False
    try:
        without = evaluate(tr, scene)
    finally:
        frame_terms.USE_KERNEL = True
    assert with_kernel.summary.keys() == without.summary.keys()
    for key, v in with_kernel.summary.items():
        assert bits(v) == bits(without.summary[key]), key
    for col, v in with_kernel.per_frame.items():
        assert v.tobytes() == without.per_frame[col].tobytes(), col


def test_real_frames_finland(jit, ahead_or_none, monkeypatch):
    monkeypatch.setattr(frame_terms, "KERNEL_MIN_FRAMES", 0)
    check_real(load_scene("finland"), 4.0, jit, ahead_or_none)


def test_real_frames_power_play(jit, ahead_or_none, monkeypatch):
    require_real()
    from rink_sim.data.bdc import import_bdc

    monkeypatch.setattr(frame_terms, "KERNEL_MIN_FRAMES", 0)
    check_real(import_bdc(REAL / LONG_PP, start=20.0, end=24.0), 4.0, jit, ahead_or_none)


def test_short_runs_skip_numba_unless_loaded(monkeypatch):
    import sys

    monkeypatch.delitem(sys.modules, "numba", raising=False)
    assert frame_terms.kernel(frame_terms.KERNEL_MIN_FRAMES - 1) is None
    assert frame_terms.kernel(frame_terms.KERNEL_MIN_FRAMES) is not None
    monkeypatch.setattr(frame_terms, "USE_KERNEL", False)
    assert frame_terms.kernel() is None
    assert math.isinf(centroid_error(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros((2, 2))))


def test_load_readies_the_very_overload_a_run_calls(jit, cover):
    # frame_jit.load() exists to take numba's first-call cost during set-up: it must load the
    # overload a run then uses, not one of its own (a second would be compiled on the first frame)
    jit.load()
    loaded = set(jit.grid_terms.signatures)
    d = np.array([[10.0, 12.0], [20.0, 20.0]])
    cover.grid_terms(ATT, VEL, 1, d, None, true_centroids(cover, ATT, VEL, 1, d), jit=jit)
    assert set(jit.grid_terms.signatures) == loaded
