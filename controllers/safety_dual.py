"""The safety QP from a cold start: Goldfarb and Idnani's dual active-set method, compiled.

A frame whose QP has no previous frame's active rows to start from (the first frame of a
pile-up) used to go to piqp: an interior-point solve of the QP with one slack variable per soft
row, ~1 ms. The dual method (D. Goldfarb and A. Idnani, "A numerically stable dual method for
solving strictly convex quadratic programs", Math. Programming 27, 1983; the algorithm of
quadprog) suits this QP: its unconstrained optimum ``u = u_nom`` is known, and it adds only the
constraints that are violated, one at a time, each step keeping the multipliers of the active
set non-negative and raising the dual objective, so it terminates (finitely, no cycling in exact
arithmetic) at the optimum or proves infeasibility.

The QP of :mod:`controllers.safety_solve`, in the variables ``z = (u, s)``:

    min ½‖u‖² − u_nomᵀu + Σ_soft (½ ρ s_k² + w_k s_k)
    s.t. a_k·u + s_k ≥ b_k and s_k ≥ 0 (soft rows),  a_k·u ≥ b_k (hard rows)

``G = diag(1, …, 1, ρ, …)`` is diagonal, so ``J = L⁻ᵀ`` starts diagonal. A soft row's slack joins
the variables only when the row is first added: it enters at ``s_k = 0`` with its bound active and
multiplier ``w_k`` (the gradient of the cost in ``s_k`` there), which keeps the iterate optimal
for the active set with non-negative multipliers, as the method requires; a bound whose
multiplier reaches zero is dropped like any other constraint (the row then uses its slack, the
exact-penalty regime). The implementation follows the method's standard form (J and the upper
triangular R updated by Givens rotations on adding and dropping a constraint).

The result is returned as the active rows ``E`` and the soft rows using slack ``V``, for
:func:`controllers.safety_jit.active_set` to certify by the KKT conditions (or correct);
the filter falls back to piqp when this fails.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.safety_jit import njit


@njit(cache=True, nogil=True)
def _add(J: np.ndarray, R: np.ndarray, d: np.ndarray, q: int, nv: int) -> bool:
    """Append the constraint with ``d = Jᵀ n`` to the factorisation (q active before): Givens
    rotations zero ``d[q+1:nv]`` (applied to J's columns), ``R[:q+1, q] = d[:q+1]``; False
    when the new normal depends on the active ones."""
    for j in range(nv - 1, q, -1):
        cc, ss = d[j - 1], d[j]
        h = math.hypot(cc, ss)
        if h == 0.0:
            continue
        d[j] = 0.0
        ss /= h
        cc /= h
        if cc < 0.0:
            cc, ss = -cc, -ss
            d[j - 1] = -h
        else:
            d[j - 1] = h
        xny = ss / (1.0 + cc)
        for k in range(nv):
            t1, t2 = J[k, j - 1], J[k, j]
            J[k, j - 1] = t1 * cc + t2 * ss
            J[k, j] = xny * (t1 + J[k, j - 1]) - t2
    for i in range(q + 1):
        R[i, q] = d[i]
    return abs(d[q]) > 1e-12


@njit(cache=True, nogil=True)
def _drop(J: np.ndarray, R: np.ndarray, act: np.ndarray, mult: np.ndarray, at: int, q: int,
          nv: int) -> None:
    """Remove active constraint ``at`` (of q) and restore R's triangle by Givens rotations."""
    for j in range(at, q - 1):
        act[j] = act[j + 1]
        mult[j] = mult[j + 1]
        for k in range(q):
            R[k, j] = R[k, j + 1]
    for k in range(q):
        R[k, q - 1] = 0.0
    q -= 1
    for j in range(at, q):
        cc, ss = R[j, j], R[j + 1, j]
        h = math.hypot(cc, ss)
        if h == 0.0:
            continue
        cc /= h
        ss /= h
        R[j + 1, j] = 0.0
        if cc < 0.0:
            R[j, j] = -h
            cc, ss = -cc, -ss
        else:
            R[j, j] = h
        xny = ss / (1.0 + cc)
        for k in range(j + 1, q):
            t1, t2 = R[j, k], R[j + 1, k]
            R[j, k] = t1 * cc + t2 * ss
            R[j + 1, k] = xny * (t1 + R[j, k]) - t2
        for k in range(nv):
            t1, t2 = J[k, j], J[k, j + 1]
            J[k, j] = t1 * cc + t2 * ss
            J[k, j + 1] = xny * (J[k, j] + t1) - t2


@njit(cache=True, nogil=True)
def _normal(A: np.ndarray, slot: np.ndarray, cid: int, K: int, p: int, nv: int,
            out: np.ndarray) -> None:
    """The normal of constraint ``cid`` over the current variables: row ``cid < K`` is
    ``(a_k, +1 at its slack)``, ``K + k`` the bound ``s_k ≥ 0``."""
    out[:nv] = 0.0
    if cid < K:
        out[:p] = A[cid]
        if slot[cid] >= 0:
            out[slot[cid]] = 1.0
    else:
        out[slot[cid - K]] = 1.0


@njit(cache=True, nogil=True)
def _value(A: np.ndarray, b: np.ndarray, slot: np.ndarray, z: np.ndarray, cid: int, K: int,
           p: int) -> float:
    """Constraint ``cid``'s value at z (≥ 0 when it holds)."""
    if cid >= K:
        return z[slot[cid - K]]
    v = -b[cid]
    for j in range(p):
        v += A[cid, j] * z[j]
    if slot[cid] >= 0:
        v += z[slot[cid]]
    return v


@njit(cache=True, nogil=True)
def solve(A: np.ndarray, b: np.ndarray, w: np.ndarray, rho: float, un: np.ndarray,
          max_slacks: int, max_iter: int, tol: float
          ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """The QP of the module docstring: ``(status, u, E, V)``, status 0 solved (E the active
    rows, V the soft rows with slack > 0, as masks over A's rows), 1 not solved (more than
    ``max_slacks`` soft rows needed a slack, ``max_iter`` steps, a dependent hard row set or
    an infeasible one: the caller's fallback decides). ``tol`` [m/s]: a constraint violated
    by less counts as held. Pass every argument: numba's dispatch of omitted defaults costs
    ~50 µs a call."""
    K, p = A.shape
    nmax = p + max_slacks
    z = np.zeros(nmax)
    z[:p] = un
    J = np.zeros((nmax, nmax))
    for i in range(p):
        J[i, i] = 1.0
    R = np.zeros((nmax, nmax))
    act = np.empty(nmax, dtype=np.intp)
    mult = np.zeros(nmax)
    r = np.zeros(nmax)
    d = np.zeros(nmax)
    npv = np.zeros(nmax)
    zdir = np.zeros(nmax)
    slot = np.full(K, -1, dtype=np.intp)
    active = np.zeros(2 * K, dtype=np.bool_)
    soft = np.isfinite(w)
    nv, q = p, 0
    inv_sr = 1.0 / math.sqrt(rho)
    for _ in range(max_iter):
        # step 1: the most violated constraint (rows, then the bounds of the slacks in use)
        worst, cid = -tol, -1
        vals = np.dot(A, z[:p])  # one BLAS product: a per-row loop costs ~10x more
        for k in range(K):
            if not active[k]:
                v = vals[k] - b[k]
                if slot[k] >= 0:
                    v += z[slot[k]]
                if v < worst:
                    worst, cid = v, k
            if slot[k] >= 0 and not active[K + k] and z[slot[k]] < worst:
                worst, cid = z[slot[k]], K + k
        if cid < 0:  # every constraint holds: the optimum
            E = np.zeros(K, dtype=np.bool_)
            V = np.zeros(K, dtype=np.bool_)
            for k in range(K):
                E[k] = active[k] and not (slot[k] >= 0 and z[slot[k]] > tol)
                V[k] = slot[k] >= 0 and z[slot[k]] > tol
            return 0, z[:p].copy(), E, V
        if cid < K and soft[cid] and slot[cid] < 0:
            # the row's slack joins at 0 with its bound active, multiplier w (module docstring)
            if nv == nmax:
                return 1, un.copy(), active[:K].copy(), active[:K].copy()
            slot[cid] = nv
            J[nv, nv] = inv_sr
            nv += 1
            d[:nv] = J[slot[cid], :nv]
            if not _add(J, R, d, q, nv):
                return 1, un.copy(), active[:K].copy(), active[:K].copy()
            act[q], mult[q] = K + cid, w[cid]
            active[K + cid] = True
            q += 1
        _normal(A, slot, cid, K, p, nv, npv)
        added = 0.0  # the new constraint's multiplier
        while True:  # step 2: move towards satisfying cid, dropping blocking constraints
            for i in range(nv):
                s = 0.0
                for k in range(nv):
                    s += J[k, i] * npv[k]
                d[i] = s
            for k in range(nv):
                s = 0.0
                for i in range(q, nv):
                    s += J[k, i] * d[i]
                zdir[k] = s
            for i in range(q - 1, -1, -1):  # R r = d[:q]
                s = d[i]
                for j in range(i + 1, q):
                    s -= R[i, j] * r[j]
                r[i] = s / R[i, i]
            t1, drop = np.inf, -1
            for j in range(q):
                if r[j] > 0.0 and mult[j] / r[j] < t1:
                    t1, drop = mult[j] / r[j], j
            zn = 0.0
            for k in range(nv):
                zn += zdir[k] * npv[k]
            val = _value(A, b, slot, z, cid, K, p)
            t2 = -val / zn if zn > 1e-14 else np.inf
            t = min(t1, t2)
            if t == np.inf:  # no step can satisfy cid: infeasible
                return 1, un.copy(), active[:K].copy(), active[:K].copy()
            if t2 < np.inf:
                for k in range(nv):
                    z[k] += t * zdir[k]
            for j in range(q):
                mult[j] -= t * r[j]
            added += t
            if t2 <= t1:  # full step: cid joins the active set
                if not _add(J, R, d, q, nv):
                    return 1, un.copy(), active[:K].copy(), active[:K].copy()
                act[q], mult[q] = cid, added
                active[cid] = True
                q += 1
                break
            active[act[drop]] = False  # partial step: that constraint's multiplier reached 0
            _drop(J, R, act, mult, drop, q, nv)
            q -= 1
    return 1, un.copy(), active[:K].copy(), active[:K].copy()
