"""The metrics of a run measured in blocks of frames are those of all of its frames at once.

The metrics process (:mod:`rink_sim.runs.metricworker`) measures each batch of frames as the
simulation hands it over; :func:`rink_sim.analysis.metrics.evaluate` measures the whole trace.
Every per-frame number, the CSV rows and the summary must be the very same bits for any
split of the frames into blocks (an absent attacker, a puck holder and real defenders, some
unseen, included).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs
from hypothesis.extra import numpy as hnp

from controllers.params import Params
from rink_sim.analysis.deviation import deviation_csv_rows, deviations
from rink_sim.analysis.frame_measures import PER_FRAME_COLUMNS, join, measure, summarise
from rink_sim.analysis.grid_pass import GridSeries
from rink_sim.analysis.metrics import _frames
from rink_sim.analysis.metrics_io import metrics_csv_rows
from rink_sim.sim.scene import load_scene
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.trace import trace_from_frames


@pytest.fixture(scope="module")
def run():
    scene = load_scene("finland")
    fr = _frames(trace_from_frames(list(Simulation(scene, duration=2.0))), scene)
    att = fr.att.copy()
    att[5:9, 1] = np.nan  # an attacker out of view
    geom = scene.rink.density_geometry(Params())
    held = np.flatnonzero(fr.holder >= 0)[:12]
    assert len(held)
    for k in held:  # a receiver in the house in frames with a holder: lanes to measure
        j = (int(fr.holder[k]) + 1) % att.shape[1]
        att[k, j] = np.asarray(geom.house_centre) + [0.1 * (k % 5), 0.0]
    rng = np.random.default_rng(7)
    real = fr.defenders + rng.normal(0.0, 2.0, fr.defenders.shape)
    real[::3, 2] = np.nan  # a real defender unseen in some frames
    real[4, :] = np.nan  # and none seen in one
    k = len(fr.frames)
    grid = GridSeries(fr.frames, rng.uniform(1, 9, k), rng.uniform(0, 1, k), 0.0)
    assert np.any(fr.holder >= 0)
    return scene, fr, att, real, geom, grid


def bits(a):
    return np.asarray(a).tobytes()


@pytest.mark.parametrize("cuts", [[1], [7, 8, 30], [16, 32], list(range(1, 61))])
def test_blocks_joined_are_the_whole(run, cuts):
    scene, fr, att, real, geom, grid = run
    whole = measure(fr.frames, fr.t, att, fr.holder, fr.defenders, geom, real)
    edges = [0, *cuts, len(fr.frames)]
    parts = [measure(fr.frames[a:b], fr.t[a:b], att[a:b], fr.holder[a:b], fr.defenders[a:b],
                     geom, real[a:b]) for a, b in zip(edges, edges[1:], strict=False)]
    joined = join(parts)
    for c in PER_FRAME_COLUMNS:
        assert bits(joined.out[c]) == bits(whole.out[c]), c
    for name in ("near", "covered", "blocked", "half"):
        assert bits(getattr(joined, name)) == bits(getattr(whole, name)), name
    assert np.isfinite(whole.out["matched_distance"]).sum() == len(fr.frames) - 1
    assert np.isfinite(whole.out["in_house_receivers"]).any()  # lanes were measured
    # the CSV rows of the blocks, one after another, are the whole run's
    for part, (a, b) in zip(parts, zip(edges, edges[1:], strict=False), strict=True):
        part.out["coverage_cost"][:], part.out["house_protection"][:] = (grid.cost[a:b],
                                                                        grid.prot[a:b])
    rows = "".join(metrics_csv_rows(p.out) for p in parts)
    out, summary, per_att = summarise(whole, grid, 0.5, tuple(scene.attacker_ids))
    assert rows == metrics_csv_rows(out)
    j_out, j_summary, j_att = summarise(join(parts), grid, 0.5, tuple(scene.attacker_ids))
    assert bits(list(j_summary.values())) == bits(list(summary.values()))
    assert list(j_summary) == list(summary) and j_att == per_att
    dev = deviations(fr.defenders, real)
    dev_rows = "".join(deviation_csv_rows(fr.frames[a:b], fr.t[a:b],
                                          deviations(fr.defenders[a:b], real[a:b]))
                       for a, b in zip(edges, edges[1:], strict=False))
    assert dev_rows == deviation_csv_rows(fr.frames, fr.t, dev)


def csv_rows_cell_by_cell(frames: np.ndarray, t: np.ndarray, dev: np.ndarray) -> str:
    """The deviation CSV's rows written cell by cell (the former code): the reference."""
    lines = []
    for k in range(len(frames)):
        cells = ["" if not math.isfinite(v) else f"{v:.3f}" for v in dev[k].tolist()]
        lines.append(",".join([str(int(frames[k])), f"{t[k]:.4f}", *cells]) + "\n")
    return "".join(lines)


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.float64, hs.tuples(hs.integers(0, 12), hs.integers(1, 9)),
                  elements=hs.one_of(hs.just(math.nan), hs.floats(-1e3, 1e5))),
       hs.floats(0, 1e4))
def test_deviation_rows_are_those_written_cell_by_cell(dev, t0):
    frames = np.arange(len(dev)) + 7
    t = t0 + frames / 29.97
    assert deviation_csv_rows(frames, t, dev) == csv_rows_cell_by_cell(frames, t, dev)


def test_summary_by_hand(run):
    """Two frames worked out: the summary reduces the per-frame columns as documented."""
    scene, fr, att, real, geom, grid = run
    b = measure(fr.frames[:2], fr.t[:2], att[:2], fr.holder[:2], fr.defenders[:2], geom, None)
    g = GridSeries(fr.frames[:2], np.array([2.0, 4.0]), np.array([np.nan, 0.25]), 0.125)
    out, summary, per_att = summarise(b, g, math.nan, tuple(scene.attacker_ids))
    assert summary["coverage_cost_mean"] == 3.0 and summary["coverage_cost_final"] == 4.0
    assert summary["house_protection"] == 0.25 and summary["centroid_check_m"] == 0.125
    assert summary["frames"] == 2.0 and summary["duration_s"] == fr.t[1] - fr.t[0]
    near = b.near[np.isfinite(b.near)]
    assert summary["marking_distance"] == pytest.approx(near.mean())
    assert math.isnan(summary["matched_distance"]) and math.isnan(summary["facing_play_share"])
    assert per_att[scene.attacker_ids[0]]["frames_present"] == 2.0
