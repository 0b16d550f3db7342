"""The safety QP's solvers (:mod:`controllers.safety`): piqp's own API in the hot path, qpsolvers
as the documented alternative path, and the KKT residual that certifies a solution.

The QP over the stacked command ``u ∈ R^p`` (p = 2 × the defenders in the QP) of rows
``A u ≥ b`` (K rows; soft rows with an exact-penalty slack of weight ``w_k`` and quadratic weight
ρ, hard rows with ``w_k = inf``: the speed polygon's edges):

    min_{u, s ≥ 0}  ½‖u − u_nom‖² + Σ_soft (w_k s_k + ½ ρ s_k²)   s.t.  A u + s ≥ b

Eliminating the slacks (``s_k = max(0, r_k)``, ``r_k = b_k − a_k·u``) leaves a strictly convex
piecewise quadratic in u. Its KKT conditions are: ``u = u_nom + Σ_k λ_k a_k`` with, per row,
``r_k < 0 ⇒ λ_k = 0``, ``r_k = 0 ⇒ 0 ≤ λ_k ≤ w_k`` and (soft rows) ``r_k > 0 ⇒ λ_k = w_k + ρ r_k``;
hard rows never have ``r_k > 0``. They are necessary and sufficient (:func:`kkt_residual`).

Why the hot path calls piqp directly: qpsolvers converts and checks the matrices on every call
(0.4–0.6 ms of the 1.5 ms a pile-up frame cost) and its piqp interface does not warm-start, so it
bought nothing here; :func:`solve_piqp` hands scipy.sparse CSC matrices built once per frame
straight to ``piqp.SparseSolver``. ``SafetyParams(solver="qpsolvers:piqp")`` (or any other
solver qpsolvers knows) keeps the qpsolvers path.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp

from controllers import safety_rows as sr
from controllers.cbf import _APOTHEM, _NORMALS
from controllers.safety_active import active_set as active_set  # re-exported
from controllers.safety_active import independent as independent


def kkt_residual(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
                 u: np.ndarray, at_tol: float = 1e-7) -> float:
    """The largest violation of the KKT conditions at ``u`` (0 at the optimum): every multiplier
    is recovered from the rows' residuals, ``λ = w + ρ r`` where ``r > 0``, and those of the rows
    at ``r = 0`` (``|r| ≤ at_tol (1 + max|b|)``) by least squares; the result is the worst of the
    stationarity error, a hard row's violation, and a multiplier outside ``[0, w]`` on a row at
    its bound."""
    r = b - A @ u
    scale = 1.0 + float(np.max(np.abs(b), initial=0.0))
    at = np.abs(r) <= at_tol * scale
    over = (r > 0) & ~at
    if np.any(over & ~np.isfinite(w)):
        return float(np.max(r[over & ~np.isfinite(w)]))
    lam = np.zeros(len(b))
    lam[over] = w[over] + rho * r[over]
    rest = u - un - A[over].T @ lam[over]
    if np.any(at):
        lam[at] = np.linalg.lstsq(A[at].T, rest, rcond=None)[0]
    stat = float(np.max(np.abs(rest - A[at].T @ lam[at]), initial=0.0))
    wa = w[at]
    bound = float(np.max(np.concatenate([-lam[at], lam[at] - wa]), initial=0.0))
    return max(stat, bound)


def member(keys: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``np.isin(keys, ref)`` for int keys, by a sorted search (ref is small)."""
    if len(ref) == 0 or len(keys) == 0:
        return np.zeros(len(keys), dtype=bool)
    s = np.sort(ref)
    pos = np.minimum(np.searchsorted(s, keys), len(s) - 1)
    return s[pos] == keys


def slack_form(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray
               ) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray,
                          np.ndarray]:
    """The QP with explicit slacks ``z = (u, s)`` as ``min ½ zᵀPz + cᵀz, G z ≤ h,
    x_l ≤ z ≤ x_u`` (CSC P and G built from their index arrays): one slack per soft row."""
    soft = np.flatnonzero(np.isfinite(w))
    p, k = len(un), len(soft)
    nv = p + k
    P = sp.csc_matrix((np.concatenate([np.ones(p), np.full(k, rho)]), np.arange(nv),
                       np.arange(nv + 1)), shape=(nv, nv))
    c = np.concatenate([-un, w[soft]])
    col, row = np.nonzero(A.T)  # column-major nonzeros of A
    counts = np.bincount(col, minlength=p)
    indptr = np.concatenate([[0], np.cumsum(counts), counts.sum() + np.arange(1, k + 1)])
    G = sp.csc_matrix((np.concatenate([-A[row, col], -np.ones(k)]),
                       np.concatenate([row, soft]), indptr), shape=(len(b), nv))
    xl = np.concatenate([np.full(p, -np.inf), np.zeros(k)])
    xu = np.full(nv, np.inf)
    return P, c, G, -b, xl, xu


def solve_piqp(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
               eps: float = 1e-9) -> np.ndarray | None:
    """The QP by piqp's own SparseSolver (setup + solve, no conversion layer); None on failure."""
    import piqp

    P, c, G, h, xl, xu = slack_form(A, b, w, rho, un)
    try:
        s = piqp.SparseSolver()
        s.settings.eps_abs = eps
        s.settings.eps_rel = eps
        s.setup(P, c, None, None, G, None, h, xl, xu)
        status = s.solve()
    except Exception:  # any third-party failure -> the caller's documented fallback
        return None
    if status != piqp.PIQP_SOLVED:
        return None
    z = np.asarray(s.result.x, dtype=float)
    return z[:len(un)].copy() if np.all(np.isfinite(z)) else None


def solve_qpsolvers(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
                    solver: str = "piqp") -> np.ndarray | None:
    """The QP through qpsolvers (any solver it knows; the alternative path); None on failure."""
    from qpsolvers import solve_qp

    P, c, G, h, xl, xu = slack_form(A, b, w, rho, un)
    opts: dict[str, Any] = {"eps_abs": 1e-9, "eps_rel": 1e-9} if solver == "piqp" else {}
    try:
        z = solve_qp(P, c, G, h, lb=xl, ub=xu, solver=solver, **opts)
    except Exception:  # any third-party failure -> the caller's documented fallback
        return None
    if z is None or np.shape(z) != (P.shape[0],) or not np.all(np.isfinite(z)):
        return None
    return np.asarray(z[:len(un)], dtype=float)


_POLYGON: dict[int, np.ndarray] = {}


def _polygon(m: int) -> np.ndarray:
    """``−N`` block-diagonal for m defenders (32 m, 2 m), cached."""
    got = _POLYGON.get(m)
    if got is None:
        got = -np.kron(np.eye(m), _NORMALS)
        _POLYGON[m] = got
    return got


def dense_qp(rows: sr.Rows, movers: np.ndarray, weights: np.ndarray, vmax: float,
             edges: list[np.ndarray] | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The QP of the defenders ``movers`` as dense ``A u ≥ b`` over their stacked command, with
    the slack weights ``w`` (``weights`` per :class:`~controllers.safety_rows.Kind`) and each
    row's key (:meth:`Rows.keys`; polygon edges ``−1 − (32 i + e)``): their CBF rows (the movers
    are whole components of the defender–defender rows, so no row links a mover to another
    defender), then each mover's polygon edges ``−N·uᵢ ≥ −vmax cos(π/32)`` (hard, ``w = inf``):
    ``edges[i]`` of the i-th mover, all 32 when ``edges`` is None. ``movers``: distinct
    defender indices in increasing order."""
    m = len(movers)
    ne = len(_NORMALS)
    if edges is None or m == 0:
        pb, pw, pk, poly = _polygon_rows(m, movers, vmax)
    else:
        pick = np.concatenate([ne * i + np.asarray(e, dtype=np.intp)
                               for i, e in enumerate(edges)])
        poly = _polygon(m)[pick]
        pb = np.full(len(poly), -vmax * _APOTHEM)
        pw = np.full(len(poly), np.inf)
        pk = -1 - (ne * movers[pick // ne] + pick % ne)
    sel: np.ndarray | slice = slice(None)
    D = rows.dense
    if D is not None:  # the builder's dense rows: their movers' part
        nt = D.shape[1] // 2
        if m == nt and (m == 0 or movers[-1] - movers[0] == m - 1):  # all move (common)
            cbf = D
        else:
            inm = np.zeros(nt, dtype=bool)
            inm[movers] = True
            sel = np.flatnonzero(inm[rows.i1])
            cbf = D[np.ix_(sel, (2 * movers[:, None] + np.arange(2)).reshape(-1))]
        A = np.empty((len(cbf) + len(poly), 2 * m))
        A[:len(cbf)] = cbf
        A[len(cbf):] = poly
    else:
        A, sel = _scatter(rows, movers, poly)
    b = np.concatenate([rows.b[sel], pb])
    w = np.concatenate([weights[rows.kind[sel]], pw])
    keys = np.concatenate([rows.keys()[sel], pk])
    return A, b, w, keys


def _scatter(rows: sr.Rows, movers: np.ndarray, poly: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray | slice]:
    """The movers' CBF rows of ``rows`` scattered into a dense matrix over their stacked
    command, the polygon rows ``poly`` below them, and the selection of ``rows`` taken."""
    m = len(movers)
    n = 1 + max(int(rows.i1.max(initial=-1)), int(rows.i2.max(initial=-1)),
                int(movers.max(initial=-1)))
    local: np.ndarray | None = None
    sel: np.ndarray | slice = slice(None)
    if m == n and np.array_equal(movers, np.arange(n)):  # all move: as is
        l1, i2, a1, a2 = rows.i1, rows.i2, rows.a1, rows.a2
    else:
        local = np.full(n, -1, dtype=np.intp)
        local[movers] = np.arange(m)
        l1 = local[rows.i1]
        sel = np.flatnonzero(l1 >= 0)
        l1, i2, a1, a2 = l1[sel], rows.i2[sel], rows.a1[sel], rows.a2[sel]
    k = len(l1)
    A = np.zeros((k + len(poly), 2 * m))
    flat = A.reshape(-1)
    base = np.arange(k) * (2 * m) + 2 * l1
    flat[base] = a1[:, 0]
    flat[base + 1] = a1[:, 1]
    two = np.flatnonzero(i2 >= 0)
    if len(two):
        c2 = 2 * (i2[two] if local is None else local[i2[two]])
        base2 = two * (2 * m) + c2
        flat[base2] = a2[two, 0]
        flat[base2 + 1] = a2[two, 1]
    A[k:] = poly
    return A, sel


_POLY_ROWS: dict[tuple[bytes, float], tuple[np.ndarray, ...]] = {}


def _polygon_rows(m: int, movers: np.ndarray, vmax: float) -> tuple[np.ndarray, ...]:
    """All 32 polygon edges of the movers: ``b``, ``w``, keys and ``−N`` block rows, cached."""
    key = (np.asarray(movers, dtype=np.int64).tobytes(), vmax)
    got = _POLY_ROWS.get(key)
    if got is None:
        ne = len(_NORMALS)
        pick = np.arange(ne * m)
        got = (np.full(ne * m, -vmax * _APOTHEM), np.full(ne * m, np.inf),
               -1 - (ne * np.asarray(movers, dtype=np.intp)[pick // ne] + pick % ne),
               _polygon(m))
        for arr in got:
            arr.setflags(write=False)
        if len(_POLY_ROWS) > 4096:
            _POLY_ROWS.clear()
        _POLY_ROWS[key] = got
    return got


def solve_with(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, u0: np.ndarray,
               mode: str) -> np.ndarray | None:
    """The QP by ``SafetyParams.solver`` ``mode``: piqp's own API, or ``qpsolvers:NAME``."""
    if mode == "piqp":
        return solve_piqp(A, b, w, rho, u0)
    return solve_qpsolvers(A, b, w, rho, u0, mode.removeprefix("qpsolvers:"))


def initial_edges(u: np.ndarray, vmax: float) -> np.ndarray:
    """The polygon edges facing a fast nominal command (±2 edges around its direction)."""
    if math.hypot(float(u[0]), float(u[1])) < 0.5 * vmax:
        return np.zeros(0, dtype=np.intp)
    k = int(np.argmax(_NORMALS @ u))
    return np.arange(k - 2, k + 3) % len(_NORMALS)


def generated(qp: Callable[[list[np.ndarray] | None], tuple[np.ndarray, ...]], u0: np.ndarray,
              vmax: float, call: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                                          np.ndarray | None]) -> np.ndarray | None:
    """The QP ``qp(edges)`` (dense rows with the polygon edges ``edges[i]`` of each mover,
    :func:`dense_qp`) solved with the edges added as they are needed: a solution with a subset
    of edges that satisfies all 32 is the solution of the full QP (constraint generation).
    ``u0`` (movers, 2) the nominal commands, ``call(A, b, w, u0)`` the solver
    (:func:`solve_with`); None when the solver failed."""
    cap = vmax * _APOTHEM
    edges = [initial_edges(u, vmax) for u in u0]
    for attempt in range(5):
        if attempt == 4:
            edges = [np.arange(len(_NORMALS))] * len(u0)
        A, b, w, _ = qp(edges)
        z = call(A, b, w, u0.ravel())
        if z is None:
            return None
        u = z.reshape(-1, 2)
        over = (u @ _NORMALS.T) > cap * (1.0 + 1e-9) + 1e-12
        if not over.any() or attempt == 4:
            return u
        for i in np.flatnonzero(over.any(axis=1)).tolist():
            add = np.flatnonzero(over[i])
            edges[i] = np.union1d(edges[i], np.concatenate([add - 1, add, add + 1])
                                  % len(_NORMALS))
    return None  # not reached


def components(n: int, i1: np.ndarray, i2: np.ndarray, seeds: list[int]) -> np.ndarray:
    """The defenders (of n) connected to any of ``seeds`` by the pair rows ``(i1, i2)``
    (``i2 ≥ 0``), in increasing order: a union-find over the rows."""
    two = i2 >= 0
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(i1[two].tolist(), i2[two].tolist(), strict=True):
        ri, rj = root(i), root(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = {root(i) for i in seeds}
    return np.array([i for i in range(n) if root(i) in roots], dtype=np.intp)
