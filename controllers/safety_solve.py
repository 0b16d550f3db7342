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
from typing import Any

import numpy as np
import scipy.sparse as sp

from controllers import safety_rows as sr
from controllers.cbf import _APOTHEM, _NORMALS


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


def independent(A: np.ndarray, order: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """The rows ``order`` of A, in that priority order, each kept when its distance to the span
    of the rows kept before it exceeds ``tol`` times its norm (Gram–Schmidt; at most p rows)."""
    p = A.shape[1]
    if 0 < len(order) <= p:  # shortcut: the Gram matrix's Cholesky diagonal is the residuals'
        R = A[order]          # norms; far above the threshold, every row is kept either way
        try:
            d = np.diag(np.linalg.cholesky(R @ R.T))
            if bool(np.all(d > 1e-4 * np.maximum(1.0, np.sqrt(np.einsum("kj,kj->k", R, R))))):
                return np.asarray(order, dtype=np.intp)
        except np.linalg.LinAlgError:
            pass
    basis = np.empty((p, p))
    kept: list[int] = []
    nb = 0
    for j in order.tolist():
        a = A[j]
        if nb:
            bk = basis[:nb]
            res = a - bk.T @ (bk @ a)
        else:
            res = a
        nr = math.sqrt(float(res @ res))
        if nr > tol * max(1.0, math.sqrt(float(a @ a))):
            basis[nb] = res / nr
            nb += 1
            kept.append(j)
            if nb == p:
                break
    return np.array(kept, dtype=np.intp)


def member(keys: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``np.isin(keys, ref)`` for int keys, by a sorted search (ref is small)."""
    if len(ref) == 0 or len(keys) == 0:
        return np.zeros(len(keys), dtype=bool)
    s = np.sort(ref)
    pos = np.minimum(np.searchsorted(s, keys), len(s) - 1)
    return s[pos] == keys


def active_set(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
               E0: np.ndarray, V0: np.ndarray, max_iter: int = 6, tol: float = 1e-9
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The QP's solution by primal–dual active-set iterations from the guess ``E0`` (rows at
    ``r = 0``) and ``V0`` (soft rows violated), bool (K,) masks, typically the previous frame's:
    ``(u, E, V)`` once every KKT condition of the module docstring holds within ``tol`` (then u
    *is* the optimum), None when ``max_iter`` iterations did not get there.

    Each iteration solves the equality-constrained problem of the guess in closed form, then
    moves out of E the rows with a negative multiplier, from E to V the soft rows whose
    multiplier exceeds their weight, back to E the V rows now satisfied, and into E the other
    violated rows; E is cut to independent rows, those kept from before first."""
    p, K = len(un), len(b)
    soft = np.isfinite(w)
    V = V0 & soft
    Em = np.zeros(K, dtype=bool)
    Em[independent(A, np.flatnonzero(E0 & ~V))] = True
    eye = np.eye(p)
    for _ in range(max_iter):
        if V.any():
            AV = A[V]
            H = eye + rho * (AV.T @ AV)
            g = un + AV.T @ (w[V] + rho * b[V])
        else:
            H, g = eye, un
        E = np.flatnonzero(Em)
        try:
            if len(E):
                AE = A[E]
                if V.any():
                    L = np.linalg.cholesky(H)
                    Y = np.linalg.solve(L, np.column_stack([AE.T, g]))  # L⁻¹ [Aᴱᵀ g]
                    LA, Lg = Y[:, :-1], Y[:, -1]
                    mu = np.linalg.solve(LA.T @ LA, b[E] - LA.T @ Lg)
                    u = np.linalg.solve(L.T, Lg + LA @ mu)
                else:  # H = I = L: the same steps without the factorisation
                    mu = np.linalg.solve(AE @ AE.T, b[E] - AE @ g)
                    u = g + AE.T @ mu
            else:
                mu = np.zeros(0)
                u = np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            return None
        r = b - A @ u
        muf = np.zeros(K)
        muf[E] = mu
        neg = Em & (muf < -tol)
        big = Em & soft & (muf > w + tol)
        fresh = ~Em & ~V & (r > tol)
        back = V & (r < -tol)
        if not (neg.any() or big.any() or fresh.any() or back.any()):
            return u, Em, V
        V = (V & ~back) | big
        new = fresh | back
        kept = np.flatnonzero(Em & ~neg & ~big)
        cand = np.flatnonzero(new)[np.argsort(-r[new], kind="stable")]
        chosen = independent(A, np.concatenate([kept, cand]))
        Em = np.zeros(K, dtype=bool)
        Em[chosen] = True
        if not (neg.any() or big.any() or back.any()) and len(chosen) == len(kept):
            # every violated row depends on E: swap the most violated one in for the row of E
            # whose multiplier reaches zero first as its own grows (Goldfarb–Idnani's step)
            c = int(cand[0])
            t = np.linalg.lstsq(A[kept].T, A[c], rcond=None)[0]
            pos = t > 1e-12
            if not pos.any():
                return None
            ratio = np.where(pos, muf[kept] / np.where(pos, t, 1.0), np.inf)
            Em[kept[int(np.argmin(ratio))]] = False
            Em[c] = True
    return None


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
    ``edges[i]`` of the i-th mover, all 32 when ``edges`` is None."""
    m = len(movers)
    n = 1 + max(int(rows.i1.max(initial=-1)), int(rows.i2.max(initial=-1)),
                int(movers.max(initial=-1)))
    ne = len(_NORMALS)
    local: np.ndarray | None = None
    sel: np.ndarray | slice = slice(None)
    if m == n and np.array_equal(movers, np.arange(n)):  # all move (the common case): as is
        l1, i2, a1, a2 = rows.i1, rows.i2, rows.a1, rows.a2
    else:
        local = np.full(n, -1, dtype=np.intp)
        local[movers] = np.arange(m)
        l1 = local[rows.i1]
        sel = np.flatnonzero(l1 >= 0)
        l1, i2, a1, a2 = l1[sel], rows.i2[sel], rows.a1[sel], rows.a2[sel]
    k = len(l1)
    if edges is None or m == 0:
        pb, pw, pk, poly = _polygon_rows(m, movers, vmax)
    else:
        pick = np.concatenate([ne * i + np.asarray(e, dtype=np.intp)
                               for i, e in enumerate(edges)])
        poly = _polygon(m)[pick]
        pb = np.full(len(poly), -vmax * _APOTHEM)
        pw = np.full(len(poly), np.inf)
        pk = -1 - (ne * movers[pick // ne] + pick % ne)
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
    b = np.concatenate([rows.b[sel], pb])
    w = np.concatenate([weights[rows.kind[sel]], pw])
    keys = np.concatenate([rows.keys()[sel], pk])
    return A, b, w, keys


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
