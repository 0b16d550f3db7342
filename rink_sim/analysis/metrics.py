"""Evaluation metrics of a run, computed from its trace and its scene (issue 5; paper §7.4).

The paper judged its formations by a coach's eye and asked for a systematic metric. Every metric
here is computed per control frame from the trace's positions and summarised over the run
(definitions and their rationale: docs/metrics.md). Distances are in metres on the rink, the same
on every rink (they are not scaled by the density mapping).

* **Coverage cost J** (eq. 3): ``J = sum_i integral_{C_i} |q - x_i|^2 phi(q) dq`` over the Voronoi
  cells C_i of the simulated defenders (eq. 2), on the controller's own grid
  (:class:`controllers.density.DensityGrid`, midpoint rule, cell area h^2, lowest index wins a
  tie). phi is recomputed from the trace's attacker positions and puck holder with the run's
  Params (from the sidecar) and the scene's smoothed velocities :meth:`Scene.attacker_velocities`
  (absent -> 0), exactly what the simulation handed the controller; as a self-check the cells'
  weighted centroids are compared with the trace's ``cent_x, cent_y`` (``centroid_check_m``).
* **House protection**: the share of the house's phi-mass (house area Y, eqs. 24-26) lying within
  :data:`HOUSE_RADIUS` = 2 m of a defender.
* **Pass-lane blocking**: in frames with a puck holder and at least one in-house receiver (an
  attacker in Y other than the holder), a receiver's lane -- the segment from holder to receiver,
  endpoints included -- is blocked when a defender is within :data:`LANE_RADIUS` = 1 m of it.
* **Goal-side positioning**: an attacker is covered goal-side when a defender lies within
  :data:`GOAL_SIDE_RADIUS` = 1.5 m of the segment from the attacker to the density goal point
  ``P_goal`` and strictly closer to ``P_goal`` than the attacker.
* **Marking distance**: each attacker's distance to its nearest defender; also over the attackers
  in the defensive half only (``x <=`` the density half line), where the defence is at work.
* **Defenders in the house**: how many defenders stand in Y (the zone-ness measure of a p-sweep).
* **Matched distance** (scenes with real defenders): per frame, the optimal assignment
  (:func:`scipy.optimize.linear_sum_assignment`, Euclidean cost) between the simulated defenders
  and the real skaters present; the mean of the matched pairs' distances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.density import DensityGrid
from controllers.params import Params
from rink_sim.analysis.frame_measures import PER_FRAME_COLUMNS, measure, summarise
from rink_sim.analysis.frame_terms import CoverageFrames, kernel
from rink_sim.analysis.grid_pass import coverage_inputs, grid_series
from rink_sim.analysis.measures import (
    GOAL_SIDE_RADIUS,
    HOUSE_RADIUS,
    LANE_RADIUS,
    coverage_terms,
    goal_side,
    lanes_blocked,
    matched_distance,
    nearest_distance,
    segment_distance,
)
from rink_sim.errors import DataError, SceneError
from rink_sim.sim.scene import Scene, load_scene
from rink_sim.sim.trace import Trace, read_trace


# ---------------------------------------------------------------- the trace as frame arrays
@dataclass(frozen=True, eq=False)
class _Frames:
    frames: np.ndarray  # (K,) scene frame indices
    t: np.ndarray  # (K,)
    att: np.ndarray  # (K, m, 2), NaN where absent; columns in scene.attacker_ids order
    holder: np.ndarray  # (K,) attacker column or -1
    defenders: np.ndarray  # (K, n, 2)
    cent: np.ndarray  # (K, n, 2) the controller's centroids as written in the trace
    puck: np.ndarray  # (K, 2) the puck the controller was given (``puck`` rows), NaN elsewhere


def _frames(tr: Trace, scene: Scene) -> _Frames:
    where = f"trace {str(tr.path)!r}"
    frame, team, pid = tr["frame"], tr["team"], tr["player_id"]
    if len(tr) == 0:
        raise DataError(f"{where} has no rows; nothing to evaluate")
    bad = sorted(set(team.tolist()) - {"attack", "defense", "puck"})
    if bad:
        raise DataError(f"{where}: column 'team' has {bad[0]!r}; allowed 'attack', 'defense' or "
                        f"'puck'")
    frames = np.unique(frame)
    if frames[0] < 0 or frames[-1] >= scene.n_frames:
        raise DataError(f"{where}: frames {frames[0]}..{frames[-1]} do not fit scene "
                        f"{scene.name!r} with {scene.n_frames} frames; pass the run's scene")
    k = np.searchsorted(frames, frame)
    xy = np.column_stack([tr["x"], tr["y"]])
    col = {a: j for j, a in enumerate(scene.attacker_ids)}
    is_att = team == "attack"
    unknown = sorted(set(pid[is_att].tolist()) - set(col))
    if unknown:
        raise DataError(f"{where}: attacker {unknown[0]!r} is not in scene {scene.name!r} "
                        f"(attackers {list(scene.attacker_ids)}); pass the run's scene")
    att = np.full((len(frames), len(col), 2), np.nan)
    jj = np.array([col[a] for a in pid[is_att]], np.intp)
    att[k[is_att], jj] = xy[is_att]
    holder = np.full(len(frames), -1, np.intp)
    hp = is_att & (tr["has_puck"] == 1)
    if len(np.unique(k[hp])) != np.count_nonzero(hp):
        raise DataError(f"{where}: more than one attacker has has_puck = 1 in a frame")
    holder[k[hp]] = np.array([col[a] for a in pid[hp]], np.intp)
    is_def = team == "defense"
    ids = list(dict.fromkeys(pid[is_def].tolist()))
    dcol = {d: i for i, d in enumerate(ids)}
    counts = np.bincount(k[is_def], minlength=len(frames))
    if not ids or np.any(counts != len(ids)):
        f = int(frames[np.argmax(counts != len(ids))]) if ids else int(frames[0])
        raise DataError(f"{where}: frame {f} does not have one row for each of the defenders "
                        f"{ids}; a trace needs every defender in every frame")
    di = np.array([dcol[d] for d in pid[is_def]], np.intp)
    defenders = np.full((len(frames), len(ids), 2), np.nan)
    defenders[k[is_def], di] = xy[is_def]
    cent = np.full_like(defenders, np.nan)
    cent[k[is_def], di] = np.column_stack([tr["cent_x"], tr["cent_y"]])[is_def]
    t = np.zeros(len(frames))
    t[k] = tr["t"]
    puck = np.full((len(frames), 2), np.nan)
    is_puck = team == "puck"
    puck[k[is_puck]] = xy[is_puck]
    return _Frames(frames, t, att, holder, defenders, cent, puck)


# ---------------------------------------------------------------- evaluation
@dataclass(frozen=True, eq=False)
class Metrics:
    """A run's metrics: the summary, the per-frame series and the per-attacker figures.

    Attributes:
        trace_path: the trace evaluated. scene_name, p: the run's scene and house gain p.
        defence: the name of the defence that ran.
        summary: name -> value (NaN where undefined, e.g. no real defenders); see docs/metrics.md.
        per_frame: :data:`PER_FRAME_COLUMNS` -> (K,) arrays (NaN where undefined in a frame).
        per_attacker: attacker id -> {"marking_distance", "goal_side", "lane_blocked",
            "frames_present"}.
    """

    trace_path: Path
    scene_name: str
    p: float
    summary: dict[str, float]
    per_frame: dict[str, np.ndarray]
    per_attacker: dict[str, dict[str, float]]
    defence: str = "paper"
    """The defence that ran (from the trace's sidecar; traces from before defences: paper)."""


def _scene_for(tr: Trace) -> Scene:
    """The run's scene, from the sidecar: its file; the built-in of that name only when the file
    was a built-in scene (a reinstall moves those), never for a user's scene that happens to share
    a built-in's name."""
    meta = (tr.meta or {}).get("scene") or {}
    source, name = meta.get("source_path"), meta.get("name")
    builtin = bool(name) and (not source or (Path(source).parent.name == "scenes"
                                             and Path(source).stem == name))
    tried = [v for v in (source, name if builtin else None) if v]
    for ref in tried:
        try:
            return load_scene(ref)
        except SceneError:
            continue
    raise DataError(f"trace {str(tr.path)!r}: cannot load its scene from the sidecar "
                    f"(tried {tried or 'nothing: no sidecar'}); pass the scene (--scene NAME|PATH)")


def _params_for(tr: Trace) -> Params:
    raw = (tr.meta or {}).get("params")
    if raw is None:
        return Params()
    try:
        return Params.from_dict(raw)
    except (TypeError, ValueError, OverflowError) as e:
        raise DataError(f"trace sidecar of {str(tr.path)!r}: 'params' is invalid: {e}") from e


def evaluate_trace(trace_path: str | Path, scene: Scene | None = None,
                   params: Params | None = None, trace: Trace | None = None) -> Metrics:
    """Compute every metric of the trace at ``trace_path``.

    ``scene`` defaults to the one the sidecar names (source path, then built-in name) and
    ``params`` to the sidecar's (the paper's defaults without a sidecar); ``trace``: that file
    already read (:func:`read_trace`), so it is not read again. Raises DataError when the trace
    does not fit the scene.
    """
    return evaluate(trace if trace is not None else read_trace(trace_path), scene, params)


def evaluate(tr: Trace, scene: Scene | None = None, params: Params | None = None) -> Metrics:
    """Compute every metric of a :class:`Trace` read from a file or built in memory
    (:func:`rink_sim.sim.trace.trace_from_frames`); see :func:`evaluate_trace`."""
    trace_path = tr.path
    scn = scene if scene is not None else _scene_for(tr)
    prm = params if params is not None else _params_for(tr)
    fr = _frames(tr, scn)
    rink = scn.rink
    geom = rink.density_geometry(prm)
    real = scn.defenders_real
    n_k = len(fr.frames)
    # the grid-free measures of every frame at once (elementwise: the same numbers)
    block = measure(fr.frames, fr.t, fr.att, fr.holder, fr.defenders, geom,
                    real[fr.frames] if real is not None else None)
    vel = np.nan_to_num(scn.attacker_velocities(), nan=0.0)
    cover = CoverageFrames(DensityGrid(rink.outline, prm, geom), geom)
    inputs = [coverage_inputs(fr.att[k], int(fr.holder[k]), fr.defenders[k], fr.puck[k],
                              vel[fr.frames[k]], prm.puck_in_flight) for k in range(n_k)]
    grid = grid_series(cover, fr.frames, fr.cent, inputs, kernel(n_k))
    out, summary, per_attacker = summarise(block, grid, _facing_share(tr.meta),
                                           tuple(scn.attacker_ids))
    defence = str(((tr.meta or {}).get("defence") or {}).get("name", "paper"))
    return Metrics(Path(trace_path), scn.name, prm.p, summary, out, per_attacker, defence)


def _facing_share(meta: dict[str, Any] | None) -> float:
    """The run's "facing the play" share (:mod:`rink_sim.analysis.facing`), counted from the
    frames while the run wrote the trace (the trace's columns carry no heading); NaN when the
    sidecar does not have it."""
    share = ((meta or {}).get("facing_play") or {}).get("share")
    return float(share) if isinstance(share, int | float) and not isinstance(share, bool) \
        else math.nan


__all__ = [
    "GOAL_SIDE_RADIUS", "HOUSE_RADIUS", "LANE_RADIUS", "PER_FRAME_COLUMNS", "Metrics",
    "coverage_terms", "evaluate_trace", "goal_side", "lanes_blocked", "matched_distance",
    "nearest_distance", "segment_distance",
]
