"""The slot arithmetic of the formation fit: matching real killers to slots, the per-frame score,
standardised features, the mirrored frame and the soft mirror's design rows (numpy)."""

from __future__ import annotations

import itertools

import numpy as np

from rink_sim.defences.attack_memory import blend_weight


def _batch_assign(cost: np.ndarray) -> np.ndarray:
    """cost (N, v, K), v <= K -> (N, v) slot of each row under the optimal assignment."""
    _, v, k = cost.shape
    perms = np.array(list(itertools.permutations(range(k), v)), dtype=np.intp)
    tot = cost[:, np.arange(v)[None, :], perms].sum(2)
    return perms[np.argmin(tot, axis=1)]


def match(Rm: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """(N, NMAX) slot matched to each real killer (-1: unseen or left over) under the optimal
    assignment, as the matched distance does it: with more killers seen than slots, each slot
    takes one killer and the rest are left over."""
    k = slots.shape[1]
    vis = np.all(np.isfinite(Rm), axis=2)
    nv = vis.sum(1)
    owner = np.full(vis.shape, -1)
    for v in range(1, Rm.shape[1] + 1):
        rows = np.flatnonzero(nv == v)
        if not len(rows):
            continue
        d = Rm[rows, :v][:, :, None, :] - slots[rows][:, None, :, :]
        c = np.hypot(d[..., 0], d[..., 1])
        if v <= k:
            owner[rows, :v] = _batch_assign(c)
        else:
            killer = _batch_assign(c.transpose(0, 2, 1))  # (rows, k): the killer of each slot
            for j in range(k):
                owner[rows, killer[:, j]] = j
    return owner


def frame_scores(Rm: np.ndarray, slots: np.ndarray) -> np.ndarray:
    """Per-frame matched distance (NaN: no killer seen) of ``slots`` (N, K, 2) to ``Rm``."""
    owner = match(Rm, slots)
    rows, js = np.nonzero(owner >= 0)
    d = np.hypot(*(Rm[rows, js] - slots[rows, owner[rows, js]]).T)
    tot = np.bincount(rows, d, len(Rm))
    cnt = np.bincount(rows, None, len(Rm))
    return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)


def _standardise(Phi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mu = Phi.mean(0)
    mu[0] = 0.0
    sd = Phi.std(0) + 1e-6
    sd[0] = 1.0
    Z = (Phi - mu) / sd
    Z[:, 0] = 1.0
    return Z, mu, sd


def mirrored(R: np.ndarray, S: np.ndarray, width: float) -> np.ndarray:
    Rm = R.copy()
    Rm[..., 1] = (R[..., 1] - width / 2.0) * S[:, None]
    return Rm


def soft_rows(Z: np.ndarray, S: np.ndarray, Zalt: np.ndarray, Dy: np.ndarray, soft: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """(Ax, Ay): the design rows of the slots' x and (y − yc) on the rink for standardised
    features ``Z`` (mirror sign ``S``) and ``Zalt`` (sign −S): the two frames' predictions
    blended with the weight of :func:`~rink_sim.defences.attack_memory.blend_weight`
    (``soft`` 0: the hard mirror, Ax = Z, Ay = S·Z)."""
    w = np.array([blend_weight(float(d), soft) for d in Dy])
    up = np.where((S > 0)[:, None], Z, Zalt)
    down = np.where((S > 0)[:, None], Zalt, Z)
    return w[:, None] * up + (1 - w[:, None]) * down, w[:, None] * up - (1 - w[:, None]) * down


def predict_rows(W: np.ndarray, mu: np.ndarray, sd: np.ndarray, rows: tuple[np.ndarray, ...],
                 width: float, soft: float) -> tuple[np.ndarray, np.ndarray]:
    """(targets, slots) in a common frame for the design ``rows`` (:meth:`Design.part`)."""
    Phi, S, R, Alt, Dy = rows
    z = (Phi - mu) / sd
    z[:, 0] = 1.0
    if soft <= 0:
        return mirrored(R, S, width), (z @ W).reshape(len(z), -1, 2)
    za = (Alt - mu) / sd
    za[:, 0] = 1.0
    Ax, Ay = soft_rows(z, S, za, Dy, soft)
    T = R.copy()
    T[..., 1] = R[..., 1] - width / 2.0
    return T, np.stack([Ax @ W[:, 0::2], Ay @ W[:, 1::2]], 2)
