"""The safety QP's active-set solve (:mod:`controllers.safety_solve` has the QP and its KKT
conditions): the primal–dual iteration that certifies its own answer, on LAPACK's small dense
routines called directly.

The matrices here are tiny (p ≤ 20 variables, a few active rows), so the cost of a solve is the
calls, not the arithmetic: ``numpy.linalg.solve`` and ``cholesky`` spend 8–13 µs each on argument
checks and error-state handling around a sub-microsecond factorisation, where scipy's LAPACK
wrappers (``dpotrf``, ``dpotrs``, ``dposv``) take 1–2 µs. The maths is the same: the equality
problem of a guess (E rows at ``r = 0``, V soft rows violated) is

    min ½ uᵀ H u − gᵀ u  s.t.  A_E u = b_E,   H = I + ρ A_Vᵀ A_V,  g = u_nom + A_Vᵀ (w_V + ρ b_V)

solved by its range-space form: ``X = H⁻¹ [A_Eᵀ g]`` (one Cholesky of H, one solve with
|E| + 1 right-hand sides), ``(A_E X_A) μ = b_E − A_E X_g`` (a Cholesky of the |E| × |E| Schur
complement, symmetric positive definite because the rows of E are independent) and
``u = X_g + X_A μ``. A Cholesky that fails (a Schur complement singular to working precision)
falls back to LU; one that fails too ends the solve (None: the caller's piqp path).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

_dpotrf = lapack.dpotrf
_dpotrs = lapack.dpotrs
_dposv = lapack.dposv
_dgesv = lapack.dgesv


class _Singular(Exception):
    """A factorisation found its matrix singular to working precision."""


def _spd_solve(M: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``M⁻¹ rhs`` for a symmetric positive definite M (Cholesky; LU when that fails)."""
    _, x, info = _dposv(M, rhs)
    if info == 0:
        return x
    _, _, x, info = _dgesv(M, rhs)
    if info != 0:
        raise _Singular
    return x


def independent(A: np.ndarray, order: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """The rows ``order`` of A, in that priority order, each kept when its distance to the span
    of the rows kept before it exceeds ``tol`` times its norm (Gram–Schmidt; at most p rows)."""
    p = A.shape[1]
    if 0 < len(order) <= p:  # shortcut: the Gram matrix's Cholesky diagonal is the residuals'
        R = A[order]          # norms; far above the threshold, every row is kept either way
        G = R @ R.T
        c, info = _dpotrf(G, lower=1)
        if info == 0 and bool(np.all(np.diagonal(c) > 1e-4 * np.sqrt(np.maximum(
                1.0, np.diagonal(G))))):
            return np.asarray(order, dtype=np.intp)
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


def _equality_step(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
                   E: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """u and the multipliers μ of the rows E of the module docstring's equality problem."""
    if V.any():
        AV = A[V]
        H = AV.T @ AV
        H *= rho
        H.flat[::len(un) + 1] += 1.0
        g = un + AV.T @ (w[V] + rho * b[V])
        L, info = _dpotrf(H, lower=1)
        if info != 0:
            raise _Singular
        if len(E) == 0:
            x, info = _dpotrs(L, g, lower=1)
            return x, np.zeros(0)
        AE = A[E]
        rhs = np.empty((len(un), len(E) + 1))
        rhs[:, :-1] = AE.T
        rhs[:, -1] = g
        X, info = _dpotrs(L, rhs, lower=1)
        XA, xg = X[:, :-1], X[:, -1]
        mu = _spd_solve(AE @ XA, b[E] - AE @ xg)
        return xg + XA @ mu, mu
    if len(E) == 0:
        return un.copy(), np.zeros(0)
    AE = A[E]  # H = I: the same steps without the factorisation of H
    mu = _spd_solve(AE @ AE.T, b[E] - AE @ un)
    return un + AE.T @ mu, mu


def active_set(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
               E0: np.ndarray, V0: np.ndarray, max_iter: int = 6, tol: float = 1e-9
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The QP's solution by primal–dual active-set iterations from the guess ``E0`` (rows at
    ``r = 0``) and ``V0`` (soft rows violated), bool (K,) masks, typically the previous frame's:
    ``(u, E, V)`` once every KKT condition of :mod:`controllers.safety_solve` holds within
    ``tol`` (then u *is* the optimum), None when ``max_iter`` iterations did not get there.

    Each iteration solves the equality-constrained problem of the guess in closed form, then
    moves out of E the rows with a negative multiplier, from E to V the soft rows whose
    multiplier exceeds their weight, back to E the V rows now satisfied, and into E the other
    violated rows; E is cut to independent rows, those kept from before first."""
    K = len(b)
    soft = np.isfinite(w)
    V = V0 & soft
    Em = np.zeros(K, dtype=bool)
    Em[independent(A, np.flatnonzero(E0 & ~V))] = True
    for _ in range(max_iter):
        E = np.flatnonzero(Em)
        try:
            u, mu = _equality_step(A, b, w, rho, un, E, V)
        except _Singular:
            return None
        r = b - A @ u
        # the KKT conditions: E's multipliers in [0, w], V rows violated, the others held
        neg = mu < -tol
        big = (mu > w[E] + tol) & soft[E]
        fresh = r > tol
        fresh[E] = False
        fresh &= ~V
        back = V & (r < -tol)
        if not (neg.any() or big.any() or fresh.any() or back.any()):
            return u, Em, V
        V = (V & ~back)
        V[E[big]] = True
        new = fresh | back
        kept = E[~neg & ~big]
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
            ratio = np.where(pos, mu[~neg & ~big] / np.where(pos, t, 1.0), np.inf)
            Em[kept[int(np.argmin(ratio))]] = False
            Em[c] = True
    return None
