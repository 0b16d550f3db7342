"""The safety QP's rows of one frame in one pass (:class:`RowBuilder`, the filter's hot path).

The same rows, in the same order and with the same identities, as
:func:`controllers.safety_rows.all_rows` over the row families (:func:`~controllers.safety_rows.
board_rows`, ``segment_rows``, ``defender_rows``, ``attacker_rows``, ``passcut_rows``), each
coefficient equal to rounding (the same formulas, a few rearranged into fewer array operations:
the cost of a frame is the number of numpy calls, not their size). What does not change between
frames
is computed once per team size: the boards' normals and offsets, the segments' data, the layout
of the squared-distance rows (the goal frames, the defender pairs and the attackers are one block,
one numpy pass; each row dropped by its family's exact test), the rows' identities (keys), and the
scatter pattern of the dense matrix ``Rows.dense`` over the stacked command, which the filter then
uses for every row product (``Rows.lhs``) and the QP (:func:`controllers.safety_solve.dense_qp`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers import cbf, safety_jit
from controllers.safety_rows import Kind, Rows


def _key(kind: np.ndarray | int, i1: np.ndarray, i2: np.ndarray | int,
         tag: np.ndarray | int) -> np.ndarray:
    """:meth:`Rows.keys` of rows given by their columns."""
    return ((np.asarray(kind, dtype=np.int64) * 1024 + i1) * 1024 + i2 + 1) * 65536 + tag + 1


# the integer columns of a layout's candidate rows
_I1, _I2, _I2D, _TAG, _KIND, _KEY, _BITS = range(7)


@dataclass(frozen=True, eq=False)
class _Layout:
    """Every candidate row of n defenders and m attackers, in the rows' order: the boards
    (n × K, defender-major), the segments (n × S), the defender pairs, the attackers (n × m),
    one pass-cut slot per defender. ``cols`` (R, 7) int: defender, second defender (−1 none),
    second defender's column block in ``dense`` (n, a dummy, when none), tag, kind, key (the
    pass-cut slots' tag and key are the frame's), the bit mask of the row's defenders; ``thr``
    (R,) the exact drop test (a row is kept when ``b > thr``); ``g2``, ``coef`` (−α / scale),
    ``neg_gain`` (−α), ``scale``, ``div`` per squared-distance row (α its block's gain);
    ``sign2`` (R,) −1 on pair rows, 0 elsewhere (``a2 = sign2 a1``); ``diff_map`` the ±1 matrix
    taking the defenders and attackers stacked to the pair and attacker differences; the
    buffers ``bbuf`` (R,) and ``abuf`` (R, 2) the frame's b and a1 are written into (the boards'
    a1 preset: their normals), ``aflat`` the flat view of ``abuf``; ``i1``, ``i2``, ``tag`` the
    first, second defender and tag columns, contiguous (for :func:`controllers.safety_jit.
    squared_rows`)."""

    cols: np.ndarray
    thr: np.ndarray
    g2: np.ndarray
    coef: np.ndarray
    neg_gain: np.ndarray
    scale: np.ndarray
    div: np.ndarray
    sign2: np.ndarray
    diff_map: np.ndarray
    aj: np.ndarray
    bbuf: np.ndarray
    abuf: np.ndarray
    aflat: np.ndarray
    i1: np.ndarray
    i2: np.ndarray
    i2d: np.ndarray
    tag: np.ndarray
    n_board: int
    n_seg: int
    n_pair: int
    n_att: int


def passcut_row(X: list[float], X1: list[float], V1: list[float], x2: float, y2: float,
                v2x: float, v2y: float, d: float, gamma: float, b2: float, ib2: float,
                thr: float) -> tuple[float, float, float] | None:
    """:func:`controllers.cbf.cbf_row_unchecked` for receiver X1 (velocity V1) and the puck holder
    (x2, y2) (velocity (v2x, v2y)) in one function: the same float operations in the same order
    (so the same bits), with ``b2 = 0.25 d d``, ``ib2 = 1 / b2`` and the usable threshold
    ``thr = 1e-12 · 4/d²`` computed once; ``(âx, ây, b̂)``, or None when the row is not usable."""
    x1, y1 = X1
    dx, dy = x2 - x1, y2 - y1
    length = math.hypot(dx, dy)
    c, s = (dx / length, dy / length) if length > 0.0 else (1.0, 0.0)
    floored = not length > d
    if floored:
        length = d
    rx, ry = X[0] - 0.5 * (x1 + x2), X[1] - 0.5 * (y1 + y2)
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
    big_b = (-gamma * h - ((prx - gx) * V1[0] + (pry - gy) * V1[1])
             - ((prx + gx) * v2x + (pry + gy) * v2y))
    norm = math.hypot(ax, ay)
    if not norm > thr:
        return None
    return ax / norm, ay / norm, big_b / norm


class RowBuilder:
    """Every row of a frame (module docstring).

    Args:
        vertices, normals: (K, 2) outline vertices and inward unit normals.
        segments: (S, 2, 2) static segments.
        board_gap, segment_gap, defender_gap, attacker_gap: the clearances [m].
        alpha, vmax, d, gamma: the rows' gain, the speed limit, the pass cut's d and gain.
        alpha_defenders, alpha_attackers: the defender–defender and defender–attacker rows'
            gains (None: ``alpha``).
    """

    def __init__(self, vertices: np.ndarray, normals: np.ndarray, segments: np.ndarray,
                 board_gap: float, segment_gap: float, defender_gap: float,
                 attacker_gap: float, alpha: float, vmax: float, d: float,
                 gamma: float, alpha_defenders: float | None = None,
                 alpha_attackers: float | None = None) -> None:
        self.normals = np.ascontiguousarray(normals, dtype=float)
        offsets = np.einsum("kj,kj->k", vertices, normals)
        # b = −α (n·x − o − gap) = x·(−α n) + α (o + gap)
        self.board_map = np.ascontiguousarray(-alpha * self.normals.T)
        self.board_off = alpha * (offsets + board_gap)
        self.segments = segments
        self.gaps = (board_gap, segment_gap, defender_gap, attacker_gap)
        self.alpha, self.vmax, self.d, self.gamma = alpha, vmax, d, gamma
        self.alpha_defenders = alpha if alpha_defenders is None else alpha_defenders
        self.alpha_attackers = alpha if alpha_attackers is None else alpha_attackers
        if len(segments):
            self.seg_p = segments[:, 0]
            self.seg_ab = segments[:, 1] - segments[:, 0]
            self.seg_n2 = np.einsum("sj,sj->s", self.seg_ab, self.seg_ab)
            self.seg_tmap = np.ascontiguousarray((self.seg_ab / self.seg_n2[:, None]).T)
            self.seg_toff = np.einsum("sj,sj->s", self.seg_p, self.seg_ab) / self.seg_n2
        # the compiled rows' segment arrays (empty without segments)
        some = len(segments) > 0
        self._seg_p: np.ndarray = self.seg_p if some else np.zeros((0, 2))
        self._seg_ab: np.ndarray = self.seg_ab if some else np.zeros((0, 2))
        self._seg_tmap: np.ndarray = self.seg_tmap if some else np.zeros((2, 0))
        self._seg_toff: np.ndarray = self.seg_toff if some else np.zeros(0)
        b2 = 0.25 * d * d  # the pass cut's constants, as cbf's scalar row computes them
        self._pc = (d, gamma, b2, 1.0 / b2, cbf._TINY_ROW * (4.0 / d / d))
        self._pc_arr = np.array(self._pc)
        self._idx: dict[tuple[int, int], _Layout] = {}
        self._arange = np.arange(0)

    def _layout(self, n: int, m: int) -> _Layout:
        got = self._idx.get((n, m))
        if got is not None:
            return got
        K, S = len(self.board_off), len(self.segments)
        _, gs, gd, ga = self.gaps
        root2 = math.sqrt(2.0)
        di, dj = np.triu_indices(n, 1)
        ai, aj = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
        none = np.full
        al, ad, aa = self.alpha, self.alpha_defenders, self.alpha_attackers
        blocks = [  # i1, i2, tag, kind, gap, scale, div, threshold factor, gain
            (np.repeat(np.arange(n), K), none(n * K, -1), np.tile(np.arange(K), n),
             Kind.BOARDS, 0.0, 1.0, 1.0, 1.0, al),
            (np.repeat(np.arange(n), S), none(n * S, -1), np.tile(np.arange(S), n),
             Kind.SEGMENTS, gs, 2.0, 1.0, 1.0, al),
            (di, dj, none(len(di), -1), Kind.DEFENDERS, gd, 2.0 * root2, root2, root2, ad),
            (ai, none(n * m, -1), aj, Kind.ATTACKERS, ga, 2.0, 1.0, 1.0, aa),
            (np.arange(n), none(n, -1), none(n, -1), Kind.PASSCUT, 0.0, 1.0, 1.0, np.inf, al)]
        size = [len(blk[0]) for blk in blocks]
        i1, i2, tag = (np.concatenate([blk[c] for blk in blocks]).astype(np.intp)
                       for c in range(3))
        kind, g2, scale, div, thr, gain = (np.repeat(np.array(
            [blk[c] ** 2 if c == 4 else blk[c] for blk in blocks], dtype=float), size)
            for c in range(3, 9))
        kind = kind.astype(np.intp)
        bits = np.left_shift(1, i1) | np.where(i2 >= 0, np.left_shift(1, np.maximum(i2, 0)), 0)
        cols = np.column_stack([i1, i2, np.where(i2 >= 0, i2, n), tag, kind,
                                _key(kind, i1, i2, tag), bits]).astype(np.int64)
        npt = n * S + len(di) + n * m
        pts = slice(n * K + n * S, n * K + npt)
        diff_map = np.zeros((npt - n * S, n + m))
        rr = np.arange(npt - n * S)
        diff_map[rr, i1[pts]] = 1.0
        diff_map[rr, np.concatenate((dj, n + aj))] -= 1.0
        abuf = np.zeros((len(i1), 2))
        abuf[:n * K] = np.tile(self.normals, (n, 1))
        sl = slice(n * K, n * K + npt)
        got = _Layout(cols, -self.vmax * thr, g2[sl], -gain[sl] / scale[sl], -gain[sl], scale[sl],
                      div[sl], np.where(i2 >= 0, -1.0, 0.0), diff_map, aj,
                      np.empty(len(i1)), abuf, abuf.reshape(-1), i1, i2,
                      np.where(i2 >= 0, i2, n), tag, n * K, n * S,
                      len(di), n * m)
        self._idx[(n, m)] = got
        if len(self._arange) < len(i1):
            self._arange = np.arange(len(i1))
        return got

    def passcut(self, x: np.ndarray, att: np.ndarray, vel: np.ndarray, target: np.ndarray,
                holder: int | None) -> list[tuple[int, float, float, float]]:
        """The usable pass-cut rows ``(defender, âx, ây, b̂)`` of every defender with
        ``target ≥ 0``, in increasing defender order (:func:`passcut_row`)."""
        if holder is None:
            return []
        tl = target.tolist()
        if max(tl, default=-1) < 0:
            return []
        xl, al, vl = x.tolist(), att.tolist(), vel.tolist()
        hx, hy = al[holder]
        hvx, hvy = vl[holder]
        d, gamma, b2, ib2, thr = self._pc
        out = []
        for di, ai in enumerate(tl):
            if ai >= 0:
                row = passcut_row(xl[di], al[ai], vl[ai], hx, hy, hvx, hvy, d, gamma, b2, ib2,
                                  thr)
                if row is not None:
                    out.append((di, *row))
        return out

    def rows(self, x: np.ndarray, att: np.ndarray, vel: np.ndarray, target: np.ndarray,
             holder: int | None) -> Rows:
        """Every row of the frame, as :class:`Rows` with ``dense`` and ``key`` filled."""
        n, m, S = len(x), len(att), len(self.segments)
        L = self._layout(n, m)
        nK, nS, npd, na = L.n_board, L.n_seg, L.n_pair, L.n_att
        b, a = L.bbuf, L.abuf
        o = nK + nS + npd + na
        if safety_jit.ENABLED:  # the same rows, compiled (controllers.safety_jit)
            safety_jit.squared_rows(
                x, att, vel, self.board_map, self.board_off, self._seg_p, self._seg_ab,
                self._seg_tmap, self._seg_toff, L.i1, L.i2, L.tag, L.g2, L.coef,
                L.neg_gain, L.scale, L.div, b, a, nK, nS, npd)
            keep, a1, a2, bk, D, npc = safety_jit.finish_rows(
                x, att, vel, target, -1 if holder is None else holder, self._pc_arr, b, a,
                L.thr, L.sign2, L.i1, L.i2d, o)
            return self._pack(L, keep, a1, a2, bk, D, npc, target, n)
        # boards: half-planes
        bv = b[:nK].reshape(n, len(self.board_off))
        np.matmul(x, self.board_map, out=bv)
        bv += self.board_off
        # every squared-distance row at once: goal frames, defender pairs, attackers
        diff = a[nK:o]
        if S:  # the nearest point p + t (q − p), t = (x − p)·(q − p) / |q − p|² clipped
            t = x @ self.seg_tmap
            t -= self.seg_toff
            np.maximum(t, 0.0, out=t)
            np.minimum(t, 1.0, out=t)
            np.subtract(x[:, None, :] - self.seg_p, t[..., None] * self.seg_ab,
                        out=diff[:nS].reshape(n, S, 2))
        np.matmul(L.diff_map, np.concatenate((x, att)) if m else x, out=diff[nS:])
        dist = np.hypot(diff[:, 0], diff[:, 1])
        bp = b[nK:o]
        if dist.min(initial=np.inf) >= 1e-12:
            # b = −α (d² − gap²) / (scale d) = (d − gap²/d) (−α / scale)
            np.divide(L.g2, dist, out=bp)
            np.subtract(dist, bp, out=bp)
            bp *= L.coef
            # a1 = e / div (div = √2 on pair rows, 1 on the others), e = diff / d
            diff /= (dist * L.div)[:, None]
        else:  # a zero vector: the direction (1, 0), the distance floored
            zero = dist == 0.0
            diff /= np.where(zero, 1.0, dist)[:, None]
            diff[zero] = (1.0, 0.0)
            np.multiply(dist, dist, out=bp)
            bp -= L.g2
            bp *= L.neg_gain
            bp /= L.scale * np.maximum(dist, 1e-12)
            diff /= L.div[:, None]
        if m:  # the attackers' velocity (div = 1 there: a1 = e)
            ev = diff[nS + npd:] * vel[L.aj]
            bp[nS + npd:] += ev[:, 0] + ev[:, 1]
        # pass cut: one slot per defender, kept only when the defender has a usable row
        b[o:] = -np.inf
        npc = 0
        af = L.aflat
        for di, ax, ay, bh in self.passcut(x, att, vel, target, holder):
            af[2 * (o + di)] = ax  # scalar stores: a fraction of a tuple's
            af[2 * (o + di) + 1] = ay
            b[o + di] = bh
            npc += 1
        keep = np.flatnonzero(b > L.thr)
        a1 = a[keep]
        a2 = a1 * L.sign2[keep, None]
        k = len(keep)
        # the dense rows over the stacked command: a1 at defender i1's columns, a2 at i2's
        D3 = np.zeros((k, n + 1, 2))
        rk = self._arange[:k]
        D3[rk, L.i1[keep]] = a1
        D3[rk, L.i2d[keep]] = a2
        return self._pack(L, keep, a1, a2, b[keep], D3[:, :n].reshape(k, 2 * n), npc, target,
                          n)

    @staticmethod
    def _pack(L: _Layout, keep: np.ndarray, a1: np.ndarray, a2: np.ndarray, b: np.ndarray,
              D: np.ndarray, npc: int, target: np.ndarray, n: int) -> Rows:
        """The kept rows as :class:`Rows`; the last ``npc`` are pass-cut rows, whose tag (their
        receiver) and key (a slot's has tag −1) are the frame's."""
        cols = L.cols[keep]
        if npc:
            pc = cols[-npc:]
            tag = target[pc[:, _I1]]
            pc[:, _TAG] = tag
            pc[:, _KEY] += tag + 1
        return Rows(cols[:, _I1], cols[:, _I2], a1, a2, b, cols[:, _KIND], cols[:, _TAG], D,
                    cols[:, _KEY], cols[:, _BITS] if n < 63 else None)
