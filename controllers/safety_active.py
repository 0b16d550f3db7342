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
        if info == 0:
            d, g = np.diagonal(c), np.diagonal(G)
            if float(d.min()) > 1e-4 * math.sqrt(max(1.0, float(g.max()))) or bool(
                    np.all(d > 1e-4 * np.sqrt(np.maximum(1.0, g)))):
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


def _schur_solve(AE: np.ndarray, S: np.ndarray, rhs: np.ndarray, check: bool
                 ) -> tuple[np.ndarray, bool]:
    """μ = S⁻¹ rhs for the Schur complement ``S = A_E H⁻¹ A_Eᵀ`` and, with ``check``, whether
    its Cholesky pivots show E as independent as :func:`independent`'s shortcut asks (False:
    not shown, μ then unusable). Sound: pivot k of S is row k's distance to the span of the
    rows before it in the metric of H⁻¹ ⪯ I, at most its Euclidean distance, the pivot of the
    Gram matrix that :func:`independent` tests; and the threshold here, with the Frobenius
    norm of A_E, is at least the one there."""
    if not check:
        return _spd_solve(S, rhs), True
    c, info = _dpotrf(S, lower=1)
    if info != 0 or not float(np.diagonal(c).min()) > 1e-4 * math.sqrt(max(
            1.0, float(np.vdot(AE, AE)))):
        return rhs, False
    return _dpotrs(c, rhs, lower=1)[0], True


def _equality_step(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
                   E: np.ndarray, V: np.ndarray, check: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, bool]:
    """u and the multipliers μ of the rows E of the module docstring's equality problem, and
    (with ``check``) whether E is shown independent (:func:`_schur_solve`; False: u, μ
    unusable)."""
    p = len(un)
    if V.any():
        AV = A[V]
        H = AV.T @ AV
        if rho != 1.0:
            H *= rho
        H.flat[::p + 1] += 1.0
        g = un + AV.T @ (w[V] + rho * b[V])
        L, info = _dpotrf(H, lower=1)
        if info != 0:
            raise _Singular
        if len(E) == 0:
            return _dpotrs(L, g, lower=1)[0], np.zeros(0), True
        AE = A[E]
        XA = _dpotrs(L, AE.T, lower=1)[0]
        xg = _dpotrs(L, g, lower=1)[0]
        mu, ok = _schur_solve(AE, AE @ XA, b[E] - AE @ xg, check)
        return xg + XA @ mu, mu, ok
    if len(E) == 0:
        return un.copy(), np.zeros(0), True
    AE = A[E]  # H = I: the same steps without the factorisation of H
    mu, ok = _schur_solve(AE, AE @ AE.T, b[E] - AE @ un, check)
    return un + AE.T @ mu, mu, ok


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
    E = np.flatnonzero(E0 & ~V)
    for it in range(max_iter):
        try:
            # the guess's rows, independent (the step's own pivots show it, or independent())
            u, mu, ok = _equality_step(A, b, w, rho, un, E, V, check=it == 0)
            if not ok:
                E = independent(A, E)
                u, mu, _ = _equality_step(A, b, w, rho, un, E, V)
        except _Singular:
            return None
        r = b - A @ u
        # the KKT conditions: E's multipliers in [0, w] (w = inf on hard rows), the V rows
        # violated, every other row held; q > tol flags a V row satisfied or another violated
        q = np.where(V, -r, r)
        q[E] = 0.0
        bad = q > tol
        over = mu - w[E]  # > tol: a soft row's multiplier beyond its weight (−inf: hard)
        if not (bad.any() or (len(E) and (mu.min() < -tol or over.max() > tol))):
            Em = np.zeros(K, dtype=bool)
            Em[E] = True
            return u, Em, V
        neg, big = mu < -tol, over > tol
        back = V & bad
        V = V & ~back
        V[E[big]] = True
        kept = E[~neg & ~big]
        new = np.flatnonzero(bad)  # the violated rows and the V rows now satisfied
        cand = new[np.argsort(-r[new], kind="stable")]
        chosen = independent(A, np.concatenate([kept, cand]))
        if not (neg.any() or big.any() or back.any()) and len(chosen) == len(kept):
            # every violated row depends on E: swap the most violated one in for the row of E
            # whose multiplier reaches zero first as its own grows (Goldfarb–Idnani's step)
            c = int(cand[0])
            t = np.linalg.lstsq(A[kept].T, A[c], rcond=None)[0]
            pos = t > 1e-12
            if not pos.any():
                return None
            ratio = np.where(pos, mu[~neg & ~big] / np.where(pos, t, 1.0), np.inf)
            out = kept[int(np.argmin(ratio))]
            chosen = np.append(chosen[chosen != out], c)
        E = np.unique(chosen)
    return None
