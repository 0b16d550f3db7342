"""Voronoi cell mass and weighted centroid on the density grid (eqs. 2, 6, 7) and u_nom (eq. 8).

The integrals of eqs. 6-7 become sums over the grid's cells (midpoint rule, cell area ``h**2``):

    mass(C_i) = h^2 sum_{q in C_i} phi(q),    cent(C_i) = sum_{q in C_i} q phi(q) / sum phi(q)

with ``C_i = {q : |q - x_i| <= |q - x_j| for all j}`` (eq. 2); a cell centre equidistant from
several defenders goes to the lowest index. A cell with zero mass (no density in it) has no
centroid: ``cent`` is then the defender's own position, so that ``u_nom = 0``.

Speed: a Voronoi cell is convex (an intersection of half-planes, also with the tie-break), so it
meets each grid column in one run of rows. For column ``x`` the constraint "i is not farther than
j" is ``(y_j - y_i) y <= (|x_j|^2 - |x_i|^2)/2 - (x_j - x_i) x``, one bound on y per pair, computed
once per unordered pair so that neighbouring runs meet exactly and the runs of each column
partition it (checked; a degenerate rounding case falls back to the cell-by-cell rule). With phi
stored column by column, the runs are consecutive segments of one flat array: ``np.add.reduceat``
sums them and ``np.bincount`` adds the runs up per defender. Nothing loops over cells.
"""

from __future__ import annotations

import sys

import numpy as np

from controllers.density import DensityGrid
from controllers.geometry import GridLayout


class _Columns:
    """Per-layout constants (cached)."""

    def __init__(self, lay: GridLayout) -> None:
        self.xs = lay.xs
        self.ys32 = lay.ys.astype(np.float32)  # y of a column's cells
        self.t0 = -lay.y0 / lay.h - 0.5  # row index of y is (y - y0)/h - 0.5
        self.inv_h = 1.0 / lay.h
        self.col_start = np.arange(lay.nx) * lay.ny  # first cell of each column
        self._owners: dict[int, np.ndarray] = {}

    def owners(self, n: int) -> np.ndarray:
        """(n, 1) defender indices, to broadcast over the columns."""
        got = self._owners.get(n)
        if got is None:
            got = self._owners[n] = np.arange(n)[:, None]
        return got


_COLUMNS: dict[GridLayout, _Columns] = {}


def _columns(lay: GridLayout) -> _Columns:
    cols = _COLUMNS.get(lay)
    if cols is None:
        if len(_COLUMNS) > 8:
            _COLUMNS.clear()
        cols = _COLUMNS[lay] = _Columns(lay)
    return cols


_PAIRS: dict[int, tuple[np.ndarray, ...]] = {}


def _pairs(n: int) -> tuple[np.ndarray, ...]:
    """Index tables for n defenders: unordered pairs ``(pi < pj)``; for each defender i and
    each other defender j (in order), the pair's index and whether i is its smaller member; the
    (pairs, n) difference matrix."""
    got = _PAIRS.get(n)
    if got is None:
        pi, pj = np.triu_indices(n, 1)
        index = np.zeros((n, n), dtype=np.intp)
        index[pi, pj] = index[pj, pi] = np.arange(len(pi))
        others = np.array([[j for j in range(n) if j != i] for i in range(n)]).reshape(n, n - 1)
        pair_of = np.take_along_axis(index, others, axis=1)  # (n, n-1)
        first = np.arange(n)[:, None] < others  # i is the pair's smaller index
        diff = np.zeros((len(pi), n))  # diff @ x == x[pj] - x[pi] exactly (one rounding)
        diff[np.arange(len(pi)), pj] = 1.0
        diff[np.arange(len(pi)), pi] = -1.0
        got = _PAIRS[n] = (pi, pj, pair_of, first, diff)
    return got


def bisector_rows(lay: GridLayout, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each pair's bisector crosses each column, before rounding (n >= 2): ``raw``
    (npair, nx) float64, for the pair ``(pi, pj)`` of :func:`_pairs` in row q, the row index
    ``sg t`` (below) and, for a level pair, ``dx x - rhs_c``; ``up`` and ``level`` (npair,)."""
    raw = np.empty((len(x) * (len(x) - 1) // 2, lay.nx))
    up, level = _bisector_rows(lay, x, raw)
    return raw, up, level


def _bisector_rows(lay: GridLayout, x: np.ndarray, out: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    pre = _columns(lay)
    xs = pre.xs
    pi, pj, _, _, diff = _pairs(len(x))
    d = diff @ x
    dx, dy = d[:, 0], d[:, 1]
    s = np.einsum("ij,ij->i", x, x)
    rhs_c = 0.5 * (s[pj] - s[pi])
    level = np.abs(dy) < 1e-12
    # pair (i < j) seen from column x: i not farther than j  <=>  dy y <= rhs_c - dx x.
    # Row index of the bisector t = ((rhs_c - dx x)/dy - y0)/h - 0.5. Ties go to i:
    #   i below j (dy > 0): i's rows r <= t, j's rows r > t: bound #(r <= t) = floor(t) + 1
    #   i above j (dy < 0): i's rows r >= t, j's rows r < t: bound #(r < t) = -floor(-t)
    # i.e. bound = sg floor(sg t) + [sg > 0] with sg = sign(dy), clipped to [0, ny].
    up = dy > 0
    sg = np.where(up, 1.0, -1.0)
    inv = sg * pre.inv_h / np.where(level, 1.0, dy)
    np.subtract((rhs_c * inv + sg * pre.t0)[:, None], (dx * inv)[:, None] * xs, out=out)
    if level.any():  # constraint independent of y: i keeps the whole column iff dx x <= rhs_c
        out[level] = dx[level][:, None] * xs - rhs_c[level][:, None]
    return up, level


def column_bounds(lay: GridLayout, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs' bounds on the rows of each column, for :func:`column_runs` (n >= 2):
    ``ext`` (npair + 2, nx) float64, the bound of pair ``(pi, pj)`` of :func:`_pairs` in row q
    and the column's ends 0 and ny in the last two rows; ``up`` (npair,), whether the bound is
    an upper one for the pair's smaller index (its lower defender, or a level pair)."""
    n, ny = len(x), lay.ny
    npair = n * (n - 1) // 2
    # rows 0..npair-1: the pairs' bounds; the last two rows: the column's ends 0 and ny
    ext = np.empty((npair + 2, lay.nx))
    ext[npair] = 0.0
    ext[npair + 1] = ny
    bound = ext[:npair]
    up, level = _bisector_rows(lay, x, bound)
    sg = np.where(up, 1.0, -1.0)
    any_level = level.any()
    raw_level = bound[level] if any_level else None
    # snap to 1e-9 rows (np.round(bound, 9), spelled out in place): a cell centre on a bisector
    # (a tie) is then seen exactly by every pair, also where three bisectors meet, so the
    # tie-break stays consistent
    bound *= 1e9
    np.rint(bound, out=bound)
    bound /= 1e9
    np.floor(bound, out=bound)
    bound *= sg[:, None]
    bound += up.astype(np.float64)[:, None]
    np.maximum(bound, 0.0, out=bound)
    np.minimum(bound, float(ny), out=bound)
    if raw_level is not None:  # a level pair: i keeps the whole column or none of it
        bound[level] = np.where(np.round(raw_level, 9) <= 0.0, float(ny), 0.0)
        up = up | level  # level pairs act like "i below j" with that bound
    return ext, up


def column_runs(lay: GridLayout, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``[a[i, c], b[i, c])`` of grid column c owned by defender i (eq. 2), (n, nx) each.

    Ties go to the lowest index (cell centres within 1e-9 rows of a bisector count as on it).
    Defenders whose y differ by less than 1e-12 m count as level. The runs of a column partition
    it except, conceivably, where rounding splits a three-way tie near the snapping threshold;
    :func:`cell_mass_centroid` checks and then falls back to the cell-by-cell rule.
    """
    n, ny = len(x), lay.ny
    if n == 1:
        return np.zeros((1, lay.nx), dtype=np.intp), np.full((1, lay.nx), ny, dtype=np.intp)
    _, _, pair_of, first, _ = _pairs(n)
    npair = n * (n - 1) // 2
    ext, up = column_bounds(lay, x)
    # the bound is an upper one for the lower defender of the pair, a lower one for the other
    lower_side = first != up[pair_of]  # (n, n-1): the bound from j is i's lower bound
    # (n-1, n, nx) gathers reduced over their leading axis: one elementwise max / min
    a = ext[np.where(lower_side, pair_of, npair).T].max(axis=0)
    b = ext[np.where(lower_side, npair + 1, pair_of).T].min(axis=0)
    np.maximum(a, b, out=b)
    return a.astype(np.intp), b.astype(np.intp)


def cell_mass_centroid(
    grid: DensityGrid | GridLayout, phi: np.ndarray, defenders: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mass (eq. 6) and centroid (eq. 7) of each defender's Voronoi cell (eq. 2).

    Args:
        grid: the :class:`DensityGrid` (or its :class:`GridLayout`) ``phi`` lives on.
        phi: (ny, nx) density values at the cell centres (row = y), >= 0; column-major storage
            (as :meth:`DensityGrid.phi` returns) avoids a copy.
        defenders: (n, 2) finite defender positions, n >= 1.

    Returns:
        ``mass`` (n,) and ``cent`` (n, 2); ``cent[i] = defenders[i]`` where ``mass[i] == 0``.
    """
    lay = grid.layout if isinstance(grid, DensityGrid) else grid
    x = np.asarray(defenders, dtype=float).reshape(-1, 2)
    n = len(x)
    if n == 0:
        raise ValueError("defenders: shape (0, 2); allowed (n, 2) with n >= 1")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"defenders: non-finite value(s) in {x.tolist()}; allowed finite only")
    if phi.shape != lay.shape:
        raise ValueError(f"phi: shape {phi.shape}; allowed the grid's {lay.shape}")
    return cell_mass_centroid_unchecked(lay, phi, x)


IMPORT_MIN_FRAMES = 4500
"""Runs of at least this many frames import numba for the compiled cell sums
(:func:`prepare_for_run`); shorter ones use them only where numba is loaded already.

Measured (whole processes of the long power play, ``bdc-2022-02-12-switzerland-at-roc-p3-pp3``,
``--no-video --no-metrics``, best of 5 interleaved, load ~1.5 on 2 cores): numba preloaded against
not, +0.42 s at 601 frames (``--duration 20``), +0.30 s at 1801 (``--duration 60``), -0.10 s at
all 5284 frames. So numba costs ~0.49 s once (its import ~0.27 s; its first call ~0.2 s more,
most of it ``scipy.linalg``, which numba imports to look for BLAS) and the compiled sums save
~0.11 ms a frame (``benchmarks/bench_controller.py --parts --numba``: cells 108 µs against
numpy's 157 µs, the whole step 0.22 against 0.30 ms): break-even at ~4400 frames (2.4 minutes
of play at 30 fps). Above the threshold a run gains ~0.1 s per 1000
frames; below it, the numpy path stays the cheaper one."""


def prepare_for_run(frames: int | None) -> bool:
    """Where a run of ``frames`` frames (None: unknown) of the paper step is long enough
    (:data:`IMPORT_MIN_FRAMES`), import numba so :func:`cell_mass_centroid_unchecked` runs
    compiled; warns (logging) when the kernel is not in numba's cache yet. Returns whether the
    compiled path is on. Changes no number: both paths give the same bits."""
    if "numba" not in sys.modules and (frames is None or frames < IMPORT_MIN_FRAMES):
        return False
    try:
        import numba  # noqa: F401  (coverage_jit.active() asks whether it is loaded)

        from controllers import coverage_jit
    except ImportError:  # pragma: no cover - numba is a dependency; a broken install runs numpy
        return False
    if not coverage_jit.active():
        return False
    coverage_jit.warn_if_compiling()
    return True


def cell_mass_centroid_unchecked(
    lay: GridLayout, phi: np.ndarray, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`cell_mass_centroid` for validated input (finite float (n, 2) ``x``, n >= 1).
    Where numba is loaded already it runs compiled, to the same bits
    (:mod:`controllers.coverage_jit`)."""
    if "numba" in sys.modules and len(x) > 1 and phi.dtype == np.float32:
        from controllers import coverage_jit

        if coverage_jit.active():
            got = coverage_jit.cell_mass_centroid(lay, phi, x)
            if got is not None:
                return got
    n, ny = len(x), lay.ny
    pre = _columns(lay)
    flat = phi.T.reshape(-1)  # column-major cells: no copy for DensityGrid.phi output
    if flat.dtype not in (np.float32, np.float64):
        flat = flat.astype(np.float64)

    lo, hi = column_runs(lay, x)
    nonempty = hi > lo
    # column-major cell index of each non-empty run's first and one-past-last cell; the start key
    # packs the owner in (n * start + i): one sort orders the runs and carries their owners
    key = lo + pre.col_start
    key *= n
    key += pre.owners(n)
    key = key[nonempty]
    key.sort()
    ends = (hi + pre.col_start)[nonempty]
    ends.sort()
    starts = key // n
    # the runs tile the grid iff their sorted starts and sorted ends interleave exactly
    if starts[0] != 0 or ends[-1] != flat.size or (starts[1:] != ends[:-1]).any():
        return _cell_by_cell(lay, flat, x)  # runs do not partition the grid: rounding at a tie
    owner = key - starts * n

    m_run = np.add.reduceat(flat, starts).astype(np.float64)
    # q_y phi with y broadcast along each column (a tiled y would be one more grid in cache)
    flat_y = (flat.reshape(lay.nx, ny) * pre.ys32).reshape(-1)
    my_run = np.add.reduceat(flat_y, starts).astype(np.float64)
    mass = np.bincount(owner, m_run, minlength=n)
    mx = np.bincount(owner, m_run * pre.xs[starts // ny], minlength=n)
    my = np.bincount(owner, my_run, minlength=n)
    return _finish(lay, x, mass, mx, my)


def _cell_by_cell(
    lay: GridLayout, flat: np.ndarray, x: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2 applied to every cell (column-major ``flat``): the slow, plain fallback."""
    qx = np.repeat(lay.xs, lay.ny)
    qy = np.tile(lay.ys, lay.nx)
    d2 = (qx[None, :] - x[:, :1]) ** 2 + (qy[None, :] - x[:, 1:]) ** 2
    owner = np.argmin(d2, axis=0)
    w = flat.astype(np.float64)
    n = len(x)
    mass = np.bincount(owner, w, minlength=n)
    mx = np.bincount(owner, w * qx, minlength=n)
    my = np.bincount(owner, w * qy, minlength=n)
    return _finish(lay, x, mass, mx, my)


def _finish(
    lay: GridLayout, x: np.ndarray, mass: np.ndarray, mx: np.ndarray, my: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    cent = x.copy()
    has = mass > 0
    np.divide(mx, mass, out=cent[:, 0], where=has)
    np.divide(my, mass, out=cent[:, 1], where=has)
    return mass * lay.cell_area, cent


def u_nom(x: np.ndarray, cent: np.ndarray, k: float) -> np.ndarray:
    """Eq. 8: the coverage command ``u_nom,i = -k (x_i - cent(C_i))``, (n, 2)."""
    return -k * (np.asarray(x, dtype=float) - np.asarray(cent, dtype=float))
