"""The grid-free metrics of a block of frames, and the summary of a run's blocks.

:func:`rink_sim.analysis.metrics.evaluate` measures all of a trace's frames as one block; the
metrics process (:mod:`rink_sim.runs.metricworker`) measures each batch of frames as the
simulation hands it over and joins the blocks (:func:`join`) at the end. Every per-frame number
depends on its own frame only (elementwise array operations and per-frame loops), so the
blocks joined are the very numbers of one block; :func:`summarise` then reduces the whole run.
Definitions: :mod:`rink_sim.analysis.metrics` and docs/metrics.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from controllers.geometry import DensityGeometry
from rink_sim.analysis.assignment import assign
from rink_sim.analysis.frame_terms import goal_side_all, nearest_all
from rink_sim.analysis.grid_pass import GridSeries
from rink_sim.analysis.measures import GOAL_SIDE_RADIUS, lanes_blocked

PER_FRAME_COLUMNS: tuple[str, ...] = (
    "frame", "t", "coverage_cost", "house_protection", "in_house_receivers", "lanes_blocked",
    "goal_side_share", "marking_distance", "defenders_in_house", "matched_distance",
)  # fmt: skip
"""Columns of ``<stem>.metrics.csv``; empty cell = not defined in that frame."""


@dataclass(frozen=True, eq=False)
class Block:
    """The grid-free measures of K frames: ``out`` the per-frame columns
    (:data:`PER_FRAME_COLUMNS`, the grid terms' NaN until :func:`summarise`), and per frame and
    attacker (K, m): the nearest defender's distance, goal-side cover, lane blocked (NaN where
    undefined) and whether the attacker counts for the defensive half's marking distance."""

    out: dict[str, np.ndarray]
    near: np.ndarray
    covered: np.ndarray
    blocked: np.ndarray
    half: np.ndarray


def measure(frames: np.ndarray, t: np.ndarray, att: np.ndarray, holder: np.ndarray,
            defenders: np.ndarray, geom: DensityGeometry, real: np.ndarray | None) -> Block:
    """The measures of frames ``frames`` (K,) at times ``t``: attackers ``att`` (K, m, 2) NaN
    where absent, ``holder`` (K,) the puck holder's column or -1, the simulated defenders
    (K, n, 2) and the scene's real defenders of those frames ``real`` (K, r, 2) or None."""
    n_k, m = att.shape[:2]
    out = {c: np.full(n_k, np.nan) for c in PER_FRAME_COLUMNS}
    out["frame"], out["t"] = frames.astype(float), t
    goal = np.asarray(geom.goal)
    present_all = np.all(np.isfinite(att), axis=2)  # (K, m)
    near_all = nearest_all(defenders, att)
    covered_all = goal_side_all(defenders, att, goal, GOAL_SIDE_RADIUS)
    n_def = defenders.shape[1]
    def_house = geom.in_house(defenders.reshape(-1, 2)).reshape(n_k, n_def)
    out["defenders_in_house"][:] = np.count_nonzero(def_house, axis=1)
    att_house = np.zeros((n_k, m), bool)
    att_house[present_all] = geom.in_house(att[present_all])
    near = np.full((n_k, m), np.nan)
    covered = np.full((n_k, m), np.nan)
    near[present_all] = near_all[present_all]
    covered[present_all] = covered_all[present_all]
    blocked = np.full((n_k, m), np.nan)
    for k in range(n_k):
        d = defenders[k]
        present = np.flatnonzero(present_all[k])
        h = int(holder[k])
        if len(present):
            out["marking_distance"][k] = near[k, present].mean()
            out["goal_side_share"][k] = covered[k, present].mean()
        receivers = present[(present != h) & att_house[k, present]] if h >= 0 else present[:0]
        if len(receivers):
            lanes = lanes_blocked(d, att[k, h], att[k, receivers])
            blocked[k, receivers] = lanes
            out["in_house_receivers"][k] = len(receivers)
            out["lanes_blocked"][k] = np.count_nonzero(lanes)
    if real is not None:  # every frame at once (rink_sim.analysis.assignment)
        out["matched_distance"][:] = assign(defenders, real).matched_mean()
    half = np.isfinite(near) & (att[..., 0] <= geom.half_x)
    return Block(out, near, covered, blocked, half)


def join(blocks: list[Block]) -> Block:
    """The blocks of consecutive frames as one."""
    if len(blocks) == 1:
        return blocks[0]
    out = {c: np.concatenate([b.out[c] for b in blocks]) for c in PER_FRAME_COLUMNS}
    rest = {f.name: np.concatenate([getattr(b, f.name) for b in blocks])
            for f in fields(Block) if f.name != "out"}
    return Block(out, **rest)


def summarise(b: Block, grid: GridSeries, facing: float, attacker_ids: tuple[str, ...]
              ) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, dict[str, float]]]:
    """The run's per-frame columns (``b``'s with the grid terms), summary and per-attacker
    figures (see :class:`rink_sim.analysis.metrics.Metrics`); ``facing``: the share of frames
    facing the play (the trace's sidecar)."""
    out = b.out
    out["coverage_cost"][:], out["house_protection"][:] = grid.cost, grid.prot
    t, near, covered = out["t"], b.near, b.covered
    lane_frames = np.isfinite(out["in_house_receivers"])
    summary = {
        "frames": float(len(t)),
        "duration_s": float(t[-1] - t[0]),
        "coverage_cost_mean": _mean(out["coverage_cost"]),
        "coverage_cost_final": float(out["coverage_cost"][-1]),
        "house_protection": _mean(out["house_protection"]),
        "lane_frames": float(np.count_nonzero(lane_frames)),
        "lane_block_all": _mean(out["lanes_blocked"][lane_frames]
                                == out["in_house_receivers"][lane_frames])
        if np.any(lane_frames) else math.nan,
        "lane_block_rate": _ratio(out["lanes_blocked"], out["in_house_receivers"]),
        "goal_side": _mean(covered),
        "marking_distance": _mean(near),
        "marking_distance_half": _mean(near[b.half]),
        "defenders_in_house": _mean(out["defenders_in_house"]),
        "matched_distance": _mean(out["matched_distance"]),
        "centroid_check_m": grid.cent_err,
        "facing_play_share": facing,
    }
    per_attacker = {
        a: {"marking_distance": _mean(near[:, j]), "goal_side": _mean(covered[:, j]),
            "lane_blocked": _mean(b.blocked[:, j]),
            "frames_present": float(np.count_nonzero(np.isfinite(near[:, j])))}
        for j, a in enumerate(attacker_ids)
    }
    return out, summary, per_attacker


def _mean(values: np.ndarray) -> float:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else math.nan


def _ratio(num: np.ndarray, den: np.ndarray) -> float:
    ok = np.isfinite(num) & np.isfinite(den)
    total = float(den[ok].sum())
    return float(num[ok].sum()) / total if total > 0 else math.nan
