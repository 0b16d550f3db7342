"""The constraint rows of the safety QP (:mod:`controllers.safety`), one CBF per row.

Every barrier h is written, as eq. 36 writes the pass cut, as ``ḣ ≥ −α h`` for single-integrator
defenders (``ẋᵢ = uᵢ``) and recorded attackers moving at their measured velocity ``vⱼ``. Each row
is linear in the stacked command ``u = (u₀, …, u_{n−1})``:

    a1·u_{i1} + a2·u_{i2} ≥ b        (i2 = −1 for rows that involve one defender)

and is divided by the norm of its coefficients, so that ``b`` and a row's slack are in m/s.

* **Boards** (``Kind.BOARDS``): the outline Q is convex and counter-clockwise, so the ice shrunk
  by the radius is exactly the intersection of the edges' half-planes moved inwards by it (the
  corner arcs' chords included). Edge k, inward unit normal ``n_k`` through vertex ``p_k``:
  ``h = n_k·(x − p_k) − (r + m_b)``, ``ḣ = n_k·u``.
* **Defender–defender** (``Kind.DEFENDERS``): ``h = ‖xᵢ − xⱼ‖² − (2r + m_d)²``,
  ``ḣ = 2(xᵢ − xⱼ)·(uᵢ − uⱼ)``.
* **Defender–attacker** (``Kind.ATTACKERS``): ``h = ‖xᵢ − aⱼ‖² − (2r + m_a)²``,
  ``ḣ = 2(xᵢ − aⱼ)·(uᵢ − vⱼ)``: the attacker's velocity enters ḣ as the receiver's and the puck
  holder's enter the pass cut's.
* **Static segments** (``Kind.SEGMENTS``, the goal frames): with c the nearest point of the
  segment, ``h = ‖x − c‖² − (r + r_s + m_b)²``, ``ḣ = 2(x − c)·u`` (c moves along a straight
  segment only tangentially, so it drops out of ḣ).
* **Pass cut** (``Kind.PASSCUT``): eq. 36's scaled row for every defender the inner controller
  paired (``Command.target``), from :func:`controllers.cbf.cbf_row_unchecked`.

A row that every command inside the speed limit satisfies (``b ≤ −vmax`` times the coefficients'
largest reach, √2 for a pair of defenders) can never be active and is left out; this is exact
and keeps the QP small. A pair of coincident bodies (zero gradient) uses the direction (1, 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from controllers import cbf


class Kind(IntEnum):
    """The row families, in priority order (most important first)."""

    BOARDS = 0
    SEGMENTS = 1
    DEFENDERS = 2
    ATTACKERS = 3
    PASSCUT = 4


@dataclass(frozen=True, eq=False)
class Rows:
    """k rows ``a1·u_{i1} + a2·u_{i2} ≥ b``: ``i1``, ``i2`` (k,) ints (``i2 = −1``: none),
    ``a1``, ``a2`` (k, 2), ``b`` (k,), ``kind`` (k,) :class:`Kind` values, ``tag`` (k,) what the
    row is about besides its defenders (the board edge, the segment, the attacker; −1 none)."""

    i1: np.ndarray
    i2: np.ndarray
    a1: np.ndarray
    a2: np.ndarray
    b: np.ndarray
    kind: np.ndarray
    tag: np.ndarray

    def keys(self) -> np.ndarray:
        """(k,) int64 identity of each row (kind, defenders, tag), the same for the same
        constraint in another frame."""
        return ((self.kind.astype(np.int64) * 1024 + self.i1) * 1024 + self.i2 + 1) * 65536 \
            + self.tag + 1

    def __len__(self) -> int:
        return len(self.b)

    def lhs(self, u: np.ndarray) -> np.ndarray:
        """``a1·u_{i1} + a2·u_{i2}`` for a stacked command ``u`` (n, 2)."""
        a1, p = self.a1, u[self.i1]
        out = a1[:, 0] * p[:, 0] + a1[:, 1] * p[:, 1]
        two = np.flatnonzero(self.i2 >= 0)
        if len(two):
            a2, q = self.a2[two], u[self.i2[two]]
            out[two] += a2[:, 0] * q[:, 0] + a2[:, 1] * q[:, 1]
        return out

    def violation(self, u: np.ndarray) -> np.ndarray:
        """``max(0, b − lhs(u))`` per row [m/s]: the slack a row needs at ``u``."""
        return np.maximum(0.0, self.b - self.lhs(u))


def _pack(parts: list[tuple[np.ndarray, ...]]) -> Rows:
    if not parts:
        z2, zi = np.zeros((0, 2)), np.zeros(0, dtype=np.intp)
        return Rows(zi, zi.copy(), z2, z2.copy(), np.zeros(0), zi.copy(), zi.copy())
    cols = [np.concatenate([p[c] for p in parts]) for c in range(7)]
    i1, i2, a1, a2, b, kind, tag = cols
    return Rows(i1.astype(np.intp), i2.astype(np.intp), a1, a2, b, kind.astype(np.intp),
                tag.astype(np.intp))


def _single(i: np.ndarray, a: np.ndarray, b: np.ndarray, kind: Kind,
            reach: float, tag: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    keep = b > -reach
    k = int(np.count_nonzero(keep))
    t = np.full(k, -1) if tag is None else tag[keep]
    return (i[keep], np.full(k, -1), a[keep], np.zeros((k, 2)), b[keep], np.full(k, int(kind)),
            t)


def _unit(diff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors of ``diff`` (k, 2) and their lengths; (1, 0) for a zero vector."""
    dist = np.hypot(diff[:, 0], diff[:, 1])
    zero = dist == 0.0
    if zero.any():
        e = diff / np.where(zero, 1.0, dist)[:, None]
        e[zero] = (1.0, 0.0)
        return e, dist
    return diff / dist[:, None], dist


def reach(speed: float, alpha: float, gap: float) -> float:
    """The largest distance d at which ``α (d² − gap²) / (2d) ≤ speed``: farther, a squared-
    distance row cannot bind at a closing speed of at most ``speed``."""
    v = speed / alpha
    return v + math.sqrt(v * v + gap * gap)


def board_rows(x: np.ndarray, vertices: np.ndarray, normals: np.ndarray, clearance: float,
               alpha: float, vmax: float) -> tuple[np.ndarray, ...]:
    """Half-plane rows ``n_k·uᵢ ≥ −α (n_k·(xᵢ − p_k) − clearance)`` (``clearance = r + m_b``)."""
    s = (x @ normals.T) - np.einsum("kj,kj->k", vertices, normals)[None, :]  # (n, K)
    b = -alpha * (s - clearance)
    i, k = np.nonzero(b > -vmax)
    return (i, np.full(len(i), -1), normals[k], np.zeros((len(i), 2)), b[i, k],
            np.full(len(i), int(Kind.BOARDS)), k)


def segment_rows(x: np.ndarray, segments: np.ndarray, clearance: float, alpha: float,
                 vmax: float) -> tuple[np.ndarray, ...]:
    """Rows keeping each defender ``clearance`` from each static segment (S, 2, 2)."""
    near = np.zeros(0, dtype=np.intp)
    if len(segments):  # |x − midpoint| − half length is at most the distance to the segment
        mid = segments.mean(axis=1)
        half = 0.5 * np.hypot(*(segments[:, 1] - segments[:, 0]).T)
        lower = np.hypot(x[:, None, 0] - mid[None, :, 0], x[:, None, 1] - mid[None, :, 1]) - half
        near = np.flatnonzero((lower < reach(vmax, alpha, clearance)).any(axis=1))
    if len(near) == 0:
        return _single(np.zeros(0, dtype=np.intp), np.zeros((0, 2)), np.zeros(0),
                       Kind.SEGMENTS, vmax)
    p, q = segments[:, 0], segments[:, 1]
    ab = q - p
    ap = x[near, None, :] - p[None, :, :]  # (n_near, S, 2)
    t = np.clip(np.einsum("nsj,sj->ns", ap, ab) / np.einsum("sj,sj->s", ab, ab), 0.0, 1.0)
    diff = (ap - t[..., None] * ab[None]).reshape(-1, 2)
    e, dist = _unit(diff)
    h = dist * dist - clearance * clearance
    norm = 2.0 * np.maximum(dist, 1e-12)
    b = -alpha * h / norm
    i = np.repeat(near, len(segments))
    return _single(i, e, b, Kind.SEGMENTS, vmax, np.tile(np.arange(len(segments)), len(near)))


def defender_rows(x: np.ndarray, gap: float, alpha: float,
                  vmax: float) -> tuple[np.ndarray, ...]:
    """Pair rows ``2(xᵢ − xⱼ)·(uᵢ − uⱼ) ≥ −α (‖xᵢ − xⱼ‖² − gap²)``, scaled to unit norm."""
    i, j = np.triu_indices(len(x), 1)
    e, dist = _unit(x[i] - x[j])
    h = dist * dist - gap * gap
    root2 = math.sqrt(2.0)
    b = -alpha * h / (2.0 * root2 * np.maximum(dist, 1e-12))
    keep = b > -root2 * vmax
    k = int(np.count_nonzero(keep))
    a = e[keep] / root2
    return (i[keep], j[keep], a, -a, b[keep], np.full(k, int(Kind.DEFENDERS)), np.full(k, -1))


def attacker_rows(x: np.ndarray, att: np.ndarray, vel: np.ndarray, gap: float, alpha: float,
                  vmax: float) -> tuple[np.ndarray, ...]:
    """Rows ``2(xᵢ − aⱼ)·uᵢ ≥ −α (‖xᵢ − aⱼ‖² − gap²) + 2(xᵢ − aⱼ)·vⱼ``, scaled."""
    n, m = len(x), len(att)
    i, j = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
    e, dist = _unit(x[i] - att[j])
    h = dist * dist - gap * gap
    b = -alpha * h / (2.0 * np.maximum(dist, 1e-12)) + np.einsum("kj,kj->k", e, vel[j])
    return _single(i, e, b, Kind.ATTACKERS, vmax, j)


def passcut_rows(x: np.ndarray, att: np.ndarray, vel: np.ndarray, target: np.ndarray,
                 holder: int | None, d: float, gamma: float) -> tuple[np.ndarray, ...]:
    """Eq. 36's scaled row for every defender with ``target ≥ 0`` (rows with ∂h/∂X ≈ 0, which no
    command can change, are left out)."""
    ii, aa, bb = [], [], []
    if holder is not None:
        hx = (float(att[holder, 0]), float(att[holder, 1]))
        hv = (float(vel[holder, 0]), float(vel[holder, 1]))
        for di in np.flatnonzero(target >= 0).tolist():
            ai = int(target[di])
            ax, ay, bh, usable = cbf.cbf_row_unchecked(
                (float(x[di, 0]), float(x[di, 1])), (float(att[ai, 0]), float(att[ai, 1])), hx,
                (float(vel[ai, 0]), float(vel[ai, 1])), hv, d, gamma)
            if usable:
                ii.append(di)
                aa.append((ax, ay))
                bb.append(bh)
    k = len(ii)
    return (np.array(ii, dtype=np.intp), np.full(k, -1), np.array(aa, dtype=float).reshape(k, 2),
            np.zeros((k, 2)), np.array(bb, dtype=float), np.full(k, int(Kind.PASSCUT)),
            np.array([int(target[i]) for i in ii], dtype=np.intp))


def per_kind(kind: np.ndarray, slack: np.ndarray, tol: float
             ) -> list[tuple[int, float, int]]:
    """Per :class:`Kind`: how many rows, their largest slack (−inf for none) and how many need
    more slack than ``tol``."""
    nk = len(Kind)
    count = np.bincount(kind, minlength=nk).tolist()
    top = np.full(nk, -np.inf)
    np.maximum.at(top, kind, slack)
    bad = np.bincount(kind[slack > tol], minlength=nk).tolist()
    return list(zip(count, top.tolist(), bad, strict=True))


def all_rows(parts: list[tuple[np.ndarray, ...]]) -> Rows:
    """The row families stacked into one :class:`Rows`."""
    return _pack(parts)


class RowBuilder:
    """All rows of a frame in one pass (the same rows, in the same order, as :func:`all_rows`
    over :func:`board_rows`, :func:`segment_rows`, :func:`defender_rows`, :func:`attacker_rows`
    and :func:`passcut_rows`), with what does not change between frames computed once: the
    boards' normals and offsets, the segments' data, the index arrays per team size. The goal
    frames, defender pairs and attackers are one block of squared-distance rows (one numpy pass;
    each row dropped by the same exact test as its family's, so the midpoint screen of
    :func:`segment_rows` is not needed).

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
        self.nT = np.ascontiguousarray(self.normals.T)
        self.offsets = np.einsum("kj,kj->k", vertices, normals)
        self.segments = segments
        self.gaps = (board_gap, segment_gap, defender_gap, attacker_gap)
        self.alpha, self.vmax, self.d, self.gamma = alpha, vmax, d, gamma
        self.alpha_defenders = alpha if alpha_defenders is None else alpha_defenders
        self.alpha_attackers = alpha if alpha_attackers is None else alpha_attackers
        if len(segments):
            self.seg_p = segments[:, 0]
            self.seg_ab = segments[:, 1] - segments[:, 0]
            self.seg_n2 = np.einsum("sj,sj->s", self.seg_ab, self.seg_ab)
        self._idx: dict[tuple[int, int], tuple[np.ndarray, ...]] = {}

    def _index(self, n: int, m: int) -> tuple[np.ndarray, ...]:
        """The point rows' layout for n defenders and m attackers (segments, then defender
        pairs, then attackers; each block in the order of its family function): defender,
        second defender, tag, kind, gap², denominator scale, coefficient divisor, threshold
        factor, the pair block's (i, j), the attacker block's attacker index."""
        got = self._idx.get((n, m))
        if got is None:
            S = len(self.segments)
            _, gs, gd, ga = self.gaps
            root2 = math.sqrt(2.0)
            di, dj = np.triu_indices(n, 1)
            ai, aj = np.repeat(np.arange(n), m), np.tile(np.arange(m), n)
            blocks = [(np.repeat(np.arange(n), S), np.full(n * S, -1), np.tile(np.arange(S), n),
                       Kind.SEGMENTS, gs, 2.0, 1.0, 1.0),
                      (di, dj, np.full(len(di), -1), Kind.DEFENDERS, gd, 2.0 * root2, root2,
                       root2),
                      (ai, np.full(n * m, -1), aj, Kind.ATTACKERS, ga, 2.0, 1.0, 1.0)]
            cols: list[np.ndarray] = []
            for c in range(3):
                cols.append(np.concatenate([blk[c] for blk in blocks]).astype(np.intp))
            for c, dt in ((3, np.intp), (4, float), (5, float), (6, float), (7, float)):
                vals = [blk[c] ** 2 if c == 4 else blk[c] for blk in blocks]
                cols.append(np.repeat(np.array(vals, dtype=dt), [len(blk[0]) for blk in blocks]))
            got = (*cols, -self.vmax * cols[7], di, dj, aj)
            self._idx[(n, m)] = got
        return got

    def rows(self, x: np.ndarray, att: np.ndarray, vel: np.ndarray, target: np.ndarray,
             holder: int | None) -> Rows:
        """Every row of the frame, as :class:`Rows`."""
        alpha, vmax = self.alpha, self.vmax
        n, m, S = len(x), len(att), len(self.segments)
        I1, I2, TAG, KIND, G2, SCALE, DIV, _, THR, di, dj, aj = self._index(n, m)
        # boards: half-planes
        bb = -alpha * ((x @ self.nT - self.offsets) - self.gaps[0])
        bi, bk = np.nonzero(bb > -vmax)
        # every squared-distance row at once: goal frames, defender pairs, attackers
        diff = np.empty((len(I1), 2))
        nS = n * S
        if S:
            p, ab = self.seg_p, self.seg_ab
            apx = x[:, 0, None] - p[None, :, 0]
            apy = x[:, 1, None] - p[None, :, 1]
            t = np.clip((apx * ab[:, 0] + apy * ab[:, 1]) / self.seg_n2, 0.0, 1.0)
            diff[:nS, 0] = (apx - t * ab[:, 0]).reshape(-1)
            diff[:nS, 1] = (apy - t * ab[:, 1]).reshape(-1)
        np.subtract(x[di], x[dj], out=diff[nS:nS + len(di)])
        np.subtract(x[I1[nS + len(di):]], att[aj], out=diff[nS + len(di):])
        dist = np.hypot(diff[:, 0], diff[:, 1])
        zero = dist == 0.0
        if zero.any():
            e = diff / np.where(zero, 1.0, dist)[:, None]
            e[zero] = (1.0, 0.0)
        else:
            e = diff / dist[:, None]
        b = -alpha * (dist * dist - G2) / (SCALE * np.maximum(dist, 1e-12))
        for gain, block in ((self.alpha_defenders, slice(nS, nS + len(di))),
                            (self.alpha_attackers, slice(nS + len(di), None))):
            if gain != alpha:  # that block's own gain, in the same expression
                g2, sc, dd = G2[block], SCALE[block], dist[block]
                b[block] = -gain * (dd * dd - g2) / (sc * np.maximum(dd, 1e-12))
        if m:
            va, ea = vel[aj], e[nS + len(di):]
            b[nS + len(di):] += ea[:, 0] * va[:, 0] + ea[:, 1] * va[:, 1]
        keep = np.flatnonzero(b > THR)
        a = e[keep] / DIV[keep, None]
        i2 = I2[keep]
        a2 = np.where((i2 >= 0)[:, None], -a, 0.0)
        parts_i1, parts_i2 = [bi, I1[keep]], [np.full(len(bi), -1, dtype=np.intp), i2]
        parts_a1, parts_a2 = [self.normals[bk], a], [np.zeros((len(bi), 2)), a2]
        parts_b, parts_tag = [bb[bi, bk], b[keep]], [bk, TAG[keep]]
        parts_kind = [np.zeros(len(bi), dtype=np.intp), KIND[keep]]
        # pass cut
        if holder is not None and (target >= 0).any():
            pi, _, pc, _, pb, _, pt = passcut_rows(x, att, vel, target, holder, self.d,
                                                   self.gamma)
            parts_i1.append(pi)
            parts_i2.append(np.full(len(pi), -1, dtype=np.intp))
            parts_a1.append(pc)
            parts_a2.append(np.zeros((len(pi), 2)))
            parts_b.append(pb)
            parts_tag.append(pt)
            parts_kind.append(np.full(len(pi), int(Kind.PASSCUT), dtype=np.intp))
        return Rows(np.concatenate(parts_i1).astype(np.intp, copy=False),
                    np.concatenate(parts_i2), np.concatenate(parts_a1),
                    np.concatenate(parts_a2), np.concatenate(parts_b),
                    np.concatenate(parts_kind),
                    np.concatenate(parts_tag).astype(np.intp, copy=False))
