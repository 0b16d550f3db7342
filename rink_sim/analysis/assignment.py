"""The optimal simulated-to-real defender assignment of every frame at once.

The matched distance (:func:`rink_sim.analysis.measures.matched_distance`) and the deviation
table (:mod:`rink_sim.analysis.deviation`) pair, in each frame, the simulated defenders with the
real skaters seen by the assignment of least total Euclidean distance (Hungarian,
:func:`scipy.optimize.linear_sum_assignment`). With at most a handful of players on each side the
assignments can simply be enumerated: frames are grouped by how many real skaters are seen, every
injective pairing of the smaller side into the larger is summed for the whole group at once and
the cheapest taken. The pair distances are the very numbers the per-frame code computes (the same
``hypot`` of the same differences), so wherever the optimum is unique the results are identical.
Where the two cheapest pairings lie within :data:`TIE_TOL` (relative) of each other, or a frame has
more real skaters than :data:`MAX_ENUMERATED` allows, that frame is handed to
``linear_sum_assignment`` as before, so near-ties resolve exactly as the per-frame code resolved
them.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

TIE_TOL = 1e-9
"""Two pairings whose totals differ by less than this (relative) count as tied."""
MAX_ENUMERATED = 5040
"""Most pairings enumerated for one group of frames (7! = 5040); larger cases use the solver."""


@dataclass(frozen=True, eq=False)
class Assignment:
    """The optimal pairing of each frame.

    Attributes:
        sim_of: (K, R) index of the simulated defender real skater j is paired with, -1 when j is
            unseen or unpaired.
        dist: (K, R) that pair's distance [m], NaN where ``sim_of`` is -1.
    """

    sim_of: np.ndarray
    dist: np.ndarray

    def matched_mean(self) -> np.ndarray:
        """(K,) the mean of each frame's paired distances taken in simulated-defender order (what
        ``cost[rows, cols].mean()`` gives for the solver's sorted rows); NaN with no pair."""
        k_n, r_n = self.sim_of.shape
        out = np.full(k_n, math.nan)
        paired = self.sim_of >= 0
        count = paired.sum(axis=1)
        for c in np.unique(count[count > 0]):
            rows = np.flatnonzero(count == c)
            sims = np.where(paired[rows], self.sim_of[rows], np.iinfo(np.intp).max)
            order = np.argsort(sims, axis=1, kind="stable")[:, :c]  # paired reals, by sim index
            vals = np.take_along_axis(self.dist[rows], order, axis=1)
            out[rows] = vals.mean(axis=1)  # the same reduction as each row's own .mean()
        return out


def _pairings(n: int, r: int) -> np.ndarray:
    """(P, min(n, r)) every injective pairing of the smaller side into the larger."""
    small, large = min(n, r), max(n, r)
    return np.array(list(itertools.permutations(range(large), small)), np.intp).reshape(-1, small)


def _count(n: int, r: int) -> int:
    small, large = min(n, r), max(n, r)
    return math.perm(large, small)


def assign(sim: np.ndarray, real: np.ndarray, real_rows: bool = False) -> Assignment:
    """Pair ``sim`` (K, n, 2) finite simulated defenders with ``real`` (K, R, 2) real skaters
    (rows NaN where unseen) in every frame; see the module docstring.

    ``real_rows``: near-ties go to the solver with the real skaters as the cost matrix's rows
    (the deviation table's layout) rather than the simulated defenders (the matched distance's),
    which is how each resolved an exact tie before."""
    sim = np.asarray(sim, float)
    real = np.asarray(real, float)
    k_n, n = sim.shape[:2]
    r_n = real.shape[1]
    sim_of = np.full((k_n, r_n), -1, np.intp)
    dist = np.full((k_n, r_n), math.nan)
    seen = np.all(np.isfinite(real), axis=2)
    count = seen.sum(axis=1)
    # seen reals first, each frame's in ascending order
    seen_order = np.argsort(~seen, axis=1, kind="stable")
    for r in np.unique(count[count > 0]):
        rows = np.flatnonzero(count == r)
        idx = seen_order[rows, :r]  # (G, r)
        rr = np.take_along_axis(real[rows], idx[:, :, None], axis=1)  # (G, r, 2)
        s = sim[rows]
        diff = s[:, :, None, :] - rr[:, None, :, :]  # as matched_distance: sim - real
        cost = np.hypot(diff[..., 0], diff[..., 1])  # (G, n, r)
        solver = np.ones(len(rows), bool)
        if _count(n, int(r)) <= MAX_ENUMERATED:
            perms = _pairings(n, int(r))
            if r >= n:  # sim i -> real perms[:, i]
                pc = cost[:, np.arange(n)[None, :], perms]  # (G, P, n)
            else:  # real j -> sim perms[:, j]
                pc = cost[:, perms, np.arange(int(r))[None, :]]  # (G, P, r)
            total = pc.sum(axis=2)
            best = np.argmin(total, axis=1)
            if total.shape[1] > 1:
                two = np.partition(total, 1, axis=1)[:, :2]
                solver = (two[:, 1] - two[:, 0]) <= TIE_TOL * np.maximum(1.0, two[:, 0])
            else:
                solver = np.zeros(len(rows), bool)
            ok = ~solver
            g = np.flatnonzero(ok)
            p = perms[best[g]]  # (g, small)
            if r >= n:
                sims = np.broadcast_to(np.arange(n), p.shape)
                reals = p
            else:
                sims = p
                reals = np.broadcast_to(np.arange(int(r)), p.shape)
            d = cost[g[:, None], sims, reals]
            col = idx[g[:, None], reals]
            sim_of[rows[g][:, None], col] = sims
            dist[rows[g][:, None], col] = d
        for gi in np.flatnonzero(solver):
            from scipy.optimize import linear_sum_assignment  # only for near-ties

            if real_rows:
                j, i = linear_sum_assignment(cost[gi].T)
            else:
                i, j = linear_sum_assignment(cost[gi])
            col = idx[gi, j]
            sim_of[rows[gi], col] = i
            dist[rows[gi], col] = cost[gi, i, j]
    return Assignment(sim_of, dist)
