"""The metrics' grid terms of a frame compiled with numba, bit for bit
:meth:`rink_sim.analysis.frame_terms.CoverageFrames.frame`.

Given the frame's density phi (computed by numpy, :class:`controllers.density.DensityGrid`: the
float32 grid the controller saw) and the defenders, :func:`grid_terms` walks the grid once, in
the row-major order of :meth:`~rink_sim.analysis.frame_terms.CoverageFrames.frame`'s arrays, and
does exactly numpy's arithmetic:

* the nearest squared distance ``dy² + dx²`` of each cell and its owner (the lowest index on a
  tie: a later defender takes a cell only when strictly closer), the cell mass
  ``float64(phi) · h²``;
* J = ``sum(best · mass)`` as numpy sums a contiguous float64 array: its identity 0 plus the
  pairwise sum of every element (:func:`pairwise`: 8 accumulators over blocks of at most
  ``PW_BLOCKSIZE`` = 128 elements, above that the two halves split at ``n / 2`` rounded down to
  a multiple of 8, numpy's ``pairwise_sum`` of ``loops_utils.h.src``); the house sums likewise,
  over the house cells gathered in ascending cell order (``mass[house]`` and its subset within
  the radius, the very arrays numpy sums);
* the cells' mass and moments as ``numpy.bincount(owner, weights)`` adds them: in cell order,
  one addition per cell into its owner's sum (kept in a register while the owner does not
  change: the same additions in the same order);
* the centroid error as :func:`rink_sim.analysis.frame_terms.centroid_error` forms it (a division,
  a subtraction and a maximum: exact in any order).

So J, the house protection and the centroid error are the very bits of the numpy reference (the
tests compare them on real and degenerate frames). :data:`AHEAD` is :func:`grid_terms` compiled
ahead of time (:mod:`rink_sim.aot`), which the metrics process loads without numba. numba is
imported with this module: import it only where the compiled path is wanted
(:func:`rink_sim.analysis.frame_terms.kernel`). The kernels are cached on disk (numba's
``cache=True``, ``NUMBA_CACHE_DIR`` if set), so only the first run of an installation compiles
them.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

from controllers.safety_jit import ENABLED, in_cache, njit
from controllers.simd_jit import lanes8
from rink_sim.aot import Kernels

__all__ = ["AHEAD", "ENABLED", "cached", "grid_terms", "load", "pairwise"]

PW_BLOCKSIZE = 128
"""numpy's block size of the pairwise sum (``loops_utils.h.src``)."""


@njit(cache=True, nogil=True)
def _block(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's pairwise sum of a block of ``n <= PW_BLOCKSIZE`` elements from ``a[lo]``."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    m = n - n % 8  # eight accumulators, one vector lane each (controllers.simd_jit)
    t = lanes8(a, lo, m)
    res = ((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]))
    for i in range(lo + m, lo + n):
        res += a[i]
    return res


@njit(cache=True, nogil=True)
def pairwise(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's float64 pairwise sum of ``a[lo:lo + n]`` (without the reduction's identity):
    :func:`_block` up to ``PW_BLOCKSIZE`` elements, else the sum of the two halves split at
    ``n / 2`` rounded down to a multiple of 8, left plus right.

    numpy recurses; this walks the same tree with a stack (numba's cache cannot reload a
    recursive function), adding each pair of halves in the same order."""
    if n <= PW_BLOCKSIZE:
        return _block(a, lo, n)
    s_lo = np.empty(64, dtype=np.int64)  # pending ranges; depth <= log2(n / 64)
    s_n = np.empty(64, dtype=np.int64)
    s_st = np.empty(64, dtype=np.int64)  # 0: split, 1: left done, 2: both done
    vals = np.empty(64)
    s_lo[0], s_n[0], s_st[0] = lo, n, 0
    sp, nv = 1, 0
    while sp > 0:
        t = sp - 1
        cn = s_n[t]
        if cn <= PW_BLOCKSIZE:
            vals[nv] = _block(a, s_lo[t], cn)
            nv += 1
            sp -= 1
            continue
        n2 = cn // 2
        n2 -= n2 % 8
        if s_st[t] == 0:
            s_st[t] = 1
            s_lo[sp], s_n[sp], s_st[sp] = s_lo[t], n2, 0
            sp += 1
        elif s_st[t] == 1:
            s_st[t] = 2
            s_lo[sp], s_n[sp], s_st[sp] = s_lo[t] + n2, cn - n2, 0
            sp += 1
        else:
            vals[nv - 2] = vals[nv - 2] + vals[nv - 1]
            nv -= 1
            sp -= 1
    return vals[0]


@njit(cache=True, nogil=True)
def array_sum(a: np.ndarray, n: int) -> float:
    """``a[:n].sum()`` as numpy computes it for a contiguous float64 array: the identity 0 plus
    the pairwise sum."""
    return 0.0 + pairwise(a, 0, n)


@njit(cache=True, nogil=True)
def grid_terms(phi_t: np.ndarray, xs: np.ndarray, ys: np.ndarray, area: float,
               d: np.ndarray, house_runs: np.ndarray, r2: float, cent: np.ndarray,
               prod: np.ndarray, hbuf: np.ndarray, sbuf: np.ndarray
               ) -> tuple[float, float, float, float]:
    """``(J, house mass, house mass within sqrt(r2) of a defender, centroid error)`` of one
    frame.

    ``phi_t``: the frame's phi transposed, (nx, ny) C-contiguous (DensityGrid's column-major
    (ny, nx) array seen as it is stored); ``xs``, ``ys``: the cell centres; ``area``: h²;
    ``d``: (n, 2) finite defenders, n >= 1; ``house_runs``: (R, 3) int64, the house's cells as
    runs ``(row, first column, end column)`` in row-major order
    (:func:`rink_sim.analysis.frame_terms.house_runs`); ``cent``:
    (n, 2) the trace's centroids (NaN where absent); ``prod``, ``hbuf``, ``sbuf``: float64
    scratch of ny·nx, and of the house's cell count (twice). The centroid error is -inf when no
    cell has both mass and a finite trace centroid.

    A row's house cells are gathered after its pass, run by run, from the row's masses: the
    same cells in the same order as a test of every cell, without a branch in the cell loop.
    """
    nx, ny = phi_t.shape
    n = d.shape[0]
    dx2 = np.empty((n, nx))
    dy2 = np.empty((n, ny))
    for i in range(n):
        for c in range(nx):
            t = xs[c] - d[i, 0]
            dx2[i, c] = t * t
        for r in range(ny):
            t = ys[r] - d[i, 1]
            dy2[i, r] = t * t
    best = np.empty(nx)
    own = np.empty(nx, dtype=np.int64)
    mrow = np.empty(nx)
    q = 0
    nq = house_runs.shape[0]
    cm = np.zeros(n)
    mx = np.zeros(n)
    my = np.zeros(n)
    nh = 0
    ns = 0
    cur = 0  # the owner whose sums are in acc_*: the same additions as cm[owner] += ...
    acc_m, acc_x, acc_y = 0.0, 0.0, 0.0
    k = 0
    for r in range(ny):
        # the row's nearest squared distance and owner, defender by defender (vectorised)
        d0 = dy2[0, r]
        for c in range(nx):
            best[c] = d0 + dx2[0, c]
            own[c] = 0
        i = 1
        while i + 1 < n:  # two defenders a pass, compared in index order: half the loads
            di, dj = dy2[i, r], dy2[i + 1, r]
            for c in range(nx):
                b, o = best[c], own[c]
                v = di + dx2[i, c]
                closer = v < b  # strictly: a tie stays with the lower index
                o = i if closer else o
                b = v if closer else b
                v = dj + dx2[i + 1, c]
                closer = v < b
                own[c] = i + 1 if closer else o
                best[c] = v if closer else b
            i += 2
        if i < n:
            di = dy2[i, r]
            for c in range(nx):
                v = di + dx2[i, c]
                closer = v < best[c]
                own[c] = i if closer else own[c]
                best[c] = v if closer else best[c]
        y = ys[r]
        for c in range(nx):  # the row's cells in order: products, moments
            o = own[c]
            m = np.float64(phi_t[c, r]) * area
            mrow[c] = m
            prod[k + c] = best[c] * m
            if o != cur:
                cm[cur], mx[cur], my[cur] = acc_m, acc_x, acc_y
                cur = o
                acc_m, acc_x, acc_y = cm[o], mx[o], my[o]
            acc_m += m
            acc_x += m * xs[c]
            acc_y += m * y
        while q < nq and house_runs[q, 0] == r:  # the row's house cells, run by run
            c0, c1 = house_runs[q, 1], house_runs[q, 2]
            for c in range(c0, c1):
                hbuf[nh] = mrow[c]
                nh += 1
            for c in range(c0, c1):
                if best[c] <= r2:
                    sbuf[ns] = mrow[c]
                    ns += 1
            q += 1
        k += nx
    cm[cur], mx[cur], my[cur] = acc_m, acc_x, acc_y
    cost = array_sum(prod, k)
    house_mass = array_sum(hbuf, nh)
    near = array_sum(sbuf, ns)
    err = -math.inf
    for i in range(n):
        if cm[i] > 0:
            if math.isfinite(cent[i, 0]):
                err = max(err, abs(mx[i] / cm[i] - cent[i, 0]))
            if math.isfinite(cent[i, 1]):
                err = max(err, abs(my[i] / cm[i] - cent[i, 1]))
    return cost, house_mass, near, err


def load() -> None:
    """Load :func:`grid_terms`' machine code now, by calling it on a frame of one cell with
    arguments of the types a run passes: numba sets up its compiler's target and reads the
    cache on a kernel's first call (~0.35 s), which the metrics process does while it sets up
    (:class:`rink_sim.runs.metricworker.Meter`), with collection still paused
    (:mod:`rink_sim.gcstart`), rather than on its first frame."""
    grid_terms(np.zeros((1, 1), np.float32), np.zeros(1), np.zeros(1), 1.0, np.zeros((1, 2)),
               np.zeros((0, 3), np.int64), 1.0, np.zeros((1, 2)), np.empty(1), np.empty(0),
               np.empty(0))


def cached() -> bool:
    """Whether :func:`grid_terms` is in numba's on-disk cache for this source (True without
    numba's JIT: nothing to compile)."""
    return in_cache(grid_terms)


def _exports() -> list[tuple[str, Any, Any]]:
    """:func:`grid_terms` with the signature the metrics process checks its arguments against
    (:data:`rink_sim.analysis.frame_aot.GRID_TERMS_ARGS`: one table for both)."""
    from numba import from_dtype, types

    from rink_sim.analysis.frame_aot import GRID_TERMS_ARGS

    args = [types.float64 if a is None else types.Array(from_dtype(np.dtype(a[0])), a[1], "C")
            for a in GRID_TERMS_ARGS]
    return [("grid_terms", grid_terms, types.UniTuple(types.float64, 4)(*args))]


def check_module(module: ModuleType, cases: int = 400, seed: int = 20220212) -> str | None:
    """None when ``module.grid_terms`` (the ahead-of-time build) gives :func:`grid_terms`' very
    bits on ``cases`` random frames (1 to 7 defenders, on and off the grid, some one cell apart,
    cells without mass, absent trace centroids, with and without house cells), else the first
    difference."""
    rng = np.random.default_rng(seed)
    ny, nx = 26, 61
    xs = np.linspace(-30.0, 30.0, nx)
    ys = np.linspace(-12.5, 12.5, ny)
    runs = np.array([[r, 40, 52] for r in range(8, 18)], dtype=np.int64)
    prod = np.empty(ny * nx)
    hbuf, sbuf = np.empty(runs.shape[0] * 12), np.empty(runs.shape[0] * 12)
    for k in range(cases):
        n = int(rng.integers(1, 8))
        phi_t = rng.random((nx, ny), dtype=np.float32)
        if k % 5 == 0:
            phi_t[rng.random((nx, ny)) < 0.3] = 0.0
        d = rng.uniform((-35.0, -15.0), (35.0, 15.0), (n, 2))
        if n > 1 and k % 3 == 0:
            d[1] = (d[0, 0], d[0, 1] + (ys[1] - ys[0]))
        cent = d + rng.normal(0.0, 0.5, (n, 2))
        cent[rng.random((n, 2)) < 0.2] = np.nan
        house = runs if k % 4 else runs[:0]
        args = (phi_t, xs, ys, 0.01, d, house, 4.0, cent, prod, hbuf, sbuf)
        want, got = grid_terms(*args), module.grid_terms(*args)
        if np.asarray(want).tobytes() != np.asarray(got, dtype=float).tobytes():
            return f"case {k}: {got} where numba's JIT gives {want}"
    return None


AHEAD = Kernels(name="rink_sim_frame", what="the metrics' grid kernel", exports=_exports,
                sources=("rink_sim.analysis.frame_jit", "rink_sim.analysis.frame_aot",
                         "controllers.simd_jit", "controllers.safety_jit"),
                check=check_module)
""":func:`grid_terms` compiled ahead of time (:func:`rink_sim.aot.ensure` with
``"rink_sim.analysis.frame_jit:AHEAD"``)."""
