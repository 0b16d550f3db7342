"""The simulation loop's fast paths give exactly the numbers of the plain code they replace.

* :class:`rink_sim.sim.bodies.SpaceState` (one Chipmunk call for every body) reads what the
  bodies' properties return, in all three of its ways (direct, ``pymunk.batch``, per body);
* whole runs with contacts, step caps and squeeze projections, disc and skater, are bit-identical
  whichever way the world reads and writes its bodies;
* :meth:`Rink.clamp_inside`'s quick "surely unchanged" test never differs from the projection;
* :func:`rink_sim.sim.trace.frame_text` is byte for byte what ``csv.writer`` writes for
  :func:`frame_rows`, and :func:`_fs` is :func:`_f` of each value;
* :class:`FacingCounter` counts what the array code it replaced counted.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import replace

import numpy as np
import pymunk
import pytest

from controllers.command import Command
from rink_sim.analysis.facing import FacingCounter, facing_flags
from rink_sim.sim import bodies
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.heading import velocity_heading
from rink_sim.sim.rink import Rink, RinkPreset
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.skater import SkaterModel
from rink_sim.sim.trace import TraceWriter, _f, _fs, frame_rows, frame_text
from rink_sim.sim.world import WorldParams
from rink_sim.stress.scenes import generate

WAYS = ("direct", "batch", "per_body")


def _use(monkeypatch: pytest.MonkeyPatch, way: str) -> None:
    """Make every SpaceState built from now on read its bodies ``way``."""
    if way == "batch":
        monkeypatch.setattr(bodies.SpaceState, "_direct_reader", lambda self: None)
    elif way == "per_body":
        monkeypatch.setattr(bodies, "_batch", None)


# ---------------------------------------------------------------- SpaceState
@pytest.mark.parametrize("way", WAYS)
def test_space_state_reads_what_the_properties_return(monkeypatch, way):
    _use(monkeypatch, way)
    space = pymunk.Space()
    space.static_body  # noqa: B018 - created on first use, as the world's boards do
    rng = np.random.default_rng(5)
    made = []
    for k in range(7):
        b = (pymunk.Body(85.0, 3.0) if k % 3 else pymunk.Body(body_type=pymunk.Body.KINEMATIC))
        b.position = tuple(rng.normal(0, 10, 2))
        b.velocity = (0.1 + 0.2, -1e-300) if k == 2 else tuple(rng.normal(0, 3, 2))
        space.add(b, pymunk.Circle(b, 0.4))
        made.append(b)
    state = bodies.SpaceState(space)
    assert state.batched == (way != "per_body")

    def check(live):
        st = state.read()
        for b, o in zip(live, state.offsets(live), strict=True):
            assert st[o:o + 4] == [b.position.x, b.position.y, b.velocity.x, b.velocity.y]

    check(made)
    space.remove(made[1], *made[1].shapes)  # Chipmunk moves the last body into its slot
    extra = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    extra.position = (1.0 / 3.0, 2.0 / 7.0)
    space.add(extra, pymunk.Circle(extra, 0.4))
    state.refresh()
    check([b for b in made if b is not made[1]] + [extra])
    space.step(1 / 240)  # the values change, the order does not
    check([b for b in made if b is not made[1]] + [extra])


def test_the_handle_writers_write_what_the_properties_do(monkeypatch):
    for cp in (bodies._cp, None):
        monkeypatch.setattr(bodies, "_cp", cp)
        body = pymunk.Body(85.0, 1.0)
        set_vel, set_force = bodies.writers()
        set_vel(bodies.handle(body), (1e-300, 2.0 / 7.0))
        set_force(bodies.handle(body), (-4.0, 1.0 / 9.0))
        assert tuple(body.velocity) == (1e-300, 2.0 / 7.0)
        assert tuple(body.force) == (-4.0, 1.0 / 9.0)


# ---------------------------------------------------------------- whole runs
def _run(seed: int, skater: bool) -> tuple[str, tuple[float, int, int]]:
    case = generate(seed, 6, duration=1.5)
    wp = WorldParams(skater=SkaterModel.SKATER if skater else SkaterModel.DISC)
    sim = Simulation(case.scene, case.params, wp)
    text = "".join(frame_text(fr) or "" for fr in sim)
    w = sim.world
    return text, (w.max_force_applied, w.n_step_caps, w.n_projections)


@pytest.mark.parametrize("seed, skater", [(1, False), (9, False), (1, True)])
def test_runs_are_bit_identical_whichever_way_the_bodies_are_read_and_written(
        monkeypatch, seed, skater):
    """Seed 1 is a corner pile-up (squeeze projections and moves capped to max_step), seed 9
    attackers skating through the defenders; the plain per-body property reads and writes are
    the reference."""
    with monkeypatch.context() as mp:
        _use(mp, "per_body")
        mp.setattr(bodies, "_cp", None)
        reference = _run(seed, skater)
    if not skater:
        assert seed != 1 or min(reference[1][1:]) > 0  # both limits do act
    for way in WAYS[:2]:
        with monkeypatch.context() as mp:
            _use(mp, way)
            assert _run(seed, skater) == reference


# ---------------------------------------------------------------- Rink.clamp_inside
def _projection(rink: Rink, pts: np.ndarray, margin: float) -> np.ndarray:
    """clamp_inside without its quick test."""
    orig = Rink._surely_unchanged
    try:
        Rink._surely_unchanged = lambda self, rows, margin: False  # type: ignore[method-assign]
        return rink.clamp_inside(pts, margin)
    finally:
        Rink._surely_unchanged = orig  # type: ignore[method-assign]


@pytest.mark.parametrize("rink, margin", [
    (Rink.from_preset("nhl"), 0.4), (Rink.from_preset("paper"), 0.35),
    (Rink.from_preset("iihf"), 8.5 * math.cos(math.pi / 64) - 1e-7),  # rho almost 0
    (Rink(RinkPreset.PAPER, 61.0, 30.0, 0.0, 4.0, 22.86, (6.0, 15.0), 30.0), 0.4),  # no corners
])
def test_clamp_inside_quick_test_never_differs_from_the_projection(rink, margin):
    rng = np.random.default_rng(11)
    lo, hi_x, hi_y, rho = rink._clamp_region(margin)
    edges_x = [lo, hi_x, lo - rho, hi_x + rho]
    edges_y = [lo, hi_y, lo - rho, hi_y + rho]
    pts = [rng.uniform(-2, rink.length + 2, 2000), rng.uniform(-2, rink.width + 2, 2000)]
    near = [np.array(edges_x)[rng.integers(0, 4, 2000)] + rng.normal(0, 1e-9, 2000)
            * rng.integers(0, 2, 2000), rng.uniform(0, rink.width, 2000)]
    pts = np.column_stack([np.concatenate([pts[0], near[0], rng.uniform(0, rink.length, 2000)]),
                           np.concatenate([pts[1], near[1], np.array(edges_y)[
                               rng.integers(0, 4, 2000)] * (1 + rng.normal(0, 1e-15, 2000))])])
    pts[::97, 0] = np.nan
    pts[::89] = np.nan
    for chunk in np.array_split(pts, 1500):  # small batches, as the world asks for them
        got = rink.clamp_inside(chunk, margin)
        want = _projection(rink, chunk, margin)
        assert np.array_equal(got, want, equal_nan=True)
    quick = [rink._surely_unchanged([row], margin) for row in pts.tolist()]
    assert 1000 < sum(quick) < len(quick) - 1000  # the quick test answers, not always


# ---------------------------------------------------------------- trace text
TRICKY = [0.0, -0.0, 1e-300, -1e-300, 0.1 + 0.2, -0.01, -0.0001, 1e16, -1e-05, 2.5,
          math.nan, math.inf, -math.inf, 5e-324, -1.7976931348623157e308, 1 / 3]


def test_fs_is_f_of_each_value():
    assert _fs(TRICKY) == [_f(v) for v in TRICKY]
    assert _fs([-0.0]) == ["0.0"] and _fs([]) == [] and _fs([3, np.float64(0.5)]) == ["3.0", "0.5"]


def _frame(ids: tuple[str, ...] = ("A", "B", "C", "D"), puck: bool = True) -> TraceFrame:
    rng = np.random.default_rng(3)
    n, m = 3, len(ids)
    att = rng.normal(10, 5, (m, 2))
    att[1] = np.nan
    att[2, 0] = -0.0
    vel = rng.normal(0, 1, (m, 2))
    vel[1] = np.nan
    vel[3, 1] = 0.1 + 0.2
    cmd = Command(u=rng.normal(0, 1, (n, 2)), u_nom=np.array([[-0.0, 1e-300], [2.5, 3.0],
                                                                [np.inf, 1.0]]),
                  cent=rng.normal(0, 1, (n, 2)), mass=np.ones(n), target=np.array([0, -1, 3]),
                  h=np.array([0.25, np.nan, -1e-17]), clamp_overrode=np.zeros(n, bool),
                  qp_failed=np.zeros(n, bool))
    return TraceFrame(frame=7, t=7 / 30, defender_ids=("D1", "D2", "D3"),
                      def_pos=rng.normal(5, 1, (n, 2)), def_vel=np.array(TRICKY[:6]).reshape(3, 2),
                      attacker_ids=ids, att_pos=att, att_vel=vel, puck_holder=ids[2],
                      command=cmd, passcut_target=(ids[0], None, ids[3]),
                      puck=np.array([-0.0, 3.5]) if puck else None,
                      puck_vel=np.array([np.nan, 1e-7]) if puck else None)


def _csv_text(frames: list[TraceFrame]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for fr in frames:
        w.writerows(frame_rows(fr))
    return buf.getvalue()


def test_frame_text_is_what_csv_writes(tmp_path):
    frames = [_frame(), _frame(puck=False)]
    frames += list(Simulation(generate(3, 4, duration=0.5).scene))
    assert "".join(frame_text(fr) or "" for fr in frames) == _csv_text(frames)
    odd = _frame(ids=("A,1", 'B"2', "C\n3", "D 4"))  # ids csv quotes: left to csv
    assert frame_text(odd) is None and frame_text(_frame(ids=("A", "B", "C", "D\r"))) is None
    assert frame_text(_frame(ids=("A", "B", "C", 4))) is None  # type: ignore[arg-type]
    path = tmp_path / "t.csv"
    with TraceWriter(path) as tw:
        for fr in [frames[0], odd, frames[1]]:
            tw.write(fr)
    header = ",".join(csv_columns()) + "\n"
    assert path.read_text(encoding="utf-8") == header + _csv_text([frames[0], odd, frames[1]])


def csv_columns() -> tuple[str, ...]:
    from rink_sim.sim.trace import COLUMNS

    return COLUMNS


# ---------------------------------------------------------------- facing
def one_frame_flags(fr: TraceFrame) -> np.ndarray:
    """The facing flags of one frame's defenders as the rule reads (docs/metrics.md), one frame
    at a time (the reference): 1.0 facing the play, 0.0 not, NaN not counted."""
    pos = np.asarray(fr.def_pos, float).reshape(-1, 2)
    heading = (np.asarray(fr.def_heading, float) if fr.def_heading is not None
               else velocity_heading(fr.def_vel))
    if fr.puck is not None and np.isfinite(fr.puck).all():
        targets = np.broadcast_to(np.asarray(fr.puck, float), pos.shape)
    else:  # the attackers are looked at only without a puck
        att = np.asarray(fr.att_pos, float).reshape(-1, 2)
        seen = np.isfinite(att).all(axis=1)
        holder = fr.puck_holder
        if holder is not None and holder in fr.attacker_ids \
                and seen[fr.attacker_ids.index(holder)]:
            targets = np.broadcast_to(att[fr.attacker_ids.index(holder)], pos.shape)
        elif seen.any():
            a = att[seen]
            d = np.hypot(*(pos[:, None, :] - a[None, :, :]).transpose(2, 0, 1))
            targets = a[np.argmin(d, axis=1)]
        else:
            return np.full(len(pos), np.nan)
    to = targets - pos
    ok = np.isfinite(heading) & (np.hypot(to[:, 0], to[:, 1]) > 1e-9)
    cos = np.cos(heading) * to[:, 0] + np.sin(heading) * to[:, 1]
    out = np.full(len(pos), np.nan)
    out[ok] = (cos[ok] >= 0.0).astype(float)
    return out


def _facing_by_frame(frames: list[TraceFrame]) -> tuple[int, int]:
    facing = counted = 0
    for fr in frames:
        f = one_frame_flags(fr)
        assert np.array_equal(facing_flags(fr), f, equal_nan=True), fr.frame
        ok = np.isfinite(f)
        counted += int(np.count_nonzero(ok))
        facing += int(np.count_nonzero(f[ok] == 1.0))
    return facing, counted


def _varied_frames(seed: int) -> list[TraceFrame]:
    """Frames of every case facing_flags tells apart: the puck seen, unseen (NaN) or absent;
    the holder seen, absent or unknown; the nearest attacker (equally near ones included);
    no attacker at all; defenders on their target; slow, NaN and body headings."""
    rng = np.random.default_rng(seed)
    base = _frame()
    out = []
    for k in range(60):
        att = rng.normal(10, 5, (4, 2))
        att[rng.random(4) < 0.3] = np.nan
        if k % 10 == 0:
            att[:] = np.nan
        pos = rng.normal(10, 5, (3, 2))
        if k % 7 == 0:  # on the puck, or equally near two attackers
            pos[0] = (-0.0, 3.5)
            att[0], att[1] = pos[1] + (1.0, 0.0), pos[1] - (1.0, 0.0)
        vel = rng.normal(0, 1, (3, 2))
        vel[rng.random(3) < 0.2] = np.nan
        vel[rng.random(3) < 0.2] *= 0.1  # slower than MIN_SPEED
        puck = [np.array([-0.0, 3.5]), np.array([np.nan, 1.0]), None][k % 3]
        holder = [None, "A", "B", "C", "nobody"][k % 5]
        heading = rng.uniform(-4, 4, 3) if k >= 40 else None
        out.append(replace(base, frame=k, def_pos=pos, def_vel=vel, att_pos=att, puck=puck,
                           puck_holder=holder, def_heading=heading))
    # the edges: facing exactly across the line to the puck (cos 0: counts as facing), and a
    # defender 1e-6 m from the puck (counted: only within 1e-9 m is there no direction)
    puck = np.array([10.0, 3.5])
    edge = np.array([[10.0, 1.5], [10.0 + 1e-6, 3.5], [10.0 + 1e-10, 3.5]])
    out.append(replace(base, frame=60, def_pos=edge, puck=puck, puck_holder=None,
                       def_heading=np.array([0.0, np.pi, 0.0])))
    return out


@pytest.mark.parametrize("chunk", [1, 7, 512])
def test_facing_counter_counts_what_the_array_code_counted(monkeypatch, chunk):
    from rink_sim.analysis import facing as facing_mod

    monkeypatch.setattr(facing_mod, "CHUNK", chunk)
    frames = list(Simulation(generate(4, 5, duration=1.0).scene))
    frames += [_frame(), _frame(puck=False)]
    for group in (frames, _varied_frames(1), _varied_frames(2)):
        c = FacingCounter()
        for fr in group:
            c.add(fr)
        facing, counted = _facing_by_frame(group)
        assert (c.facing, c.counted) == (facing, counted) and counted > 0
    c = FacingCounter()
    assert (c.facing, c.counted, c.as_dict()["share"]) == (0, 0, None)


def test_frames_with_no_attacker_and_no_puck_are_not_counted():
    # no play point at all: nothing counted, with or without a puck holder named
    base = replace(_frame(puck=False), attacker_ids=(), att_pos=np.zeros((0, 2)),
                   att_vel=np.zeros((0, 2)), puck_holder=None, passcut_target=(None,) * 3)
    c = FacingCounter()
    for k in range(3):
        c.add(replace(base, frame=k))
    assert (c.facing, c.counted) == (0, 0)
    assert np.isnan(facing_flags(base)).all() and np.isnan(one_frame_flags(base)).all()
