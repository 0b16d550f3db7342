"""The metrics' fast paths give exactly the numbers of the plain per-frame code they replace.

* :func:`rink_sim.analysis.assignment.assign` against the Hungarian solver frame by frame (the
  code it replaced, kept here as the reference), near-ties and exact ties included;
* :meth:`CoverageFrames.frame_quick` against :meth:`CoverageFrames.frame`: J and house
  protection bit for bit, the cells' moments within ``MOMENT_TOL`` or refused near a tie;
* :func:`evaluate` with the quick path equals :func:`evaluate` with the exact path everywhere;
* :func:`rink_sim.sim.trace.frame_rows` against the element-by-element formatting it replaced.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from controllers.command import Command
from rink_sim.analysis import frame_terms
from rink_sim.analysis.assignment import assign
from rink_sim.analysis.frame_terms import MOMENT_TOL, CoverageFrames
from rink_sim.analysis.metrics import evaluate
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.scene import load_scene
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.trace import _f, frame_rows, trace_from_frames


# ---------------------------------------------------------------- the replaced code (reference)
def _matched_reference(sim: np.ndarray, real: np.ndarray) -> float:
    r = real[np.all(np.isfinite(real), axis=1)]
    if len(r) == 0:
        return math.nan
    diff = sim[:, None, :] - r[None, :, :]
    cost = np.hypot(diff[..., 0], diff[..., 1])
    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].mean())


def _deviation_reference(sim: np.ndarray, real: np.ndarray) -> np.ndarray:
    out = np.full(real.shape[:2], np.nan)
    for k in range(len(sim)):
        seen = np.flatnonzero(np.all(np.isfinite(real[k]), axis=1))
        if len(seen) == 0:
            continue
        r = real[k, seen]
        c = np.hypot(r[:, None, 0] - sim[k][None, :, 0], r[:, None, 1] - sim[k][None, :, 1])
        i, j = linear_sum_assignment(c)
        out[k, seen[i]] = c[i, j]
    return out


@pytest.mark.parametrize("n, r_max, grid", [(4, 8, False), (5, 7, True), (1, 3, False),
                                             (3, 2, True)])
def test_assignment_equals_the_solver_frame_by_frame(n, r_max, grid):
    rng = np.random.default_rng(n * 10 + r_max)
    k = 400
    if grid:  # integer coordinates: many exact ties between pairings
        sim = rng.integers(0, 4, (k, n, 2)).astype(float)
        real = rng.integers(0, 4, (k, r_max, 2)).astype(float)
    else:
        sim = rng.uniform(0, 30, (k, n, 2))
        real = rng.uniform(0, 30, (k, r_max, 2))
    real[rng.random((k, r_max)) < 0.4] = np.nan
    real[0] = np.nan  # a frame with nobody seen
    got = assign(sim, real)
    want = np.array([_matched_reference(sim[i], real[i]) for i in range(k)])
    assert np.array_equal(got.matched_mean(), want, equal_nan=True)
    dev = assign(sim, real, real_rows=True).dist
    assert np.array_equal(dev, _deviation_reference(sim, real), equal_nan=True)


def test_assignment_by_hand():
    sim = np.array([[[0.0, 0.0], [10.0, 0.0]]])
    real = np.array([[[9.0, 0.0], [np.nan, np.nan], [0.0, 2.0]]])  # crossed pairing is worse
    got = assign(sim, real)
    assert got.sim_of.tolist() == [[1, -1, 0]]
    assert np.allclose(got.dist, [[1.0, np.nan, 2.0]], equal_nan=True)
    assert got.matched_mean()[0] == pytest.approx(1.5)


# ---------------------------------------------------------------- frame_quick vs frame
# ``cover``: tests/rink_sim/conftest.py
def test_frame_quick_matches_frame(cover):
    rng = np.random.default_rng(7)
    refused = 0
    for trial in range(40):
        n = 1 + trial % 6
        d = rng.uniform([1, 1], [29, 29], (n, 2))
        att = rng.uniform([1, 1], [29, 29], (5, 2))
        vel = rng.normal(0, 2, (5, 2))
        holder = None if trial % 3 == 0 else int(trial % 5)
        a = cover.frame(att, vel, holder, d)
        b = cover.frame_quick(att, vel, holder, d)
        assert a[0] == b[0]
        assert a[1] == b[1] or (math.isnan(a[1]) and math.isnan(b[1]))
        if b[2] is None:
            refused += 1
            continue
        assert np.array_equal(a[2] > 0, b[2] > 0)
        has = a[2] > 0
        for m_a, m_b in ((a[3], b[3]), (a[4], b[4])):
            assert np.all(np.abs(m_a[has] / a[2][has] - m_b[has] / b[2][has]) <= MOMENT_TOL / 100)
    assert refused < 5  # random positions are almost never near a tie


def test_frame_quick_refuses_a_bisector_through_cell_centres(cover):
    # two defenders mirrored about y = 15.05, the centre line of grid row 150: a tie in every
    # column, which only the cell-by-cell rule settles
    d = np.array([[10.0, 13.05], [10.0, 17.05]])
    att = np.array([[12.0, 14.0]])
    b = cover.frame_quick(att, np.zeros((1, 2)), None, d)
    assert b[2] is None
    a = cover.frame(att, np.zeros((1, 2)), None, d)
    assert a[0] == b[0]


def test_evaluate_quick_equals_evaluate_exact(monkeypatch):
    monkeypatch.setattr(frame_terms, "USE_KERNEL", False)  # numpy's two passes, not the kernel
    scene = load_scene("finland")
    frames = list(Simulation(scene, duration=3.0))
    tr = trace_from_frames(frames)
    quick = evaluate(tr, scene)

    def never(self, *args):
        cost, prot, _, mx, my = CoverageFrames.frame(self, *args)
        return cost, prot, None, mx, my

    monkeypatch.setattr(frame_terms.CoverageFrames, "frame_quick", never)
    exact = evaluate(tr, scene)
    assert quick.summary.keys() == exact.summary.keys()
    for key, v in quick.summary.items():
        assert v == exact.summary[key] or (math.isnan(v) and math.isnan(exact.summary[key])), key
    for col, v in quick.per_frame.items():
        assert np.array_equal(v, exact.per_frame[col], equal_nan=True), col


# ---------------------------------------------------------------- trace rows
def _rows_reference(fr: TraceFrame) -> list[list[str]]:
    rows = []
    frame, t = str(fr.frame), _f(fr.t)
    for j, pid in enumerate(fr.attacker_ids):
        pos, vel = fr.att_pos[j], fr.att_vel[j]
        if not np.all(np.isfinite(pos)):
            continue
        rows.append([frame, t, "attack", pid, _f(pos[0]), _f(pos[1]), _f(vel[0]), _f(vel[1]),
                     "1" if pid == fr.puck_holder else "0", "", "", "", "", "", "", "", ""])
    c = fr.command
    for i, pid in enumerate(fr.defender_ids):
        target = fr.passcut_target[i]
        rows.append([frame, t, "defense", pid, _f(fr.def_pos[i, 0]), _f(fr.def_pos[i, 1]),
                     _f(fr.def_vel[i, 0]), _f(fr.def_vel[i, 1]), "0", _f(c.u[i, 0]),
                     _f(c.u[i, 1]), _f(c.u_nom[i, 0]), _f(c.u_nom[i, 1]), _f(c.cent[i, 0]),
                     _f(c.cent[i, 1]), target if target is not None else "",
                     _f(c.h[i]) if target is not None else ""])
    return rows


def test_frame_rows_equal_the_element_by_element_formatting():
    rng = np.random.default_rng(3)
    n, m = 3, 4
    att = rng.normal(10, 5, (m, 2))
    att[1] = np.nan
    att[2, 0] = -0.0
    vel = rng.normal(0, 1, (m, 2))
    vel[1] = np.nan
    vel[3, 1] = 0.1 + 0.2  # a float whose shortest repr has many digits
    cmd = Command(u=rng.normal(0, 1, (n, 2)), u_nom=np.array([[-0.0, 1e-300], [2.5, 3.0],
                                                                [np.inf, 1.0]]),
                  cent=rng.normal(0, 1, (n, 2)), mass=np.ones(n), target=np.array([0, -1, 3]),
                  h=np.array([0.25, np.nan, -1e-17]), clamp_overrode=np.zeros(n, bool),
                  qp_failed=np.zeros(n, bool))
    fr = TraceFrame(frame=7, t=7 / 30, defender_ids=("D1", "D2", "D3"),
                    def_pos=rng.normal(5, 1, (n, 2)).astype(np.float32).astype(float),
                    def_vel=np.array([[0.0, -0.0], [1.0, 2.0], [3.0, 4.0]]),
                    attacker_ids=("A", "B", "C", "D"), att_pos=att, att_vel=vel,
                    puck_holder="C", command=cmd, passcut_target=("A", None, "D"))
    assert list(frame_rows(fr)) == _rows_reference(fr)


# ---------------------------------------------------------------- pymunk body access
@pytest.mark.parametrize("c_functions", [True, False])
def test_body_helpers_read_and_write_what_the_properties_do(monkeypatch, c_functions):
    import pymunk

    from rink_sim.sim import bodies

    if not c_functions:
        monkeypatch.setattr(bodies, "_cp", None)
    body = pymunk.Body(85.0, 1.0)
    body.position = (1.0 / 3.0, -2.5e-7)
    body.velocity = (0.1 + 0.2, -3.0)
    space = pymunk.Space()
    space.add(body, pymunk.Circle(body, 0.4))
    state = bodies.SpaceState(space)
    o = state.offsets([body])[0]
    got = state.read()[o:o + 4]
    assert got[:2] == [body.position.x, body.position.y] == [1.0 / 3.0, -2.5e-7]
    assert got[2:] == [0.1 + 0.2, -3.0]
    set_vel, set_force = bodies.writers()
    h = bodies.handle(body)
    set_vel(h, (1e-300, 2.0 / 7.0))
    set_force(h, (-4.0, 1.0 / 9.0))
    assert tuple(body.velocity) == (1e-300, 2.0 / 7.0)
    assert tuple(body.force) == (-4.0, 1.0 / 9.0)
