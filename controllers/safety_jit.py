"""Compiled kernels of the safety filter's hot path (numba), the same algorithms as their numpy
references: :func:`screen` is :meth:`controllers.safety.SafetyFilter.already_safe`,
:func:`active_set` is :func:`controllers.safety_active.active_set` and :func:`squared_rows`
the numeric core of :meth:`controllers.safety_builder.RowBuilder.rows`.

Why: a frame of the safety QP is a few hundred tiny array operations (5 defenders, a few dozen
rows, 10 unknowns), each a numpy call of 1–3 µs, and after the defence's own step over a
300 × 300 grid they all start with cold caches. Compiled, the whole screen, the rows and the
active-set solve take a few microseconds. The results are those of the references up to the
rounding of the same formulas evaluated in another order (the tests compare them), and the
active set's answer is certified by the same KKT conditions, so either gives the QP's optimum.

numba is a dependency of the package; where it cannot be imported (or with numba's own
``NUMBA_DISABLE_JIT=1``) :data:`ENABLED` is False and the filter uses the numpy references,
which stay the documented definition (tests set it False to run them). The kernels are compiled
on first use and cached on disk beside this module (numba's ``cache=True``), so later processes
load them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _plain(*args: Any, **kwargs: Any) -> Any:
    """``njit``'s stand-in without numba: the kernels stay plain (unused) Python."""
    return (lambda f: f) if not args or not callable(args[0]) else args[0]


try:  # pragma: no cover - exercised by whichever environment runs the suite
    import numba
    njit: Any = numba.njit
    ENABLED = not getattr(numba.config, "DISABLE_JIT", False)
except ImportError:  # pragma: no cover
    njit = _plain
    ENABLED = False


def in_cache(kernel: Any) -> bool:
    """Whether numba's on-disk cache (``cache=True``: beside the kernel's module or under
    ``NUMBA_CACHE_DIR``) holds the compiled ``kernel`` for its source as it is, so a process
    loads it instead of compiling it; True without numba's JIT (nothing to compile). Every
    compiled module asks this (its ``cached()``, or :func:`warn_compiling`) to warn before a
    first compilation."""
    if not ENABLED:
        return True
    try:  # numba's own cache index, keyed by the source file's stamp
        return bool(kernel._cache._cache_file._load_index())
    except Exception:  # another numba layout: assume cached rather than warn wrongly
        return True


def warn_compiling(kernel: Any, logger: str, message: str) -> None:
    """Log ``message`` as a warning of ``logger`` when numba is about to compile ``kernel``
    (:func:`in_cache` says its cache holds none): the kernels' ``warn_if_compiling``."""
    if not in_cache(kernel):
        import logging

        logging.getLogger(logger).warning(message)


# ------------------------------------------------------------------------- the screen
@njit(cache=True, nogil=True)
def screen(x: np.ndarray, un: np.ndarray, att: np.ndarray, vel: np.ndarray,
           normals: np.ndarray, offsets: np.ndarray, seg_a: np.ndarray, seg_e: np.ndarray,
           seg_inv: np.ndarray, cb: float, seg_clear: float, gap_d: float, gap_a: float,
           alpha: float, alpha_d: float, alpha_a: float, tol: float) -> bool:
    """:meth:`SafetyFilter.already_safe`: every board, goal-frame, defender and attacker row
    holds at ``un`` (``ḣ + α h ≥ −tol·N``, N the row's coefficient norm)."""
    n, K, m, S = x.shape[0], normals.shape[0], att.shape[0], seg_a.shape[0]
    for i in range(n):
        x0, x1, u0, u1 = x[i, 0], x[i, 1], un[i, 0], un[i, 1]
        for k in range(K):
            nx, ny = normals[k, 0], normals[k, 1]
            if (cb - (x0 * nx + x1 * ny) + offsets[k]) * alpha - (u0 * nx + u1 * ny) > tol:
                return False
        for j in range(n):
            if j == i:
                continue
            dx, dy = x0 - x[j, 0], x1 - x[j, 1]
            d2 = dx * dx + dy * dy
            rate = 2.0 * (dx * (u0 - un[j, 0]) + dy * (u1 - un[j, 1]))
            rate += alpha_d * (d2 - gap_d * gap_d)
            if -rate > (tol * 2.0 * math.sqrt(2.0)) * math.sqrt(d2):
                return False
        for j in range(m):
            dx, dy = x0 - att[j, 0], x1 - att[j, 1]
            d2 = dx * dx + dy * dy
            rate = 2.0 * (dx * (u0 - vel[j, 0]) + dy * (u1 - vel[j, 1]))
            rate += alpha_a * (d2 - gap_a * gap_a)
            if -rate > (2.0 * tol) * math.sqrt(d2):
                return False
        for s in range(S):
            t = ((x0 - seg_a[s, 0]) * seg_e[s, 0] + (x1 - seg_a[s, 1]) * seg_e[s, 1]) * seg_inv[s]
            t = min(max(t, 0.0), 1.0)
            dx = x0 - (seg_a[s, 0] + t * seg_e[s, 0])
            dy = x1 - (seg_a[s, 1] + t * seg_e[s, 1])
            d2 = dx * dx + dy * dy
            rate = 2.0 * (dx * u0 + dy * u1)
            rate += alpha * (d2 - seg_clear * seg_clear)
            if -rate > (2.0 * tol) * math.sqrt(d2):
                return False
    return True


# ------------------------------------------------------------------------- the rows
@njit(cache=True, nogil=True)
def squared_rows(x: np.ndarray, att: np.ndarray, vel: np.ndarray, board_map: np.ndarray,
                 board_off: np.ndarray, seg_p: np.ndarray, seg_ab: np.ndarray,
                 seg_tmap: np.ndarray, seg_toff: np.ndarray, i1: np.ndarray, i2: np.ndarray,
                 tag: np.ndarray, g2: np.ndarray, coef: np.ndarray, neg_gain: np.ndarray,
                 scale: np.ndarray, div: np.ndarray, b: np.ndarray, a: np.ndarray,
                 n_board: int, n_seg: int, n_pair: int) -> None:
    """The board and squared-distance rows of :meth:`RowBuilder.rows` written into ``b`` and
    ``a`` (a1) of the layout's candidate rows (the pass-cut slots are the caller's): boards
    ``b = x·(−α n) + α (o + gap)``; goal frames, defender pairs and attackers
    ``b = (d − gap²/d)(−α / scale)`` (attackers plus ``e·v``), ``a1 = e / div`` with ``e`` the
    unit difference ((1, 0) when coincident, the distance then floored at 1e-12)."""
    n, K = x.shape[0], board_off.shape[0]
    for i in range(n):
        for k in range(K):
            b[i * K + k] = x[i, 0] * board_map[0, k] + x[i, 1] * board_map[1, k] + board_off[k]
    o = n_board
    npt = n_seg + n_pair + (i1.shape[0] - n_board - n_seg - n_pair - n)
    for r in range(npt):
        row = o + r
        p = i1[row]
        if r < n_seg:
            s = tag[row]
            t = x[p, 0] * seg_tmap[0, s] + x[p, 1] * seg_tmap[1, s] - seg_toff[s]
            t = min(max(t, 0.0), 1.0)
            dx = x[p, 0] - seg_p[s, 0] - t * seg_ab[s, 0]
            dy = x[p, 1] - seg_p[s, 1] - t * seg_ab[s, 1]
        elif r < n_seg + n_pair:
            q = i2[row]
            dx, dy = x[p, 0] - x[q, 0], x[p, 1] - x[q, 1]
        else:
            q = tag[row]
            dx, dy = x[p, 0] - att[q, 0], x[p, 1] - att[q, 1]
        dist = math.hypot(dx, dy)
        if dist >= 1e-12:
            bv = (dist - g2[r] / dist) * coef[r]
            dd = dist * div[r]
            ex, ey = dx / dd, dy / dd
        else:
            if dist == 0.0:
                ex, ey = 1.0, 0.0
            else:
                ex, ey = dx / dist, dy / dist
            bv = (dist * dist - g2[r]) * neg_gain[r] / (scale[r] * max(dist, 1e-12))
            ex /= div[r]
            ey /= div[r]
        if r >= n_seg + n_pair:
            q = tag[row]
            bv += ex * vel[q, 0] + ey * vel[q, 1]
        b[row] = bv
        a[row, 0] = ex
        a[row, 1] = ey


@njit(cache=True, nogil=True)
def _passcut_row(px: float, py: float, x1: float, y1: float, v1x: float, v1y: float,
                 x2: float, y2: float, v2x: float, v2y: float, d: float, gamma: float,
                 b2: float, ib2: float, thr: float) -> tuple[bool, float, float, float]:
    """:func:`controllers.safety_builder.passcut_row` (the same operations in the same order):
    ``(usable, âx, ây, b̂)``."""
    dx, dy = x2 - x1, y2 - y1
    length = math.hypot(dx, dy)
    if length > 0.0:
        c, s = dx / length, dy / length
    else:
        c, s = 1.0, 0.0
    floored = not length > d
    if floored:
        length = d
    rx, ry = px - 0.5 * (x1 + x2), py - 0.5 * (y1 + y2)
    al, be = c * rx + s * ry, -s * rx + c * ry
    a2 = 0.25 * length * length
    h = 1.0 - al * al / a2 - be * be / b2
    prx = c * al / a2 - s * be / b2
    pry = s * al / a2 + c * be / b2
    if floored:
        gx = gy = 0.0
    else:
        kn = 2.0 * al * be / length * (ib2 - 1.0 / a2)
        ke = al * al / (a2 * 0.5 * length)
        gx, gy = -s * kn + c * ke, c * kn + s * ke
    ax, ay = -2.0 * prx, -2.0 * pry
    big_b = (-gamma * h - ((prx - gx) * v1x + (pry - gy) * v1y)
             - ((prx + gx) * v2x + (pry + gy) * v2y))
    norm = math.hypot(ax, ay)
    if not norm > thr:
        return False, 0.0, 0.0, 0.0
    return True, ax / norm, ay / norm, big_b / norm


@njit(cache=True, nogil=True)
def finish_rows(x: np.ndarray, att: np.ndarray, vel: np.ndarray, target: np.ndarray,
                holder: int, pc: np.ndarray, b: np.ndarray, a: np.ndarray, thr: np.ndarray,
                sign2: np.ndarray, i1: np.ndarray, i2d: np.ndarray, o: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The rest of :meth:`RowBuilder.rows` after :func:`squared_rows`: the pass-cut slots
    (``pc`` = d, γ, b², 1/b², the usable threshold; ``holder`` −1: none), the kept rows
    (``b > thr``) and their a1, a2 = sign2·a1, b and dense (k, 2n) matrix over the stacked
    command: ``(keep, a1, a2, b, dense, pass-cut rows kept)``."""
    n = x.shape[0]
    for di in range(n):
        b[o + di] = -np.inf
        ai = target[di]
        if holder >= 0 and ai >= 0:
            ok, ax, ay, bh = _passcut_row(
                x[di, 0], x[di, 1], att[ai, 0], att[ai, 1], vel[ai, 0], vel[ai, 1],
                att[holder, 0], att[holder, 1], vel[holder, 0], vel[holder, 1], pc[0], pc[1],
                pc[2], pc[3], pc[4])
            if ok:
                a[o + di, 0], a[o + di, 1], b[o + di] = ax, ay, bh
    keep = np.flatnonzero(b > thr)
    k = keep.shape[0]
    a1 = np.empty((k, 2))
    a2 = np.empty((k, 2))
    bk = np.empty(k)
    D = np.zeros((k, 2 * n))
    npc = 0
    for r in range(k):
        j = keep[r]
        npc += j >= o
        bk[r] = b[j]
        for c in range(2):
            a1[r, c] = a[j, c]
            a2[r, c] = a[j, c] * sign2[j]
            D[r, 2 * i1[j] + c] = a1[r, c]
            if i2d[j] < n:
                D[r, 2 * i2d[j] + c] = a2[r, c]
    return keep, a1, a2, bk, D, npc


# ------------------------------------------------------------------------- the active set
@njit(cache=True, nogil=True)
def _lu_solve(M: np.ndarray, z: np.ndarray) -> bool:
    """Solve ``M z = rhs`` in place (z holds rhs on entry) by LU with partial pivoting, as
    LAPACK's ``dgesv``; False when a pivot is exactly zero (``dgesv``'s ``info > 0``)."""
    N = M.shape[0]
    for k in range(N):
        piv, best = k, abs(M[k, k])
        for i in range(k + 1, N):
            v = abs(M[i, k])
            if v > best:
                piv, best = i, v
        if best == 0.0:
            return False
        if piv != k:
            for j in range(N):
                M[k, j], M[piv, j] = M[piv, j], M[k, j]
            z[k], z[piv] = z[piv], z[k]
        inv = 1.0 / M[k, k]
        for i in range(k + 1, N):
            f = M[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, N):
                    M[i, j] -= f * M[k, j]
                z[i] -= f * z[k]
    for k in range(N - 1, -1, -1):
        s = z[k]
        for j in range(k + 1, N):
            s -= M[k, j] * z[j]
        z[k] = s / M[k, k]
    return True


@njit(cache=True, nogil=True)
def _equality_step(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
                   E: np.ndarray, Vi: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """:func:`controllers.safety_active._equality_step`: u, the multipliers of E, solvable."""
    p, e, v = un.shape[0], E.shape[0], Vi.shape[0]
    if e + v == 0:
        return un.copy(), np.zeros(0), True
    N = p + e + v
    M = np.zeros((N, N))
    z = np.empty(N)
    for i in range(p):
        M[i, i] = 1.0
        z[i] = un[i]
    for r in range(e + v):
        k = E[r] if r < e else Vi[r - e]
        for j in range(p):
            M[p + r, j] = A[k, j]
            M[j, p + r] = -A[k, j]
        z[p + r] = b[k]
        if r >= e:
            M[p + r, p + r] = 1.0 / rho
            z[p + r] += w[k] / rho
    if not _lu_solve(M, z):
        return un.copy(), np.zeros(e), False
    return z[:p].copy(), z[p:p + e].copy(), True


@njit(cache=True, nogil=True)
def independent(A: np.ndarray, order: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    """:func:`controllers.safety_active.independent`: the rows ``order`` of A, in that order,
    each kept when its distance to the span of those kept before exceeds ``tol`` × its norm."""
    p, k = A.shape[1], order.shape[0]
    if 0 < k <= p:  # the Gram matrix's Cholesky diagonal: far above the threshold, keep all
        G = np.empty((k, k))
        for i in range(k):
            for j in range(k):
                s = 0.0
                for c in range(p):
                    s += A[order[i], c] * A[order[j], c]
                G[i, j] = s
        L = np.zeros((k, k))
        ok = True
        for j in range(k):
            s = G[j, j]
            for c in range(j):
                s -= L[j, c] * L[j, c]
            if not s > 0.0:
                ok = False
                break
            L[j, j] = math.sqrt(s)
            for i in range(j + 1, k):
                t = G[i, j]
                for c in range(j):
                    t -= L[i, c] * L[j, c]
                L[i, j] = t / L[j, j]
        if ok:
            gmax, dmin, each = 0.0, np.inf, True
            for j in range(k):
                gmax = max(gmax, G[j, j])
                dmin = min(dmin, L[j, j])
                if not L[j, j] > 1e-4 * math.sqrt(max(1.0, G[j, j])):
                    each = False
            if dmin > 1e-4 * math.sqrt(max(1.0, gmax)) or each:
                return order.copy()
    basis = np.empty((p, p))
    kept = np.empty(min(k, p), dtype=np.intp)
    nb = 0
    res = np.empty(p)
    for jj in range(k):
        j = order[jj]
        an = 0.0
        for c in range(p):
            res[c] = A[j, c]
            an += A[j, c] * A[j, c]
        for q in range(nb):
            dot = 0.0
            for c in range(p):
                dot += basis[q, c] * A[j, c]
            for c in range(p):
                res[c] -= basis[q, c] * dot
        nr = 0.0
        for c in range(p):
            nr += res[c] * res[c]
        nr = math.sqrt(nr)
        if nr > tol * max(1.0, math.sqrt(an)):
            for c in range(p):
                basis[nb, c] = res[c] / nr
            kept[nb] = j
            nb += 1
            if nb == p:
                break
    return kept[:nb].copy()


@njit(cache=True, nogil=True)
def active_set(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
               E0: np.ndarray, V0: np.ndarray, max_iter: int, tol: float
               ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`controllers.safety_active.active_set` from the masks ``E0``, ``V0``:
    ``(status, u, E mask, V mask)`` with status 0 converged (the KKT conditions hold within
    ``tol``), 1 not converged or singular (the reference returns None), 2 the iteration needs
    the reference's least-squares swap step (the caller then runs the reference)."""
    K = b.shape[0]
    soft = np.isfinite(w)
    V = V0 & soft
    E = np.flatnonzero(E0 & ~V)
    for it in range(max_iter):
        u, mu, ok = _equality_step(A, b, w, rho, un, E, np.flatnonzero(V))
        if not ok:
            if it > 0:
                return 1, un, E0, V0  # a later guess is independent: the reference raises
            E = independent(A, E)
            u, mu, ok = _equality_step(A, b, w, rho, un, E, np.flatnonzero(V))
            if not ok:
                return 1, un, E0, V0
        r = b - A @ u
        for je in E:
            r[je] = 0.0
        qmax = -np.inf
        bad = np.zeros(K, dtype=np.bool_)
        for j in range(K):
            q = float(-r[j] if V[j] else r[j])
            if q > qmax:
                qmax = q
            bad[j] = q > tol
        e = E.shape[0]
        neg = np.zeros(e, dtype=np.bool_)
        big = np.zeros(e, dtype=np.bool_)
        worst = False
        for t in range(e):
            neg[t] = mu[t] < -tol
            big[t] = mu[t] - w[E[t]] > tol
            worst = worst or neg[t] or big[t]
        if not (qmax > tol or worst):
            Em = np.zeros(K, dtype=np.bool_)
            for je in E:
                Em[je] = True
            return 0, u, Em, V
        back = V & bad
        V = V & ~back
        nk = 0
        kept = np.empty(e, dtype=np.intp)
        for t in range(e):
            if big[t]:
                V[E[t]] = True
            if not neg[t] and not big[t]:
                kept[nk] = E[t]
                nk += 1
        new = np.flatnonzero(bad)
        cand = new[np.argsort(-r[new], kind="mergesort")]
        chosen = independent(A, np.concatenate((kept[:nk], cand)))
        if not (neg.any() or big.any() or back.any()) and chosen.shape[0] == nk:
            return 2, un, E0, V0
        E = np.unique(chosen)
    return 1, un, E0, V0
