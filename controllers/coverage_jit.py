"""Eqs. 6-7 (cell mass and centroid) compiled with numba, bit for bit
:func:`controllers.coverage.cell_mass_centroid_unchecked`.

The coverage step's cell sums are two float32 sums over the 300 × 300 grid (the mass and the y
moment of every column run of every cell) and the runs themselves
(:func:`controllers.coverage.column_runs`). Compiled (:func:`cell_sums`, one call a frame), the
runs are formed a column at a time and both sums taken in one pass, without temporary arrays; the
arithmetic is exactly numpy's: the runs' float64 formulas in the same order, the run sums as
``numpy.add.reduceat`` computes them (the run's first cell plus numpy's pairwise sum of the rest:
8 float32 accumulators over blocks of at most 128 cells, halves rounded down to a multiple of 8
above that), the y moment's float32 products formed as numpy forms them, and the cell totals as
``numpy.bincount`` adds them (in run order, in float64). So the centroids, the commands and every
trace are the same bits with and without it (the tests compare them on random and degenerate
frames, and the finland trace with it forced on against the saved one).

It is used where numba is loaded already (:func:`active`: the safety QP's kernels import it) and
in runs long enough to repay numba's import (:func:`controllers.coverage.prepare_for_run`, whose
threshold :data:`controllers.coverage.IMPORT_MIN_FRAMES` says what was measured); a short run of
the paper's defence alone pays neither numba's import nor a compile. The kernels are cached on
disk (numba's ``cache=True``, ``NUMBA_CACHE_DIR`` if set); a process about to compile them warns
(:func:`warn_if_compiling`).
"""

from __future__ import annotations

import logging
import sys
from typing import Any

import numpy as np

from controllers.safety_jit import in_cache, njit
from controllers.simd_jit import lanes8_products

USE = True
"""False: never use the compiled cells (the tests set it to run numpy's code beside them)."""


def active() -> bool:
    """Whether :func:`controllers.coverage.cell_mass_centroid_unchecked` runs compiled: numba
    loaded already (importing it is not this module's to do), its JIT on, and :data:`USE`."""
    from controllers import safety_jit

    return USE and "numba" in sys.modules and safety_jit.ENABLED


@njit(cache=True, nogil=True)
def _block2(a: np.ndarray, lo: int, n: int, ys: np.ndarray, row0: int
            ) -> tuple[np.float32, np.float32]:
    """numpy's float32 pairwise sums of a block of ``n <= 128`` cells from ``a[lo]``: of the
    cells themselves and of the products ``a[k] · ys[k − row0]`` (one column's cells, the
    products numpy forms before it sums them), in one pass, each in its own accumulators (the
    same bits as two separate sums)."""
    if n < 8:
        res, rey = np.float32(0.0), np.float32(0.0)
        for i in range(lo, lo + n):
            res += a[i]
            rey += a[i] * ys[i - row0]
        return res, rey
    m = n - n % 8  # eight accumulators, one vector lane each (controllers.simd_jit)
    t = lanes8_products(a, lo, m, ys, lo - row0)
    res = ((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]))
    rey = ((t[8] + t[9]) + (t[10] + t[11])) + ((t[12] + t[13]) + (t[14] + t[15]))
    for i in range(lo + m, lo + n):
        res += a[i]
        rey += a[i] * ys[i - row0]
    return res, rey


@njit(cache=True, nogil=True, inline="always")
def _half(n: int) -> int:
    """Where numpy's pairwise sum splits ``n > 128`` cells: ``n / 2`` rounded down to a
    multiple of 8."""
    n2 = n // 2
    return n2 - n2 % 8


@njit(cache=True, nogil=True)
def _pairwise2_walk(a: np.ndarray, lo: int, n: int, ys: np.ndarray, row0: int
                    ) -> tuple[np.float32, np.float32]:
    """:func:`_pairwise2` of any length: numpy recurses; this walks the same tree with an
    explicit stack, adding each pair of halves in the same order (numba's on-disk cache cannot
    safely reload a recursive function: numba/numba#6061, a segfault on the cached load)."""
    if n <= 128:
        return _block2(a, lo, n, ys, row0)
    s_lo = np.empty(64, dtype=np.int64)  # pending ranges; depth <= log2(n / 64) + 1
    s_n = np.empty(64, dtype=np.int64)
    s_st = np.empty(64, dtype=np.int64)  # 0: to split, 1: left half done, 2: both done
    vm = np.empty(64, dtype=np.float32)  # finished sums, left to right
    vy = np.empty(64, dtype=np.float32)
    s_lo[0], s_n[0], s_st[0] = lo, n, 0
    sp, nv = 1, 0
    while sp > 0:
        t = sp - 1
        cn = s_n[t]
        if cn <= 128:
            vm[nv], vy[nv] = _block2(a, s_lo[t], cn, ys, row0)
            nv += 1
            sp -= 1
            continue
        n2 = _half(cn)
        if s_st[t] == 0:
            s_st[t] = 1
            s_lo[sp], s_n[sp], s_st[sp] = s_lo[t], n2, 0
            sp += 1
        elif s_st[t] == 1:
            s_st[t] = 2
            s_lo[sp], s_n[sp], s_st[sp] = s_lo[t] + n2, cn - n2, 0
            sp += 1
        else:
            vm[nv - 2] = vm[nv - 2] + vm[nv - 1]
            vy[nv - 2] = vy[nv - 2] + vy[nv - 1]
            nv -= 1
            sp -= 1
    return vm[0], vy[0]


@njit(cache=True, nogil=True)
def _pairwise2_deep(a: np.ndarray, lo: int, n: int, ys: np.ndarray, row0: int
                    ) -> tuple[np.float32, np.float32]:
    """A half of a half in :func:`_pairwise2`: a block, else the two halves' blocks when both
    fit, else the stack walk."""
    if n <= 128:
        return _block2(a, lo, n, ys, row0)
    n2 = _half(n)
    if n - n2 > 128:
        return _pairwise2_walk(a, lo, n, ys, row0)
    l0, l1 = _block2(a, lo, n2, ys, row0)
    r0, r1 = _block2(a, lo + n2, n - n2, ys, row0)
    return l0 + r0, l1 + r1


@njit(cache=True, nogil=True)
def _pairwise2(a: np.ndarray, lo: int, n: int, ys: np.ndarray, row0: int
               ) -> tuple[np.float32, np.float32]:
    """numpy's float32 pairwise sums of ``a[lo:lo + n]`` and of its products with ``ys``
    (:func:`_block2`): blocks of at most 128 cells, larger runs split in two halves at ``n / 2``
    rounded down to a multiple of 8, the left half's sum plus the right's.

    The first two levels of halving (runs of up to ~520 cells: a grid column) are plain calls,
    without the stack walk's scratch arrays (:func:`_pairwise2_walk` takes deeper trees): the
    same tree, the same additions in the same order."""
    if n <= 128:
        return _block2(a, lo, n, ys, row0)
    n2 = _half(n)
    l0, l1 = _pairwise2_deep(a, lo, n2, ys, row0)
    r0, r1 = _pairwise2_deep(a, lo + n2, n - n2, ys, row0)
    return l0 + r0, l1 + r1


@njit(cache=True, nogil=True)
def _pair_bounds(x: np.ndarray, inv_h: float, t0: float, pi: np.ndarray, pj: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pair (i < j) of :func:`controllers.coverage.column_runs`: the bisector's row index
    ``c0 - c1 x`` (times sign(dy), with the half-row offset), and ``(dx, rhs_c)`` of a level
    pair, as ``flags`` 1: i below j, 2: level (then ``c0, c1 = rhs_c, dx``)."""
    npair = pi.shape[0]
    c0, c1 = np.empty(npair), np.empty(npair)
    flags = np.empty(npair, dtype=np.int64)
    for q in range(npair):
        i, j = pi[q], pj[q]
        dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
        rhs_c = 0.5 * ((x[j, 0] * x[j, 0] + x[j, 1] * x[j, 1])
                       - (x[i, 0] * x[i, 0] + x[i, 1] * x[i, 1]))
        if abs(dy) < 1e-12:
            c0[q], c1[q], flags[q] = rhs_c, dx, 2
            continue
        upq = dy > 0
        sg = 1.0 if upq else -1.0
        inv = sg * inv_h / dy
        c0[q] = rhs_c * inv + sg * t0
        c1[q] = dx * inv
        flags[q] = 1 if upq else 0
    return c0, c1, flags


@njit(cache=True, nogil=True, inline="always")
def _raw(c0: float, c1: float, flag: int, xc: float) -> float:
    """:func:`controllers.coverage.bisector_rows` of a pair at the column ``xc``."""
    return c1 * xc - c0 if flag == 2 else c0 - c1 * xc


@njit(cache=True, nogil=True, inline="always")
def _bound(c0: float, c1: float, flag: int, xc: float, ny: int) -> float:
    """A pair's bound on the rows of the column at ``xc`` (:func:`_pair_bounds`)."""
    if flag == 2:  # level: i keeps the whole column iff dx x <= rhs_c (rounded to 1e-9)
        v = np.rint(_raw(c0, c1, flag, xc) * 1e9) / 1e9
        return float(ny) if v <= 0.0 else 0.0
    t = np.rint(_raw(c0, c1, flag, xc) * 1e9) / 1e9
    if flag == 1:
        t = np.floor(t) * 1.0 + 1.0
    else:
        t = np.floor(t) * -1.0 + 0.0
    return min(max(t, 0.0), float(ny))


@njit(cache=True, nogil=True, inline="always")
def _column(c0: np.ndarray, c1: np.ndarray, flags: np.ndarray, xc: float, ny: int,
            pair_of: np.ndarray, first: np.ndarray, bound: np.ndarray, lo: np.ndarray,
            hi: np.ndarray) -> None:
    """Defender i's rows ``[lo[i], hi[i])`` of the column at ``xc``."""
    n = lo.shape[0]
    for q in range(c0.shape[0]):
        bound[q] = _bound(c0[q], c1[q], flags[q], xc, ny)
    for i in range(n):
        a, b = 0.0, float(ny)
        for k in range(n - 1):
            q = pair_of[i, k]
            if first[i, k] != (flags[q] != 0):  # the bound from the other one is i's lower one
                a = max(a, bound[q])
            else:
                b = min(b, bound[q])
        lo[i] = int(a)
        hi[i] = int(max(a, b))


@njit(cache=True, nogil=True)
def column_runs(x: np.ndarray, xs: np.ndarray, ny: int, inv_h: float, t0: float,
                pi: np.ndarray, pj: np.ndarray, pair_of: np.ndarray, first: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`controllers.coverage.column_runs` for n ≥ 2 defenders (the same operations in the
    same order), as (n, nx) arrays; :func:`cell_sums` forms them a column at a time."""
    n, nx = x.shape[0], xs.shape[0]
    c0, c1, flags = _pair_bounds(x, inv_h, t0, pi, pj)
    lo, hi = np.empty((n, nx), dtype=np.intp), np.empty((n, nx), dtype=np.intp)
    bound = np.empty(pi.shape[0])
    lo_c, hi_c = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp)
    for c in range(nx):
        _column(c0, c1, flags, xs[c], ny, pair_of, first, bound, lo_c, hi_c)
        lo[:, c] = lo_c
        hi[:, c] = hi_c
    return lo, hi


@njit(cache=True, nogil=True)
def bisector_rows(x: np.ndarray, xs: np.ndarray, inv_h: float, t0: float, pi: np.ndarray,
                  pj: np.ndarray) -> np.ndarray:
    """:func:`controllers.coverage.bisector_rows`' ``raw`` (npair, nx), the same bits."""
    c0, c1, flags = _pair_bounds(x, inv_h, t0, pi, pj)
    raw = np.empty((pi.shape[0], xs.shape[0]))
    for q in range(pi.shape[0]):
        for c in range(xs.shape[0]):
            raw[q, c] = _raw(c0[q], c1[q], flags[q], xs[c])
    return raw


@njit(cache=True, nogil=True, inline="always")
def _column_sums(flat: np.ndarray, lo: np.ndarray, hi: np.ndarray, c: int, ny: int,
                 xc: float, ys32: np.ndarray, key: np.ndarray, ends: np.ndarray, expect: int,
                 mass: np.ndarray, mx: np.ndarray, my: np.ndarray) -> int:
    """Adds column c's runs ``[lo[i], hi[i])`` into the cell sums as numpy adds them and
    returns the first cell the next run must start at; -1 when the runs do not tile.

    numpy sorts all runs by (first cell, owner) and all their ends, and checks that the sorted
    starts and ends interleave. A run's start and end lie within its column, so both sorted
    lists are the columns' own sorted lists one after the other: sorting each column's few runs
    and checking them as they come is the same order and the same check."""
    n, row0 = lo.shape[0], c * ny
    m = 0
    for i in range(n):  # insertion sorts of the keys n (first cell) + owner, and of the ends
        if hi[i] > lo[i]:
            kv, ev = (lo[i] + row0) * n + i, hi[i] + row0
            r = m
            while r > 0 and key[r - 1] > kv:
                key[r] = key[r - 1]
                r -= 1
            key[r] = kv
            r = m
            while r > 0 and ends[r - 1] > ev:
                ends[r] = ends[r - 1]
                r -= 1
            ends[r] = ev
            m += 1
    for r in range(m):
        s = key[r] // n
        if s != expect:
            return -1
        expect = ends[r]
        owner = key[r] - s * n
        # numpy.add.reduceat: the run's first cell plus the pairwise sum of the rest
        sm, sy = _pairwise2(flat, s + 1, expect - s - 1, ys32, row0)
        m_run = np.float64(flat[s] + sm)
        mass[owner] += m_run
        mx[owner] += m_run * xc
        my[owner] += np.float64(flat[s] * ys32[s - row0] + sy)
    return expect


@njit(cache=True, nogil=True)
def cell_sums(x: np.ndarray, flat: np.ndarray, xs: np.ndarray, ys32: np.ndarray, ny: int,
              inv_h: float, t0: float, pi: np.ndarray, pj: np.ndarray, pair_of: np.ndarray,
              first: np.ndarray) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
    """The cells' mass and moments as
    :func:`controllers.coverage.cell_mass_centroid_unchecked` sums them, from the column runs
    formed one column at a time: ``(ok, mass, mx, my)``; ok False when the runs do not tile
    the grid (then the caller's rule decides)."""
    n, nx = x.shape[0], xs.shape[0]
    c0, c1, flags = _pair_bounds(x, inv_h, t0, pi, pj)
    bound = np.empty(pi.shape[0])
    lo, hi = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp)
    key, ends = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    mass, mx, my = np.zeros(n), np.zeros(n), np.zeros(n)
    expect = 0  # the next run's first cell
    for c in range(nx):
        _column(c0, c1, flags, xs[c], ny, pair_of, first, bound, lo, hi)
        expect = _column_sums(flat, lo, hi, c, ny, xs[c], ys32, key, ends, expect, mass, mx, my)
        if expect < 0:
            break
    return expect == flat.shape[0], mass, mx, my


@njit(cache=True, nogil=True)
def run_sums(flat: np.ndarray, lo: np.ndarray, hi: np.ndarray, xs: np.ndarray,
             ys32: np.ndarray, ny: int) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`cell_sums` of given (n, nx) runs (the tests hand it runs that do not tile)."""
    n, nx = lo.shape
    key, ends = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    mass, mx, my = np.zeros(n), np.zeros(n), np.zeros(n)
    expect = 0
    for c in range(nx):
        expect = _column_sums(flat, lo[:, c], hi[:, c], c, ny, xs[c], ys32, key, ends, expect,
                              mass, mx, my)
        if expect < 0:
            break
    return expect == flat.shape[0], mass, mx, my


def cached() -> bool:
    """Whether :func:`cell_sums` is in numba's on-disk cache for this source (``cache=True``,
    beside this module or under ``NUMBA_CACHE_DIR``), so a process loads it instead of
    compiling it (~2-3 s)."""
    return in_cache(cell_sums)


_warned = False


def warn_if_compiling() -> None:
    """Warns (logging, once a process) when :func:`cell_sums` is about to be compiled."""
    global _warned
    if not _warned:
        _warned = True
        if not cached():
            logging.getLogger(__name__).warning(
                "compiling the coverage step's cell sums with numba: once per installation, "
                "~3 s; later runs load them from the cache")


def cell_mass_centroid(lay: Any, phi: np.ndarray, x: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`controllers.coverage.cell_mass_centroid_unchecked` compiled, for float32 ``phi``
    and n ≥ 2 defenders; None when the runs do not tile the grid (the caller decides)."""
    from controllers import coverage as cv

    if not _warned:
        warn_if_compiling()

    pre = cv._columns(lay)
    pi, pj, pair_of, first, _ = cv._pairs(len(x))
    ok, mass, mx, my = cell_sums(x, phi.T.reshape(-1), pre.xs, pre.ys32, lay.ny, pre.inv_h,
                                 pre.t0, pi, pj, pair_of, first)
    return cv._finish(lay, x, mass, mx, my) if ok else None
