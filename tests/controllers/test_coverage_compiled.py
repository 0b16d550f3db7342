"""The compiled cell sums (controllers.coverage_jit) are numpy's, bit for bit: on random and
degenerate frames, and over whole runs of the paper's defence, with and without the safety QP."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import coverage, coverage_jit, safety_jit
from controllers.density import DensityGrid

pytestmark = pytest.mark.skipif(not safety_jit.ENABLED, reason="numba is not installed")

GRID = DensityGrid()


def _both(phi: np.ndarray, x: np.ndarray):
    try:
        coverage_jit.USE = False
        ref = coverage.cell_mass_centroid_unchecked(GRID.layout, phi, x)
        coverage_jit.USE = True
        got = coverage.cell_mass_centroid_unchecked(GRID.layout, phi, x)
    finally:
        coverage_jit.USE = True
    return ref, got


@st.composite
def frames(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n, m = draw(st.integers(2, 7)), draw(st.integers(1, 6))
    x = rng.uniform([-2.0, -2.0], [32.0, 32.0], size=(n, 2))
    how = draw(st.sampled_from(["free", "level", "centres", "coincident", "lattice"]))
    if how == "level":  # a pair level in y: its bisector runs along a column
        x[1, 1] = x[0, 1]
    elif how == "centres":  # on cell centres: bisectors through cell centres (ties)
        x = np.round(x, 1) + 0.05
    elif how == "coincident":
        x[1] = x[0] + [0.0, 1e-13]
    elif how == "lattice":  # three-way ties on a square lattice
        x = np.round(x / 2.0) * 2.0 + 0.05
    att = rng.uniform([0.0, 0.0], [30.0, 30.0], size=(m, 2))
    phi = GRID.phi(att, rng.normal(size=(m, 2)), int(rng.integers(0, m)))
    return phi, x


@settings(max_examples=120)
@given(frames())
def test_compiled_cells_are_numpys_bits(frame):
    phi, x = frame
    (m0, c0), (m1, c1) = _both(phi, x)
    assert m0.tobytes() == m1.tobytes()
    assert c0.tobytes() == c1.tobytes()


def test_compiled_runs_are_numpys():
    rng = np.random.default_rng(3)
    pre = coverage._columns(GRID.layout)
    for _ in range(50):
        x = rng.uniform(0.0, 30.0, size=(int(rng.integers(2, 7)), 2))
        pi, pj, pair_of, first, _ = coverage._pairs(len(x))
        got = coverage_jit.column_runs(x, pre.xs, GRID.layout.ny, pre.inv_h, pre.t0, pi, pj,
                                       pair_of, first)
        for a, b in zip(coverage.column_runs(GRID.layout, x), got, strict=True):
            np.testing.assert_array_equal(a, b)


def test_inactive_until_numba_is_loaded(monkeypatch):
    import sys

    monkeypatch.setattr(coverage_jit, "USE", True)
    monkeypatch.delitem(sys.modules, "numba")
    assert not coverage_jit.active()
    monkeypatch.undo()
    assert coverage_jit.active()  # the suite has loaded it (safety_jit imports it)


@pytest.mark.parametrize("defence", ["paper", "paper+safety"])
def test_a_whole_run_is_the_same_bytes(monkeypatch, tmp_path, defence):
    import rink_sim
    from rink_sim.defences import DefenceSpec

    traces = []
    for force in (False, True):
        monkeypatch.setattr(coverage_jit, "USE", force)
        spec = DefenceSpec("paper", safety=defence != "paper")
        run = rink_sim.simulate("finland", defence=spec, duration=6.0)
        traces.append(rink_sim.write_trace(run, tmp_path / f"{force}.csv").read_bytes())
    assert traces[0] == traces[1]


@pytest.mark.skipif(not safety_jit.ENABLED, reason="numba's JIT is disabled")
@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 16, 127, 128, 129, 130, 136, 255, 256, 257, 260,
                               300, 513, 1031, 4099])
def test_pairwise_sums_walk_numpys_tree(n):
    # every branch of numpy's float32 pairwise sum (a block of < 8, a block of <= 128, one and
    # several levels of halving): reduceat's sum of a run is its first cell plus the pairwise sum
    # of the rest, and the y moment sums the float32 products numpy forms first
    rng = np.random.default_rng(n)
    a = rng.random(n + 3).astype(np.float32) * np.float32(1e3)
    ys = (rng.random(n + 3) * 50).astype(np.float32)
    lo = 2
    m, y = coverage_jit._pairwise2(a, lo + 1, n - 1, ys, 0)
    want_m = np.add.reduceat(a[lo:lo + n], [0])[0]
    want_y = np.add.reduceat(a[lo:lo + n] * ys[lo:lo + n], [0])[0]
    assert (a[lo] + m).tobytes() == want_m.tobytes()
    assert (a[lo] * ys[lo] + y).tobytes() == want_y.tobytes()
