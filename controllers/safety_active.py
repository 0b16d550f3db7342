"""The safety QP's active-set solve (:mod:`controllers.safety_solve` has the QP and its KKT
conditions): the primal–dual iteration that certifies its own answer, on LAPACK called directly.

The matrices here are tiny (p ≤ 20 variables, a few active rows), so the cost of a solve is the
number of calls, not the arithmetic: ``numpy.linalg.solve`` spends 8–13 µs on argument checks and
error-state handling around a sub-microsecond factorisation, where scipy's LAPACK wrapper takes
1–3 µs; and after the defence's own step (a 300 × 300 grid) every distinct BLAS or LAPACK
routine starts cold. The equality problem of a guess (E rows at ``r = 0``, V soft rows violated)

    min ½‖u − u_nom‖² + Σ_V (w_k s_k + ½ ρ s_k²)  s.t.  A_E u = b_E,  s_V = b_V − A_V u

is therefore solved as one linear system, by one LU factorisation (``dgesv``), in the unknowns
u, the multipliers μ of E and λ_V = w_V + ρ s_V of V:

    u − A_Eᵀ μ − A_Vᵀ λ_V = u_nom,    A_E u = b_E,    A_V u + λ_V / ρ = b_V + w_V / ρ

(eliminating λ_V gives ``(I + ρ A_Vᵀ A_V) u = u_nom + A_Vᵀ (w_V + ρ b_V) + A_Eᵀ μ``, the
stationarity of the QP's KKT conditions). It is regular exactly when the rows of E are
independent; a guess taken from the previous frame is used as it is unless its system is
singular to working precision (then cut by :func:`independent` first, as every later guess is).
A converged point is certified by the KKT conditions, its multipliers bounded by the weights, so
the LU's backward error bounds the stationarity error whatever the conditioning of E.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from controllers import safety_dual, safety_jit

_dpotrf = lapack.dpotrf
_dgesv = lapack.dgesv


class _Singular(Exception):
    """A factorisation found its matrix singular to working precision."""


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


_EYES: dict[tuple[int, int], np.ndarray] = {}


def _eye(N: int, p: int) -> np.ndarray:
    """The (N, N) zero matrix with ones on its first p diagonal entries (Fortran order, cached,
    read-only: copy it)."""
    got = _EYES.get((N, p))
    if got is None:
        got = np.zeros((N, N), order="F")
        got[np.arange(p), np.arange(p)] = 1.0
        got.setflags(write=False)
        if N <= 64:  # the common small systems only (bounded: at most 64 × 64 of them)
            _EYES[(N, p)] = got
    return got


def _equality_step(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
                   E: np.ndarray, V: np.ndarray, check: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, bool]:
    """u and the multipliers μ of the rows E of the module docstring's equality problem, and
    (with ``check``) whether its system could be solved (False: singular to working precision,
    u and μ unusable; without ``check`` a singular system raises :class:`_Singular`)."""
    p = len(un)
    Vi = np.flatnonzero(V)
    e, v = len(E), len(Vi)
    if e + v == 0:
        return un.copy(), np.zeros(0), True
    N = p + e + v
    M = _eye(N, p).copy(order="F")  # LAPACK's own layout: dgesv then works in place
    EV = np.concatenate((E, Vi)) if v else E
    B = A[EV]
    M[p:, :p] = B
    np.negative(B.T, out=M[:p, p:])
    rhs = np.concatenate((un, b[EV]))
    if v:
        M.flat[(p + e) * (N + 1)::N + 1] = 1.0 / rho
        rhs[p + e:] += w[Vi] / rho
    _, _, z, info = _dgesv(M, rhs, overwrite_a=1, overwrite_b=1)
    if info != 0:
        if check:
            return un, np.zeros(e), False
        raise _Singular
    return z[:p], z[p:p + e], True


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
        r[E] = 0.0  # (held by construction; r of E is not read again)
        q = np.where(V, -r, r) if V.any() else r
        over = mu - w[E]  # > tol: a soft row's multiplier beyond its weight (−inf: hard)
        if not (q.max(initial=-np.inf) > tol
                or (len(E) and (mu.min() < -tol or over.max() > tol))):
            Em = np.zeros(K, dtype=bool)
            Em[E] = True
            return u, Em, V
        bad = q > tol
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


def solve(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
          E0: np.ndarray, V0: np.ndarray, max_iter: int = 6, tol: float = 1e-9
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """:func:`active_set` by its compiled kernel (:mod:`controllers.safety_jit`) when numba is
    there, this module's reference otherwise and on the iteration's rare least-squares swap."""
    if safety_jit.ENABLED:
        status, u, E, V = safety_jit.active_set(A, b, w, rho, un, E0, V0, max_iter, tol)
        if status == 0:
            return u, E, V
        if status == 1:
            return None
    return active_set(A, b, w, rho, un, E0, V0, max_iter, tol)


def solve_cold(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
               tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The QP with no guess to start from, by the compiled dual method
    (:mod:`controllers.safety_dual`), its answer certified by the KKT conditions through
    :func:`solve` from its active rows; None without numba or when either step fails (the
    caller then uses piqp)."""
    if not safety_jit.ENABLED:
        return None
    status, _, E, V = safety_dual.solve(A, b, w, rho, un, 48, 400, 1e-10)
    return solve(A, b, w, rho, un, E, V, 6, tol) if status == 0 else None
