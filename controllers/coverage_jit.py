"""Eqs. 6-7 (cell mass and centroid) compiled with numba, bit for bit
:func:`controllers.coverage.cell_mass_centroid_unchecked`.

The coverage step's cell sums are two passes of float32 sums over the 300 × 300 grid (the mass
and the y moment of every column run of every cell) and the runs themselves
(:func:`controllers.coverage.column_runs`). Compiled, they run without temporary arrays; the
arithmetic is exactly numpy's: the runs' float64 formulas in the same order, the run sums as
``numpy.add.reduceat`` computes them (the run's first cell plus numpy's pairwise sum of the rest:
8 float32 accumulators over blocks of at most 128 cells, halves rounded down to a multiple of 8
above that), the y moment's float32 products formed as numpy forms them, and the cell totals as
``numpy.bincount`` adds them (in run order, in float64). So the centroids, the commands and every
trace are the same bits with and without it (the tests compare them on random and degenerate
frames, and the finland trace with it forced on against the saved one).

It is used only where numba is loaded already (:func:`active`: the safety QP's kernels import
it), so a run of the paper's defence alone pays neither numba's import nor a compile.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from controllers.safety_jit import njit

USE = True
"""False: never use the compiled cells (the tests set it to run numpy's code beside them)."""


def active() -> bool:
    """Whether :func:`controllers.coverage.cell_mass_centroid_unchecked` runs compiled: numba
    loaded already (importing it is not this module's to do), its JIT on, and :data:`USE`."""
    from controllers import safety_jit

    return USE and "numba" in sys.modules and safety_jit.ENABLED


@njit(cache=True, nogil=True)
def _pairwise(a: np.ndarray, lo: int, n: int) -> np.float32:
    """numpy's float32 pairwise sum of ``a[lo:lo + n]``."""
    if n < 8:
        res = np.float32(0.0)
        for i in range(lo, lo + n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = lo + 8
        m = lo + n - n % 8
        while i < m:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < lo + n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(a, lo, n2) + _pairwise(a, lo + n2, n - n2)


@njit(cache=True, nogil=True)
def _pairwise_y(a: np.ndarray, lo: int, n: int, ys: np.ndarray, row0: int) -> np.float32:
    """:func:`_pairwise` of the float32 products ``a[k] · ys[k − row0]`` (one column's cells,
    the products numpy forms before it sums them)."""
    if n < 8:
        res = np.float32(0.0)
        for i in range(lo, lo + n):
            res += a[i] * ys[i - row0]
        return res
    if n <= 128:
        y = ys[lo - row0:lo - row0 + n]
        r0, r1, r2, r3 = a[lo] * y[0], a[lo + 1] * y[1], a[lo + 2] * y[2], a[lo + 3] * y[3]
        r4, r5, r6, r7 = a[lo + 4] * y[4], a[lo + 5] * y[5], a[lo + 6] * y[6], a[lo + 7] * y[7]
        i = 8
        m = n - n % 8
        while i < m:
            r0 += a[lo + i] * y[i]
            r1 += a[lo + i + 1] * y[i + 1]
            r2 += a[lo + i + 2] * y[i + 2]
            r3 += a[lo + i + 3] * y[i + 3]
            r4 += a[lo + i + 4] * y[i + 4]
            r5 += a[lo + i + 5] * y[i + 5]
            r6 += a[lo + i + 6] * y[i + 6]
            r7 += a[lo + i + 7] * y[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i] * y[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_y(a, lo, n2, ys, row0) + _pairwise_y(a, lo + n2, n - n2, ys, row0)


@njit(cache=True, nogil=True)
def column_runs(x: np.ndarray, xs: np.ndarray, ny: int, inv_h: float, t0: float,
                pi: np.ndarray, pj: np.ndarray, pair_of: np.ndarray, first: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`controllers.coverage.column_runs` for n ≥ 2 defenders (the same operations in the
    same order)."""
    n, nx = x.shape[0], xs.shape[0]
    lo = np.zeros((n, nx), dtype=np.intp)
    hi = np.full((n, nx), ny, dtype=np.intp)
    npair = pi.shape[0]
    bound = np.empty((npair, nx))
    up = np.empty(npair, dtype=np.bool_)
    for q in range(npair):
        i, j = pi[q], pj[q]
        dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
        rhs_c = 0.5 * ((x[j, 0] * x[j, 0] + x[j, 1] * x[j, 1])
                       - (x[i, 0] * x[i, 0] + x[i, 1] * x[i, 1]))
        level = abs(dy) < 1e-12
        upq = dy > 0
        sg = 1.0 if upq else -1.0
        inv = sg * inv_h / (1.0 if level else dy)
        c0 = rhs_c * inv + sg * t0
        c1 = dx * inv
        for c in range(nx):
            if level:  # i keeps the whole column iff dx x <= rhs_c (rounded to 1e-9)
                v = np.rint((dx * xs[c] - rhs_c) * 1e9) / 1e9
                bound[q, c] = float(ny) if v <= 0.0 else 0.0
            else:
                t = np.rint((c0 - c1 * xs[c]) * 1e9) / 1e9
                t = np.floor(t) * sg + (1.0 if upq else 0.0)
                bound[q, c] = min(max(t, 0.0), float(ny))
        up[q] = upq or level
    for i in range(n):
        for c in range(nx):
            a, b = 0.0, float(ny)
            for k in range(n - 1):
                q = pair_of[i, k]
                if first[i, k] != up[q]:  # the bound from the other defender is i's lower one
                    a = max(a, bound[q, c])
                else:
                    b = min(b, bound[q, c])
            lo[i, c] = int(a)
            hi[i, c] = int(max(a, b))
    return lo, hi


@njit(cache=True, nogil=True)
def cells(flat: np.ndarray, lo: np.ndarray, hi: np.ndarray, xs: np.ndarray, ys32: np.ndarray,
          ny: int) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
    """The cells' mass and moments from their column runs, summed as
    :func:`controllers.coverage.cell_mass_centroid_unchecked` sums them: ``(ok, mass, mx,
    my)``; ok False when the runs do not tile the grid (then the caller's rule decides)."""
    n, nx = lo.shape
    nk = 0
    for i in range(n):
        for c in range(nx):
            nk += hi[i, c] > lo[i, c]
    key = np.empty(nk, dtype=np.int64)
    ends = np.empty(nk, dtype=np.int64)
    k = 0
    for c in range(nx):  # n × (the run's first cell, column-major) + its owner, as numpy's
        for i in range(n):
            if hi[i, c] > lo[i, c]:
                key[k] = (lo[i, c] + c * ny) * n + i
                ends[k] = hi[i, c] + c * ny
                k += 1
    key.sort()
    ends.sort()
    mass, mx, my = np.zeros(n), np.zeros(n), np.zeros(n)
    if nk == 0 or key[0] // n != 0 or ends[nk - 1] != flat.shape[0]:
        return False, mass, mx, my
    for r in range(1, nk):
        if key[r] // n != ends[r - 1]:
            return False, mass, mx, my
    for r in range(nk):  # numpy.add.reduceat: the run's first cell plus the pairwise rest
        s = key[r] // n
        e = key[r + 1] // n if r + 1 < nk else flat.shape[0]
        owner = key[r] - s * n
        row0 = (s // ny) * ny  # (a run lies in one column)
        m_run = np.float64(flat[s] + _pairwise(flat, s + 1, e - s - 1))
        y_run = np.float64(flat[s] * ys32[s - row0]
                           + _pairwise_y(flat, s + 1, e - s - 1, ys32, row0))
        mass[owner] += m_run
        mx[owner] += m_run * xs[s // ny]
        my[owner] += y_run
    return True, mass, mx, my


def cell_mass_centroid(lay: Any, phi: np.ndarray, x: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`controllers.coverage.cell_mass_centroid_unchecked` compiled, for float32 ``phi``
    and n ≥ 2 defenders; None when the runs do not tile the grid (the caller decides)."""
    from controllers import coverage as cv

    pre = cv._columns(lay)
    pi, pj, pair_of, first, _ = cv._pairs(len(x))
    lo, hi = column_runs(x, pre.xs, lay.ny, pre.inv_h, pre.t0, pi, pj, pair_of, first)
    ok, mass, mx, my = cells(phi.T.reshape(-1), lo, hi, pre.xs, pre.ys32, lay.ny)
    return cv._finish(lay, x, mass, mx, my) if ok else None
