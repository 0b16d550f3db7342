"""One frame of the safety filter in one compiled call: :meth:`controllers.safety.SafetyFilter.
filter`'s common path (:func:`frame`), built from the kernels of :mod:`controllers.safety_jit`
and :mod:`controllers.safety_dual`.

The filter's Python path makes a few dozen numpy calls per frame; each is cheap alone, but after
the defence's own step over its 300 × 300 grid they run with cold caches, and their code in turn
pushes the defence's out (the two slowed each other by about as much as the filter's own work).
Here the whole frame is one call: the screen, the rows, which defenders the QP must move, the QP
over them (the speed polygon's edges first, generated as they are needed as the piqp path does,
then the rows), its warm-started active-set solve, else the dual method from a cold start, the
speed clamp and the rows' slack at the answer. The Python path stays the reference and
takes over whenever this one cannot finish (status :data:`FALLBACK`: the active set's rare
least-squares swap, a QP neither compiled solver certified — piqp then solves it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.cbf import _APOTHEM, _NORMALS
from controllers.safety_builder import _BITS, _I1, _I2, _KEY, _KIND
from controllers.safety_dual import solve as dual_solve
from controllers.safety_jit import (
    _passcut_row,
    active_set,
    finish_rows,
    njit,
    screen,
    squared_rows,
)

SAFE = 0
"""``u_nom`` satisfies every row: returned as it is, no rows built (the screen)."""
HELD = 1
"""The rows are built and ``u_nom`` satisfies them all: returned as it is."""
SOLVED = 2
"""The QP was solved and certified, by the active set warm-started from the previous frame's."""
DUAL = 4
"""The QP was solved by the dual method from a cold start, then certified."""
FALLBACK = 3
"""This path could not finish: the caller runs the reference path on the same frame."""
INVALID = 5
"""A position, velocity or command is not finite (the caller says which)."""


@njit(cache=True, nogil=True)
def _member(keys: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``np.isin(keys, ref)`` for a sorted ``ref``."""
    out = np.zeros(keys.shape[0], dtype=np.bool_)
    if ref.shape[0] == 0:
        return out
    pos = np.searchsorted(ref, keys)
    for i in range(keys.shape[0]):
        out[i] = pos[i] < ref.shape[0] and ref[pos[i]] == keys[i]
    return out


@njit(cache=True, nogil=True)
def _movers(bits: np.ndarray, i2: np.ndarray, bad: np.ndarray, fast: np.ndarray) -> np.ndarray:
    """:meth:`SafetyFilter._qp_set`: the defenders of every connected component (linked by the
    defender–defender rows) holding a violated row or an over-fast command, as a mask."""
    n = fast.shape[0]
    held = 0
    for r in range(bits.shape[0]):
        if bad[r]:
            held |= bits[r]
    for i in range(n):
        if fast[i]:
            held |= 1 << i
    grown = True
    while grown:
        grown = False
        for r in range(bits.shape[0]):
            if i2[r] >= 0 and (bits[r] & held) != 0 and (bits[r] & ~held) != 0:
                held |= bits[r]
                grown = True
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        out[i] = (held >> i) & 1 == 1
    return out


@njit(cache=True, nogil=True)
def _initial_edges(um: np.ndarray, idx: np.ndarray, poly: np.ndarray, vmax: float,
                   warm_e: np.ndarray) -> np.ndarray:
    """(movers, 32) mask of the polygon edges a QP starts with: ±2 edges around a fast nominal
    command's direction (at least half the speed limit) and the edges active in the previous
    frame (their keys ``−1 − (32 i + e)`` among ``warm_e``)."""
    nm, ne = idx.shape[0], poly.shape[0]
    edges = np.zeros((nm, ne), dtype=np.bool_)
    for t in range(nm):
        ux, uy = um[2 * t], um[2 * t + 1]
        if math.hypot(ux, uy) >= 0.5 * vmax:
            best, kbest = -np.inf, 0
            for e in range(ne):
                v = poly[e, 0] * ux + poly[e, 1] * uy
                if v > best:
                    best, kbest = v, e
            for dk in range(-2, 3):
                edges[t, (kbest + dk) % ne] = True
    for key in warm_e:
        if key < 0:
            code = -1 - key
            for t in range(nm):
                if idx[t] == code // ne:
                    edges[t, code % ne] = True
    return edges


@njit(cache=True, nogil=True)
def _add_edges(uq: np.ndarray, poly: np.ndarray, cap: float, edges: np.ndarray) -> bool:
    """Add to ``edges`` every polygon edge the movers' commands ``uq`` break (with both its
    neighbours); False when every edge holds."""
    nm, ne = edges.shape
    added = False
    for t in range(nm):
        for e in range(ne):
            if poly[e, 0] * uq[2 * t] + poly[e, 1] * uq[2 * t + 1] > cap * (1.0 + 1e-9) + 1e-12:
                for dk in range(-1, 2):
                    edges[t, (e + dk) % ne] = True
                added = True
    return added


@njit(cache=True, nogil=True)
def _assemble(kc: np.ndarray, keep: np.ndarray, a1: np.ndarray, a2: np.ndarray,
              bk: np.ndarray, o: int, target: np.ndarray, weights: np.ndarray,
              mov: np.ndarray, idx: np.ndarray, edges: np.ndarray, poly: np.ndarray,
              cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The movers' QP as dense ``A u ≥ b`` over their stacked command with slack weights and
    row keys: the chosen polygon edges ``−N·uᵢ ≥ −cap`` (hard), then the movers' rows (whole
    components, so no row links a mover to another defender)."""
    n, nm, ne = mov.shape[0], idx.shape[0], poly.shape[0]
    local = np.full(n, -1, dtype=np.intp)
    for t in range(nm):
        local[idx[t]] = t
    sel = np.flatnonzero(mov[kc[:, _I1]])
    P = int(edges.sum())
    K = P + sel.shape[0]
    A = np.zeros((K, 2 * nm))
    bq = np.empty(K)
    w = np.empty(K)
    keys = np.empty(K, dtype=np.int64)
    row = 0
    for t in range(nm):
        for e in range(ne):
            if edges[t, e]:
                A[row, 2 * t] = -poly[e, 0]
                A[row, 2 * t + 1] = -poly[e, 1]
                bq[row] = -cap
                w[row] = np.inf
                keys[row] = -1 - (ne * idx[t] + e)
                row += 1
    for s in range(sel.shape[0]):
        j = sel[s]
        for c in range(2):
            A[row, 2 * local[kc[j, _I1]] + c] = a1[j, c]
            if kc[j, _I2] >= 0:
                A[row, 2 * local[kc[j, _I2]] + c] = a2[j, c]
        bq[row] = bk[j]
        w[row] = weights[kc[j, _KIND]]
        key = kc[j, _KEY]
        if keep[j] >= o:  # a pass-cut row: its key names its receiver
            key += target[kc[j, _I1]] + 1
        keys[row] = key
        row += 1
    return A, bq, w, keys


@njit(cache=True, nogil=True)
def frame(x: np.ndarray, att: np.ndarray, vel: np.ndarray, target: np.ndarray, holder: int,
          un: np.ndarray, after_qp: bool,
          # the screen (SafetyFilter.already_safe)
          normals: np.ndarray, offsets: np.ndarray, seg_a: np.ndarray, seg_e: np.ndarray,
          seg_inv: np.ndarray, cb: float, seg_clear: float, gap_d: float, gap_a: float,
          gains: np.ndarray,
          # the rows (RowBuilder.rows and its layout)
          board_map: np.ndarray, board_off: np.ndarray, seg_p: np.ndarray, seg_ab: np.ndarray,
          seg_tmap: np.ndarray, seg_toff: np.ndarray, cols: np.ndarray, i1: np.ndarray,
          i2: np.ndarray, i2d: np.ndarray, tag: np.ndarray, g2: np.ndarray, coef: np.ndarray,
          neg_gain: np.ndarray, scale: np.ndarray, div: np.ndarray, thr: np.ndarray,
          sign2: np.ndarray, b: np.ndarray, a: np.ndarray, n_board: int, n_seg: int,
          n_pair: int, pc: np.ndarray,
          # the QP
          weights: np.ndarray, poly: np.ndarray, vmax: float, apothem: float, rho: float,
          tol: float, warm_e: np.ndarray, warm_v: np.ndarray) -> Any:
    """One frame (module docstring). Returns ``(status, u, keep, a1, a2, bk, D, npc, r,
    movers, warm_e, warm_v, slack_max, slack_rows)``: the status (:data:`SAFE` …
    :data:`FALLBACK`), the command, the rows kept (as :func:`~controllers.safety_jit.finish_rows`
    returns them), ``r`` the rows' ``b − a·u`` at u (their slack where positive; at ``u_nom``
    unless solved), the movers' mask, the new warm start's sorted keys (unchanged unless
    solved) and, per row kind, the solved frame's largest slack and its rows needing more than
    ``tol`` (zeros unless solved)."""
    n = x.shape[0]
    z2 = np.zeros((0, 2))
    zi = np.zeros(0, dtype=np.intp)
    zb = np.zeros(n, dtype=np.bool_)
    nk = np.zeros(weights.shape[0])  # (no slack counted: not a solved frame)
    nc = np.zeros(weights.shape[0], dtype=np.int64)
    if not (np.isfinite(x).all() and np.isfinite(att).all() and np.isfinite(vel).all()
            and np.isfinite(un).all()):
        return (INVALID, un.copy(), zi, z2, z2, np.zeros(0), np.zeros((0, 2 * n)), 0,
                np.zeros(0), zb, warm_e, warm_v, nk, nc)
    fast = np.zeros(n, dtype=np.bool_)
    any_fast = False
    for i in range(n):
        fast[i] = math.hypot(un[i, 0], un[i, 1]) > vmax * (1.0 + 1e-12)
        any_fast = any_fast or fast[i]
    if not after_qp and not any_fast and screen(
            x, un, att, vel, normals, offsets, seg_a, seg_e, seg_inv, cb, seg_clear, gap_d,
            gap_a, gains[0], gains[1], gains[2], tol):
        ok = True
        if holder >= 0:
            for di in range(n):
                ai = target[di]
                if ai >= 0:
                    usable, ax, ay, bh = _passcut_row(
                        x[di, 0], x[di, 1], att[ai, 0], att[ai, 1], vel[ai, 0], vel[ai, 1],
                        att[holder, 0], att[holder, 1], vel[holder, 0], vel[holder, 1],
                        pc[0], pc[1], pc[2], pc[3], pc[4])
                    if usable and bh - (ax * un[di, 0] + ay * un[di, 1]) > tol:
                        ok = False
        if ok:
            return (SAFE, un.copy(), zi, z2, z2, np.zeros(0), np.zeros((0, 2 * n)), 0,
                    np.zeros(0), zb, warm_e, warm_v, nk, nc)
    squared_rows(x, att, vel, board_map, board_off, seg_p, seg_ab, seg_tmap, seg_toff, i1, i2,
                 tag, g2, coef, neg_gain, scale, div, b, a, n_board, n_seg, n_pair)
    o = i1.shape[0] - n
    keep, a1, a2, bk, D, npc = finish_rows(x, att, vel, target, holder, pc, b, a, thr, sign2,
                                           i1, i2d, o)
    u0 = un.reshape(-1)
    r = bk - np.dot(D, u0)
    bad = r > tol
    if not any_fast and not bad.any():
        return HELD, un.copy(), keep, a1, a2, bk, D, npc, r, zb, warm_e, warm_v, nk, nc
    kc = cols[keep]
    mov = _movers(kc[:, _BITS], kc[:, _I2], bad, fast)
    idx = np.flatnonzero(mov)
    nm = idx.shape[0]
    # the QP over the movers, the speed polygon's edges generated as they are needed
    um = np.empty(2 * nm)
    for t in range(nm):
        um[2 * t] = un[idx[t], 0]
        um[2 * t + 1] = un[idx[t], 1]
    edges = _initial_edges(um, idx, poly, vmax, warm_e)
    dual = False
    fallback = True  # until a certified answer meets every edge
    for attempt in range(5):
        if attempt == 4:
            edges[:] = True
        A, bq, w, keys = _assemble(kc, keep, a1, a2, bk, o, target, weights, mov, idx, edges,
                                   poly, vmax * apothem)
        E0 = _member(keys, warm_e)
        V0 = _member(keys, warm_v)
        status = 1
        if E0.any() or V0.any():
            status, uq, E, V = active_set(A, bq, w, rho, um, E0, V0, 6, 1e-9)
            if status == 2:  # the least-squares swap: the reference path's
                break
        if status != 0:
            st, _, E1, V1 = dual_solve(A, bq, w, rho, um, 48, 400, 1e-10)
            if st != 0:
                break
            status, uq, E, V = active_set(A, bq, w, rho, um, E1, V1, 6, 1e-9)
            if status != 0:
                break
            dual = True
        # every edge must hold: a solution with a subset of them that meets all 32 is the
        # solution of the whole QP (constraint generation)
        warm_e, warm_v = np.sort(keys[E]), np.sort(keys[V])
        if not _add_edges(uq, poly, vmax * apothem, edges):
            fallback = False
            break
    if fallback:
        return (FALLBACK, un.copy(), keep, a1, a2, bk, D, npc, r, mov, warm_e, warm_v, nk, nc)
    u = un.copy()
    for t in range(nm):
        u[idx[t], 0] = uq[2 * t]
        u[idx[t], 1] = uq[2 * t + 1]
    for i in range(n):  # the solver's tolerance only
        sp = math.hypot(u[i, 0], u[i, 1])
        if sp > vmax:
            u[i, 0] *= vmax / sp
            u[i, 1] *= vmax / sp
    r = bk - np.dot(D, u.reshape(-1))
    # the slack counters (SafetyFilter._count_slack): per row kind the largest slack, and the
    # rows that needed more than tol
    smax, count = np.zeros(nk.shape[0]), np.zeros(nk.shape[0], dtype=np.int64)
    for j in range(r.shape[0]):
        if r[j] > 0.0:
            kind = kc[j, _KIND]
            smax[kind] = max(smax[kind], r[j])
            count[kind] += r[j] > tol
    return (DUAL if dual else SOLVED, u, keep, a1, a2, bk, D, npc, r, mov, warm_e, warm_v, smax,
            count)


def filter_frame(f: Any, x: np.ndarray, att: np.ndarray, vel: np.ndarray, holder: int | None,
                 un: np.ndarray, tgt: np.ndarray) -> Any:
    """:meth:`controllers.safety.SafetyFilter.filter` of the filter ``f`` for this frame by
    :func:`frame`, its counters and warm start updated as the reference path updates them;
    None (nothing changed) when the frame needs the reference path. Raises ValueError, naming
    the input, when one is not finite."""
    from controllers.safety_types import SafetyResult

    bld = f._builder
    n = len(x)
    if n >= 63:  # the rows' defender bit masks are int64 (the reference path has no limit)
        check_finite(x, att, vel, un)
        return None
    L = bld._layout(n, len(att))
    sp = f.safety
    r2 = 2 * sp.radius
    we, wv = f._warm
    out = frame(
        x, att, vel, tgt, -1 if holder is None else int(holder), un, f._after_qp,
        f.normals, f._offsets, f._seg_a, f._seg_e, f._seg_inv, sp.radius + sp.margin_boards,
        f._seg_clear, r2 + sp.margin_defenders, r2 + sp.margin_attackers, f._gains,
        bld.board_map, bld.board_off, bld._seg_p, bld._seg_ab, bld._seg_tmap, bld._seg_toff,
        L.cols, L.i1, L.i2, L.i2d, L.tag, L.g2, L.coef, L.neg_gain, L.scale, L.div, L.thr,
        L.sign2, L.bbuf, L.abuf, L.n_board, L.n_seg, L.n_pair, bld._pc_arr,
        f._weights, _NORMALS, f.params.vmax, _APOTHEM, sp.slack_quadratic, sp.tol, we, wv)
    status, u, keep, a1, a2, bk, D, npc, r, mov, we, wv, smax, count = out
    if status == INVALID:
        check_finite(x, att, vel, un)  # (raises, naming the input)
    if status in (INVALID, FALLBACK):
        return None
    st = f.stats
    st.frames += 1
    none = np.zeros(0, dtype=np.intp)
    if status == SAFE:
        return SafetyResult(u, False, False, None, np.zeros(0), none)
    rows = bld._pack(L, keep, a1, a2, bk, D, npc, tgt, n)
    slack = np.maximum(0.0, r)
    if status == HELD:
        f._after_qp = False
        return SafetyResult(u, False, False, rows, slack, none)
    st.solves += 1
    f._after_qp = True
    if status == DUAL:
        st.dual += 1
    else:
        st.active_set += 1
    f._warm = (we, wv)
    for kind, (top, k) in enumerate(zip(smax.tolist(), count.tolist(), strict=True)):
        if top > st.slack_max[kind]:
            st.slack_max[kind] = top
        st.slack_rows[kind] += k
    return SafetyResult(u, True, False, rows, slack, np.flatnonzero(mov))


def check_finite(x: np.ndarray, att: np.ndarray, vel: np.ndarray, un: np.ndarray) -> None:
    """Raise ValueError naming the first of the filter's inputs with a non-finite value."""
    for name, arr in (("defender positions", x), ("attacker positions", att),
                      ("attacker velocities", vel), ("u_nom", un)):
        bad = np.argwhere(~np.isfinite(np.asarray(arr, dtype=float)))
        if len(bad):
            row = int(bad[0][0])
            raise ValueError(f"SafetyFilter.filter: {name} row {row} is "
                             f"{np.asarray(arr)[row].tolist()}; allowed finite numbers only")
