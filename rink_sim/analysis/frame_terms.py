"""The metrics' per-frame work, arranged for speed without changing a single number.

:func:`rink_sim.analysis.metrics.evaluate_trace` needs, per frame, the coverage cost J (eq. 3) on
the controller's grid, the house protection, the cells' weighted centroids (the self-check) and
small geometric measures. The definitions live in :mod:`rink_sim.analysis.measures`; this module
evaluates exactly the same formulas, in the same order of floating-point operations, with

* the grid arrays allocated once and reused (``out=`` buffers), phi written straight into its
  float64 row-major mass array in one pass (the cast and the cell area as before);
* the house sums taken over the house cells only, gathered in ascending cell order, which is the
  very sequence ``mass[house]`` sums (so the same bits);
* the geometric measures that do not depend on the grid (nearest defender, goal-side cover,
  defenders in the house) computed for every frame at once: elementwise formulas, so batching
  them over frames changes nothing.

:meth:`CoverageFrames.grid_terms` gives a frame's J, house protection and centroid error at once,
from the compiled pass of :mod:`rink_sim.analysis.frame_jit` when :func:`kernel` offers it (the
same bits) or from :meth:`CoverageFrames.frame`, the numpy reference.

J is the one sum whose order is chosen here: ``sum(best * mass)`` is numpy's pairwise sum, the
same on every machine. ``np.dot`` (BLAS) splits the sum across its threads, so its last bits
depended on the number of BLAS threads (a 2-core machine and a single-threaded Dask worker gave
different J) and on a busy machine it was slower than the whole rest of a frame.
"""

from __future__ import annotations

import math
import sys
from types import ModuleType

import numpy as np

from controllers.coverage import column_runs
from controllers.density import DensityGrid
from controllers.geometry import DensityGeometry
from rink_sim.analysis.measures import HOUSE_RADIUS

TIE_ROWS = 1e-6
"""A cell centre this close (in rows) to a pair's bisector counts as a near-tie."""
LEVEL_M = 1e-6
"""A pair of defenders this close in y [m] counts as level."""
MOMENT_TOL = 1e-8
"""Bound [m] on how far :meth:`CoverageFrames.frame_quick`'s centroids (moments / cell mass) may
lie from :meth:`CoverageFrames.frame`'s: float64 sums of at most one grid's cells, ~1e-16
relative each, on a rink tens of metres across, differ by far less (~1e-11 m at the worst)."""
USE_KERNEL = True
"""False: never use the compiled grid terms (:mod:`rink_sim.analysis.frame_jit`); the tests set
it to run the numpy reference beside them."""
KERNEL_MIN_FRAMES = 600
"""A run of fewer frames evaluates with numpy unless numba is loaded already: importing numba
and loading the cached kernel costs ~0.7 s, which the kernel saves back at ~1.3 ms a frame
after ~550 frames (finland, 721 frames: 1.19 s with numpy, 0.94 s with the kernel, its import
included)."""


def kernel(frames: int | None = None) -> ModuleType | None:
    """The compiled grid terms when they are to be used: :data:`USE_KERNEL`, numba importable
    with its JIT on, and numba loaded already or ``frames`` (None: any number) at least
    :data:`KERNEL_MIN_FRAMES`. Warns (logging) when the kernel is not in numba's cache yet."""
    if not USE_KERNEL:
        return None
    if frames is not None and frames < KERNEL_MIN_FRAMES and "numba" not in sys.modules:
        return None
    try:
        from rink_sim.analysis import frame_jit
    except ImportError:  # pragma: no cover - numba is a dependency; a broken install runs numpy
        return None
    if not frame_jit.ENABLED:
        return None
    if not frame_jit.cached():
        import logging

        logging.getLogger(__name__).warning(
            "compiling the metrics' grid kernel with numba: once per installation, a few seconds; "
            "later runs load it from the cache")
    return frame_jit


def ahead_of_time() -> str | None:
    """The path of :func:`rink_sim.analysis.frame_jit.grid_terms` compiled ahead of time
    (:mod:`rink_sim.aot`), for the metrics process to load without numba; built first (once,
    with a warning) when missing. None when :data:`USE_KERNEL` is off, numba's JIT is not
    there, or the module cannot be had (then the process loads numba's kernel)."""
    if not USE_KERNEL:
        return None
    try:
        from rink_sim.analysis import frame_jit
    except ImportError:  # pragma: no cover - numba is a dependency
        return None
    if not frame_jit.ENABLED:
        return None
    from rink_sim import aot

    path = aot.ensure(frame_jit.AHEAD, "rink_sim.analysis.frame_jit:AHEAD")
    return None if path is None else str(path)


def house_runs(house: np.ndarray) -> np.ndarray:
    """The True cells of the (ny, nx) mask ``house`` as runs ``(row, first column, end
    column)``, (R, 3) int64 in row-major order: what the compiled
    :func:`rink_sim.analysis.frame_jit.grid_terms` gathers."""
    h = np.asarray(house, dtype=bool)
    edges = np.diff(np.pad(h.astype(np.int8), ((0, 0), (1, 1))), axis=1)
    rows, c0 = np.nonzero(edges == 1)
    _, c1 = np.nonzero(edges == -1)
    return np.ascontiguousarray(np.stack([rows, c0, c1], axis=1), dtype=np.int64).reshape(-1, 3)


class CoverageFrames:
    """Eq. 3, house protection and cell moments of one frame at a time on ``grid``."""

    def __init__(self, grid: DensityGrid, geometry: DensityGeometry) -> None:
        self.grid = grid
        lay = grid.layout
        self.area = lay.cell_area
        pts = lay.points()
        self.px, self.py = pts[:, 0].copy(), pts[:, 1].copy()
        house = geometry.in_house(pts)
        self.house_idx = np.flatnonzero(house)
        self._house_runs = house_runs(house.reshape(lay.shape))
        self._hbuf = np.empty(len(self.house_idx))
        self._sbuf = np.empty(len(self.house_idx))
        self.xs = np.ascontiguousarray(lay.xs, dtype=float)
        self.ys = np.ascontiguousarray(lay.ys, dtype=float)
        shape = lay.shape
        self._phi = grid.empty()
        self._mass = np.empty(shape)  # row-major float64
        self._best = np.empty(shape)
        self._d2 = np.empty(shape)
        self._owner = np.empty(shape, np.intp)
        self._scratch = np.empty(lay.ny * lay.nx)
        self._scratch_t = np.empty((lay.nx, lay.ny))  # column-major, for frame_quick
        self._pairs: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._col_start = (np.arange(lay.nx) * lay.ny)[None, :]
        self._zeros = np.zeros(16)
        self._owners = np.arange(16)[:, None]

    def frame(self, att: np.ndarray, vel: np.ndarray, holder: int | None,
              defenders: np.ndarray, puck: np.ndarray | None = None
              ) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
        """``(J, house_protection, cell_mass, moment_x, moment_y)`` of one frame.

        ``house_protection`` is NaN when the house holds no phi-mass; the moments are the cells'
        ``sum(mass * x)`` and ``sum(mass * y)`` (divide by ``cell_mass`` for the centroids).
        ``puck``: the puck in flight, when the run's controller used it (``Params.puck_in_flight``).
        """
        return self._frame(self.grid.phi(att, vel, holder, out=self._phi, puck=puck), defenders)

    def grid_terms(self, att: np.ndarray, vel: np.ndarray, holder: int | None,
                   defenders: np.ndarray, puck: np.ndarray | None, cent: np.ndarray,
                   jit: ModuleType | None = None) -> tuple[float, float, float]:
        """``(J, house_protection, centroid error)`` of one frame: :meth:`frame`'s J and house
        protection and :func:`centroid_error` of its exact moments against ``cent`` (the
        trace's (n, 2) centroids), the same bits whether ``jit`` (:func:`kernel`, the compiled
        pass) or numpy computes them."""
        phi = self.grid.phi(att, vel, holder, out=self._phi, puck=puck)
        d = np.ascontiguousarray(defenders, dtype=float).reshape(-1, 2)
        if jit is not None and len(d) and np.isfinite(d).all():
            phi_t = phi.T if phi.T.flags.c_contiguous else np.ascontiguousarray(phi.T)
            cost, house_mass, near, err = jit.grid_terms(
                phi_t, self.xs, self.ys, self.area, d, self._house_runs, HOUSE_RADIUS**2,
                np.ascontiguousarray(cent, dtype=float), self._scratch, self._hbuf, self._sbuf)
            return cost, (near / house_mass if house_mass > 0 else math.nan), err
        cost, prot, cell_mass, mx, my = self._frame(phi, d)
        return cost, prot, centroid_error(cell_mass, mx, my, cent)

    def _frame(self, phi: np.ndarray, defenders: np.ndarray
               ) -> tuple[float, float, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`frame` of the density ``phi`` already computed."""
        mass2 = self._mass
        np.multiply(phi, self.area, out=mass2, dtype=np.float64)  # == phi.astype(float) * area
        mass = mass2.reshape(-1)
        best, owner = self._voronoi(defenders)
        cost, prot = self._cost_and_house(best, mass)
        n = len(defenders)
        cell_mass = np.bincount(owner, mass, n)
        np.multiply(mass, self.px, out=self._scratch)
        mx = np.bincount(owner, self._scratch, n)
        np.multiply(mass, self.py, out=self._scratch)
        my = np.bincount(owner, self._scratch, n)
        return cost, float(prot), cell_mass, mx, my

    def _cost_and_house(self, best: np.ndarray, mass: np.ndarray) -> tuple[float, float]:
        """J = sum(best * mass) and the house protection (the share of the house's mass within
        HOUSE_RADIUS of its nearest defender; NaN when the house holds none)."""
        np.multiply(best, mass, out=self._scratch)
        cost = float(self._scratch.sum())
        mh = mass[self.house_idx]
        house_mass = mh.sum()
        prot = np.nan
        if house_mass > 0:
            prot = mh[best[self.house_idx] <= HOUSE_RADIUS**2].sum() / house_mass
        return cost, float(prot)

    def frame_quick(self, att: np.ndarray, vel: np.ndarray, holder: int | None,
                    defenders: np.ndarray, puck: np.ndarray | None = None
                    ) -> tuple[float, float, np.ndarray | None, np.ndarray, np.ndarray]:
        """:meth:`frame`'s ``J`` and house protection (the same bits) and the cells' moments
        within :data:`MOMENT_TOL` of :meth:`frame`'s, or None for the cell mass where that
        cannot be promised (a grid cell within :data:`TIE_ROWS` of a bisector): then only
        :meth:`frame` knows them.

        The nearest squared distance is the minimum of the same sums as :meth:`frame`'s (a
        minimum is exact in any order), so J and the house sums are bit for bit :meth:`frame`'s.
        The cells are not found cell by cell but as runs of rows per column
        (:func:`controllers.coverage.column_runs`, the controller's own partition), which equals
        the nearest-defender rule wherever no cell centre lies near a bisector; the moments are
        then float64 sums in another order (per column, then per cell).
        """
        phi = self.grid.phi(att, vel, holder, out=self._phi, puck=puck)
        mass2 = self._mass
        np.multiply(phi, self.area, out=mass2, dtype=np.float64)  # == phi.astype(float) * area
        mass = mass2.reshape(-1)
        d = np.asarray(defenders, float).reshape(-1, 2)
        best = self._nearest(d)
        cost, prot = self._cost_and_house(best, mass)
        n = len(d)
        if n > 1 and self._near_tie(d):
            return cost, float(prot), None, self._zeros[:n], self._zeros[:n]
        lo, hi = column_runs(self.grid.layout, d)
        keep = hi > lo
        # each non-empty run's first cell (column-major) with its owner packed in, one sort
        key = lo + self._col_start
        key *= n
        key += self._owners[:n]
        key = key[keep]
        key.sort()
        starts = key // n
        owner = key - starts * n
        ends = (hi + self._col_start)[keep]
        ends.sort()
        if starts[0] != 0 or ends[-1] != mass.size or (starts[1:] != ends[:-1]).any():
            return cost, float(prot), None, self._zeros[:n], self._zeros[:n]
        # phi column by column (its storage order) summed in float64, the cell area applied to
        # the run sums: the same sums in another order, well within MOMENT_TOL
        phi_t = phi.T
        m_run = np.add.reduceat(phi_t.reshape(-1), starts, dtype=np.float64)
        np.multiply(phi_t, self.ys[None, :], out=self._scratch_t)
        my_run = np.add.reduceat(self._scratch_t.reshape(-1), starts)
        m_run *= self.area
        my_run *= self.area
        col = starts // self.grid.layout.ny
        cell_mass = np.bincount(owner, m_run, n)
        mx = np.bincount(owner, m_run * self.xs[col], n)
        my = np.bincount(owner, my_run, n)
        return cost, float(prot), cell_mass, mx, my

    def _nearest(self, d: np.ndarray) -> np.ndarray:
        """The nearest squared distance of :meth:`_voronoi` without the owner."""
        dx2 = (self.xs[None, :] - d[:, :1]) ** 2
        dy2 = (self.ys[None, :] - d[:, 1:]) ** 2
        best, d2 = self._best, self._d2
        np.add(dy2[0][:, None], dx2[0][None, :], out=best)
        for i in range(1, len(d)):
            np.add(dy2[i][:, None], dx2[i][None, :], out=d2)
            np.minimum(best, d2, out=best)
        return best.reshape(-1)

    def _near_tie(self, d: np.ndarray) -> bool:
        """Does any pair's bisector pass within :data:`TIE_ROWS` rows of a cell centre in some
        column, or is a pair level in y (its bisector then runs along a column)?"""
        lay = self.grid.layout
        pairs = self._pairs.get(len(d))
        if pairs is None:
            pairs = self._pairs[len(d)] = np.triu_indices(len(d), 1)
        i, j = pairs
        dx, dy = d[j, 0] - d[i, 0], d[j, 1] - d[i, 1]
        if np.any(np.abs(dy) < LEVEL_M):
            return True
        rhs = 0.5 * ((d[j] ** 2).sum(axis=1) - (d[i] ** 2).sum(axis=1))
        y = (rhs[:, None] - dx[:, None] * self.xs[None, :]) / dy[:, None]  # bisector's y
        t = (y - lay.y0) / lay.h - 0.5  # in rows
        return bool(np.any(np.abs(t - np.rint(t)) < TIE_ROWS))

    def _voronoi(self, defenders: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`rink_sim.analysis.measures.coverage_terms`'s nearest squared distance and owner
        (lowest index on a tie), flattened row-major, in the preallocated buffers."""
        d = np.asarray(defenders, float).reshape(-1, 2)
        dx2 = (self.xs[None, :] - d[:, :1]) ** 2
        dy2 = (self.ys[None, :] - d[:, 1:]) ** 2
        best, owner, d2 = self._best, self._owner, self._d2
        np.add(dy2[0][:, None], dx2[0][None, :], out=best)
        owner.fill(0)
        for i in range(1, len(d)):
            np.add(dy2[i][:, None], dx2[i][None, :], out=d2)
            np.copyto(owner, i, where=d2 < best)  # strictly closer: a tie stays with the lower
            np.minimum(best, d2, out=best)
        return best.reshape(-1), owner.reshape(-1)


def centroid_error(cell_mass: np.ndarray, mx: np.ndarray, my: np.ndarray,
                   cent: np.ndarray) -> float:
    """Largest ``|moment / cell mass - trace centroid|`` of one frame over its defenders and both
    axes (cells with mass and a finite trace centroid), -inf when there is none."""
    err = -math.inf
    for c, cm in ((0, mx), (1, my)):
        ok = (cell_mass > 0) & np.isfinite(cent[:, c])
        if np.any(ok):
            err = max(err, float(np.abs(cm[ok] / cell_mass[ok] - cent[ok, c]).max()))
    return err


# ---------------------------------------------------------------- every frame at once
def nearest_all(defenders: np.ndarray, attackers: np.ndarray) -> np.ndarray:
    """(K, m): each attacker's distance to its nearest defender in each frame (NaN where the
    attacker is absent); :func:`rink_sim.analysis.measures.nearest_distance` per frame."""
    diff = attackers[:, :, None, :] - defenders[:, None, :, :]  # (K, m, n, 2)
    with np.errstate(invalid="ignore"):
        return np.asarray(np.hypot(diff[..., 0], diff[..., 1]).min(axis=2))


def goal_side_all(defenders: np.ndarray, attackers: np.ndarray, goal: np.ndarray,
                  radius: float) -> np.ndarray:
    """(K, m) bool: :func:`rink_sim.analysis.measures.goal_side` in every frame (False where the
    attacker is absent), the same formulas broadcast over the frames."""
    g = np.asarray(goal, float).reshape(1, 1, 1, 2)
    p = defenders[:, :, None, :]  # (K, n, 1, 2)
    a = attackers[:, None, :, :]  # (K, 1, m, 2)
    with np.errstate(invalid="ignore"):
        ab = np.broadcast_to(g, a.shape) - a
        den = np.sum(ab * ab, axis=3)
        num = np.sum((p - a) * ab, axis=3)
        t = np.clip(np.divide(num, den, out=np.zeros_like(num), where=den > 0), 0.0, 1.0)
        dist = np.hypot(*np.moveaxis(p - a - t[..., None] * ab, 3, 0))  # (K, n, m)
        gd = g.reshape(1, 1, 2)
        closer = (np.hypot(*np.moveaxis(defenders - gd, 2, 0))[:, :, None]
                  < np.hypot(*np.moveaxis(attackers - gd, 2, 0))[:, None, :])
        return np.asarray(np.any((dist <= radius) & closer, axis=1))
