"""The compiled column runs and cell sums (controllers.coverage_jit.column_runs, .cell_sums) are
numpy's (controllers.coverage.column_runs and the sums of cell_mass_centroid_unchecked), bit for
bit: on the frames a real run hands the controller, on degenerate frames (defenders level in y,
on grid lines and cell centres, outside the rink, coincident, 1 and 6+ defenders) and on
hypothesis frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import command, coverage, coverage_jit, safety_jit
from controllers.density import DensityGrid
from controllers.geometry import GridLayout

pytestmark = pytest.mark.skipif(not safety_jit.ENABLED, reason="numba is not installed")

GRID = DensityGrid()
LAY = GRID.layout
LONG_PP = "2022-02-12 Switzerland at ROC/2022-02-12 Switzerland at ROC P3 PP3.csv"


def _real_data():
    """tests/rink_sim/real_data.py (where the suite finds the Big Data Cup files)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "rink_sim" / "real_data.py"
    spec = importlib.util.spec_from_file_location("real_data", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def numpy_sums(phi: np.ndarray, x: np.ndarray, lay: GridLayout = LAY, runs=None):
    """numpy's ok flag and cell sums (mass, mx, my), as cell_mass_centroid_unchecked forms them
    (of the given (lo, hi) ``runs``, else of the defenders' own)."""
    pre = coverage._columns(lay)
    n, ny, flat = len(x), lay.ny, phi.T.reshape(-1)
    lo, hi = coverage.column_runs(lay, x) if runs is None else runs
    keep = hi > lo
    key = np.sort(((lo + pre.col_start) * n + np.arange(n)[:, None])[keep])
    ends = np.sort((hi + pre.col_start)[keep])
    starts = key // n
    ok = bool(len(starts) and starts[0] == 0 and ends[-1] == flat.size
              and (starts[1:] == ends[:-1]).all())
    if not ok:
        return ok, None, None, None
    owner = key - starts * n
    m_run = np.add.reduceat(flat, starts).astype(np.float64)
    my_run = np.add.reduceat((flat.reshape(lay.nx, ny) * pre.ys32).reshape(-1), starts)
    return (ok, np.bincount(owner, m_run, minlength=n),
            np.bincount(owner, m_run * pre.xs[starts // ny], minlength=n),
            np.bincount(owner, my_run.astype(np.float64), minlength=n))


def compiled(phi: np.ndarray, x: np.ndarray, lay: GridLayout = LAY):
    pre = coverage._columns(lay)
    if len(x) == 1:  # the tables of coverage._pairs need n >= 2; one defender has no pairs
        pi = pj = np.zeros(0, dtype=np.intp)
        pair_of, first = np.zeros((1, 0), dtype=np.intp), np.zeros((1, 0), dtype=bool)
    else:
        pi, pj, pair_of, first, _ = coverage._pairs(len(x))
    runs = coverage_jit.column_runs(x, pre.xs, lay.ny, pre.inv_h, pre.t0, pi, pj, pair_of, first)
    sums = coverage_jit.cell_sums(x, phi.T.reshape(-1), pre.xs, pre.ys32, lay.ny, pre.inv_h,
                                  pre.t0, pi, pj, pair_of, first)
    return runs, sums


def check(phi: np.ndarray, x: np.ndarray, lay: GridLayout = LAY) -> None:
    x = np.ascontiguousarray(x, dtype=float)
    (lo, hi), (ok, mass, mx, my) = compiled(phi, x, lay)
    ref_lo, ref_hi = coverage.column_runs(lay, x)
    np.testing.assert_array_equal(lo, ref_lo)
    np.testing.assert_array_equal(hi, ref_hi)
    ref = numpy_sums(phi, x, lay)
    assert ok == ref[0]
    if ok:
        for got, want in zip((mass, mx, my), ref[1:], strict=True):
            assert got.tobytes() == want.tobytes()


def a_phi(seed: int, m: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    att = rng.uniform(0.0, 30.0, size=(m, 2))
    return GRID.phi(att, rng.normal(size=(m, 2)), int(rng.integers(0, m)))


def recorded_frames(monkeypatch, scene, duration: float, every: int = 7):
    """The (phi, defenders, layout) the paper controller sums in a run of ``scene``, every
    ``every``-th frame."""
    import rink_sim

    seen: list[tuple[np.ndarray, np.ndarray, GridLayout]] = []
    real = command.cell_mass_centroid_unchecked

    def spy(lay, phi, x):
        seen.append((phi.copy(), np.array(x, dtype=float), lay))
        return real(lay, phi, x)

    monkeypatch.setattr(command, "cell_mass_centroid_unchecked", spy)
    rink_sim.simulate(scene, duration=duration)
    monkeypatch.undo()
    return seen[::every]


def test_real_frames_finland(monkeypatch):
    frames = recorded_frames(monkeypatch, "finland", 4.0)
    assert len(frames) > 10
    for phi, x, lay in frames:
        check(phi, x, lay)


def test_real_frames_power_play(monkeypatch):
    real_data = _real_data()
    real_data.require_real()
    from rink_sim.data.bdc import import_bdc

    scene = import_bdc(real_data.REAL / LONG_PP, start=20.0, end=24.0)
    frames = recorded_frames(monkeypatch, scene, 4.0)
    assert len(frames) > 10 and frames[0][2] != LAY  # the NHL rink's own grid
    for phi, x, lay in frames:
        check(phi, x, lay)


DEGENERATE = {
    "level pair": [[10.0, 12.0], [20.0, 12.0], [15.0, 20.0]],
    "all level": [[5.0, 12.0], [10.0, 12.0], [20.0, 12.0], [25.0, 12.0]],
    "vertical pair": [[10.0, 8.0], [10.0, 22.0], [20.0, 15.0]],
    "on grid lines": [[10.0, 10.0], [20.0, 10.0], [10.0, 20.0], [20.0, 20.0]],
    "on cell centres": [[10.05, 10.05], [20.05, 10.05], [10.05, 20.05], [20.05, 20.05],
                        [15.05, 15.05]],
    "outside the rink": [[-5.0, -3.0], [40.0, 12.0], [15.0, 45.0], [12.0, 12.0]],
    "all outside": [[-5.0, -3.0], [-8.0, 40.0], [-2.0, 15.0]],
    "coincident": [[12.0, 12.0], [12.0, 12.0], [18.0, 20.0]],
    "nearly coincident": [[12.0, 12.0], [12.0, 12.0 + 1e-13], [18.0, 20.0]],
    "one defender": [[14.0, 9.0]],
    "two": [[3.3, 27.1], [26.2, 4.4]],
    "six": [[5.0, 5.0], [25.0, 5.0], [5.0, 25.0], [25.0, 25.0], [15.0, 15.0], [15.0, 5.0]],
    "nine on a lattice": [[a, b] for a in (5.05, 15.05, 25.05) for b in (5.05, 15.05, 25.05)],
    "twelve": [[2.5 * k + 1.0, 30.0 - 2.4 * k] for k in range(12)],
}


@pytest.mark.parametrize("name", list(DEGENERATE))
def test_degenerate_frames(name):
    x = np.array(DEGENERATE[name], dtype=float)
    for seed in (0, 1):
        check(a_phi(seed), x)


def test_one_defender_owns_the_grid():
    phi = a_phi(4)
    (lo, hi), (ok, mass, _, _) = compiled(phi, np.array([[14.0, 9.0]]))
    assert ok and (lo == 0).all() and (hi == LAY.ny).all()
    want = 0.0  # one run per column: its first cell plus the float32 sum of the rest
    for col in phi.T:
        want += float(col[0] + np.add.reduce(col[1:]))
    assert mass[0] == want


@st.composite
def frames(draw):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(1, 9))
    x = rng.uniform([-3.0, -3.0], [33.0, 33.0], size=(n, 2))
    how = draw(st.sampled_from(["free", "level", "grid", "centres", "coincident", "lattice"]))
    if how == "level" and n > 1:
        x[1:, 1] = x[0, 1] if draw(st.booleans()) else x[1:, 1]
        x[1, 1] = x[0, 1]
    elif how == "grid":  # on the grid's lines (cell edges): bisectors through cell edges
        x = np.round(x, 1)
    elif how == "centres":  # on cell centres: bisectors through cell centres (ties)
        x = np.round(x, 1) + 0.05
    elif how == "coincident" and n > 1:
        x[1] = x[0] + [0.0, draw(st.sampled_from([0.0, 1e-13, 1e-12, 1e-9]))]
    elif how == "lattice":  # three- and four-way ties on a square lattice
        x = np.round(x / 2.0) * 2.0 + 0.05
    return a_phi(int(rng.integers(0, 2**31)), int(rng.integers(1, 6))), x


@settings(max_examples=150, deadline=None)
@given(frames())
def test_hypothesis_frames(frame):
    check(*frame)


def test_the_compiled_path_is_the_one_cell_mass_centroid_takes(monkeypatch):
    calls = []
    real = coverage_jit.cell_sums

    def counting(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(coverage_jit, "USE", True)
    monkeypatch.setattr(coverage_jit, "cell_sums", counting)
    x = np.array(DEGENERATE["six"])
    coverage.cell_mass_centroid_unchecked(LAY, a_phi(2), x)
    assert calls == [1]


def check_rows(x: np.ndarray, lay: GridLayout = LAY) -> None:
    """The bisectors' unrounded rows: one reordered operation shows here even where the runs,
    integers after rounding, stay the same."""
    x = np.ascontiguousarray(x, dtype=float)
    if len(x) < 2:
        return
    pre = coverage._columns(lay)
    pi, pj, *_ = coverage._pairs(len(x))
    ref, _, _ = coverage.bisector_rows(lay, x)
    got = coverage_jit.bisector_rows(x, pre.xs, pre.inv_h, pre.t0, pi, pj)
    assert got.tobytes() == ref.tobytes()


@pytest.mark.parametrize("name", list(DEGENERATE))
def test_bisector_rows_degenerate(name):
    check_rows(np.array(DEGENERATE[name]))


@settings(max_examples=100, deadline=None)
@given(frames())
def test_bisector_rows_hypothesis(frame):
    check_rows(frame[1])


def test_bisector_rows_real(monkeypatch):
    for _, x, lay in recorded_frames(monkeypatch, "finland", 2.0, every=3):
        check_rows(x, lay)


def _broken_runs(kind: str, n: int = 3):
    """Runs of three defenders that tile every column but one, broken in the way ``kind``."""
    x = np.array(DEGENERATE["level pair"])
    lo, hi = (r.copy() for r in coverage.column_runs(LAY, x))
    c = 150
    owner = int(np.argmax(hi[:, c] - lo[:, c]))
    if kind == "gap":  # a row of column c owned by none
        hi[owner, c] -= 1
    elif kind == "overlap":  # a row of column c owned twice
        other = (owner + 1) % n
        lo[other, c], hi[other, c] = lo[owner, c], lo[owner, c] + 1
    elif kind == "first column short":  # the grid's very first cell owned by none
        c, owner = 0, int(np.argmin(lo[:, 0]))
        lo[owner, 0] += 1
    elif kind == "last column short":
        owner = int(np.argmax(hi[:, -1]))
        hi[owner, -1] -= 1
    elif kind == "none in a column":
        lo[:, c] = hi[:, c] = 0
    return x, (lo, hi)


@pytest.mark.parametrize("kind", ["intact", "gap", "overlap", "first column short",
                                  "last column short", "none in a column"])
def test_runs_that_do_not_tile_are_refused_as_numpy_refuses_them(kind):
    phi = a_phi(5)
    x, (lo, hi) = _broken_runs(kind)
    pre = coverage._columns(LAY)
    ok, mass, mx, my = coverage_jit.run_sums(phi.T.reshape(-1), lo, hi, pre.xs, pre.ys32, LAY.ny)
    ref = numpy_sums(phi, x, runs=(lo, hi))
    assert ok == ref[0] == (kind == "intact")
    if ok:
        for got, want in zip((mass, mx, my), ref[1:], strict=True):
            assert got.tobytes() == want.tobytes()


def test_long_runs_of_the_paper_step_import_numba_short_ones_do_not():
    """In a fresh process: a run shorter than IMPORT_MIN_FRAMES leaves numba unloaded, a longer
    one of the paper's defence (alone or behind the QP) loads it, one of another defence not."""
    import os
    import subprocess
    import sys

    script = """
import sys
from controllers import coverage
from controllers.params import Params
from rink_sim.defences import make_defence
from rink_sim.sim.scene import load_scene
from rink_sim.sim.simulation import Simulation
scene = load_scene("finland")
out = []
Simulation(scene)
out.append("numba" in sys.modules)
coverage.IMPORT_MIN_FRAMES = scene.n_frames
Simulation(scene, defence=make_defence("static", scene, Params()))
out.append("numba" in sys.modules)
Simulation(scene, duration=1.0)
out.append("numba" in sys.modules)
Simulation(scene)
out.append("numba" in sys.modules and coverage.prepare_for_run(None))
print(out)
"""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    got = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                         timeout=120)
    assert got.returncode == 0, got.stderr
    assert got.stdout.split("\n")[-2] == "[False, False, False, True]"


def test_a_first_compile_warns(monkeypatch, caplog):
    monkeypatch.setattr(coverage_jit, "_warned", False)
    monkeypatch.setattr(coverage_jit, "cached", lambda: False)
    with caplog.at_level("WARNING"):
        coverage_jit.warn_if_compiling()
        coverage_jit.warn_if_compiling()
    assert [r.getMessage().startswith("compiling the coverage step") for r in caplog.records] \
        == [True]
    monkeypatch.setattr(coverage_jit, "_warned", False)
    monkeypatch.undo()
    coverage.cell_mass_centroid_unchecked(LAY, a_phi(1), np.array(DEGENERATE["two"]))
    assert coverage_jit.cached()  # compiled in this suite (or loaded): now in the cache
