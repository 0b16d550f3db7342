"""Braking-aware defender–defender rows for the safety QP (``SafetyParams.brake_accel > 0``).

The QP's pair rows (:mod:`controllers.safety_rows`) are control barrier functions of single
integrators, ``ẋ = u``. The physics' defenders are double integrators behind a force controller:
``v̇ = (u − v)/τ`` clipped to ``|v̇| ≤ a_max``. Two things break the single-integrator rows at
speed: a defender needs ``v²/(2 a_max)`` to stop (5.6 m at 7 m/s and 4.4 m/s²), which a row on the
distance alone does not see; and when ``|u − v| > τ a_max`` the force saturates, the acceleration is
``a_max`` along ``u − v`` whatever ``|u|`` is, and a QP that moves ``u`` to separate two defenders
may change their accelerations by nothing (both saturated along nearly the same direction).

This module adds, for the pairs that need it, the double-integrator barrier of Wang, Ames and
Egerstedt (2017, "Safety barrier certificates for collisions-free multirobot systems", IEEE T-RO
33(3)), with the command entering through the tracked acceleration ``a = (u − v)/τ``
(:func:`brake_barrier` derives it), and keeps that model true: each defender of such a pair gets
the rows of the polygon ``|u − v| ≤ τ a_max`` (:func:`track_rows`, the input bound of the paper's
QP), inside which the force controller does not saturate. :func:`brake_filter` wraps
:meth:`controllers.safety.SafetyFilter.filter`:

1. a pair enters when its barrier condition ``ḣ ≥ −γ h`` fails at the accelerations the physics
   would really give the command (:func:`saturated`): first the defence's command, then the QP's
   answer (constraint generation: a pair the QP's answer breaks is added and the QP solved again,
   at most :data:`ROUNDS` times);
2. its row replaces the pair's single-integrator row (which asks for velocity changes no bounded
   force gives, and would fight the polygons), its two defenders' tracking polygons are appended
   (all with the defender–defender rows' slack weight, ``Kind.DEFENDERS``), and the frame is
   solved by the filter as usual. A frame where no pair fails is the filter's frame without this
   option.

The class-K gain γ is the defender–defender rows' (``SafetyParams.gains[1]``), the separation
``D_s = 2r + margin_defenders`` theirs; the rows use the defenders' own positions and velocities
(not the lookahead's predicted ones). Neglected: the ice drag the force controller also cancels
(``≤ 0.21 m/s²`` at 7 m/s with damping 0.97, inside the polygon's inscribed margin
``(1 − cos(π/8)) a_max = 0.33 m/s²``) and the command being held over a control frame.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from controllers.safety_rows import Kind, Rows

if TYPE_CHECKING:
    from controllers.safety import SafetyFilter
    from controllers.safety_types import SafetyResult

SIDES = 8
"""Edges of the tracking polygon (inscribed in the disc ``|u − v| ≤ τ a_max``)."""
ROUNDS = 3
"""Most QP solves per frame (constraint generation over the pairs)."""
NEAR = 0.01
"""Below ``d − D_s = NEAR`` [m] the barrier's root is continued by its tangent
(:func:`brake_barrier`; the root is singular at 0)."""
_ANGLES = 2.0 * math.pi * np.arange(SIDES) / SIDES
_NORMALS = np.column_stack([np.cos(_ANGLES), np.sin(_ANGLES)])
_APOTHEM = math.cos(math.pi / SIDES)
_ROOT2 = math.sqrt(2.0)


def brake_barrier(dp: np.ndarray, dv: np.ndarray, gap: float, accel: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The double-integrator pair barrier ``h``, the velocity part ``q`` of ``ḣ`` and the unit
    direction ``e``, for relative positions ``dp = xᵢ − xⱼ`` and velocities ``dv = vᵢ − vⱼ``
    (k, 2) each: ``ḣ = q + e·(aᵢ − aⱼ)``.

    With ``d = ‖Δp‖``, ``e = Δp/d`` and the closing speed ``s = −e·Δv``, Wang, Ames & Egerstedt's
    barrier is

        h = √(2A(d − D_s)) + e·Δv,

    so ``h ≥ 0`` exactly when braking at the relative deceleration A (``accel``) stops the
    approach before ``d = D_s`` (``gap``): ``s² ≤ 2A(d − D_s)``. Along ``ẋ = v``, ``v̇ = a``:
    ``ḋ = e·Δv`` and ``ė = (Δv − e (e·Δv))/d``, hence

        ḣ = A (e·Δv) / √(2A(d − D_s)) + (‖Δv‖² − (e·Δv)²)/d + e·Δa = q + e·Δa,

    the second term being the tangential speed squared over d (turning away helps). The root
    ``ρ(y) = √(2Ay)``, ``y = d − D_s``, is singular at 0 and undefined below; under ``y = NEAR``
    it is continued by its tangent, ``ρ(N) + ρ'(N)(y − N)`` with ``ρ'(N) = A/ρ(N)`` (C¹, and
    zero at ``y = −NEAR``: the safe set ``h ≥ 0`` then ends ``NEAR`` inside ``D_s``, and a
    pair already closer is asked to separate at a speed growing with the overlap); ``q`` uses
    ``ρ'`` in place of ``A/√(2Ay)``. A zero ``Δp`` uses ``e = (1, 0)``.
    """
    dist = np.hypot(dp[:, 0], dp[:, 1])
    safe = np.where(dist > 0.0, dist, 1.0)
    e = dp / safe[:, None]
    e[dist == 0.0] = (1.0, 0.0)
    y = dist - gap
    root = np.sqrt(2.0 * accel * np.maximum(y, NEAR))
    slope = accel / root  # ρ'(y) = A / ρ(y), constant below NEAR
    low = y < NEAR
    if low.any():
        root = np.where(low, root + slope * (y - NEAR), root)
    ev = e[:, 0] * dv[:, 0] + e[:, 1] * dv[:, 1]
    tangential = np.maximum(dv[:, 0] ** 2 + dv[:, 1] ** 2 - ev * ev, 0.0)
    h = root + ev
    q = slope * ev + tangential / np.maximum(dist, 1e-12)
    return h, q, e


def brake_rows(x: np.ndarray, v: np.ndarray, pairs: np.ndarray, gap: float, accel: float,
               gamma: float, tau: float) -> tuple[np.ndarray, ...]:
    """The rows ``ḣ ≥ −γ h`` of the pairs ``(i, j)`` (k, 2) in the command, with the tracked
    acceleration ``a = (u − v)/τ``: ``e·(uᵢ − uⱼ)/τ ≥ e·Δv/τ − γh − q``, i.e. scaled to unit
    coefficients ``(e/√2)·uᵢ − (e/√2)·uⱼ ≥ (e·Δv − τ(γh + q))/√2`` [m/s]. Returns the columns
    ``(i1, i2, a1, a2, b, kind, tag)`` of :class:`~controllers.safety_rows.Rows` (tag 0: the
    filter's own pair rows have −1)."""
    i, j = pairs[:, 0], pairs[:, 1]
    dv = v[i] - v[j]
    h, q, e = brake_barrier(x[i] - x[j], dv, gap, accel)
    ev = e[:, 0] * dv[:, 0] + e[:, 1] * dv[:, 1]
    b = (ev - tau * (gamma * h + q)) / _ROOT2
    a = e / _ROOT2
    k = len(i)
    return (i, j, a, -a, b, np.full(k, int(Kind.DEFENDERS)), np.zeros(k, dtype=np.intp))


def track_rows(v: np.ndarray, who: np.ndarray, reach: float) -> tuple[np.ndarray, ...]:
    """Each defender of ``who``'s tracking polygon ``N_k·(uᵢ − vᵢ) ≤ reach·cos(π/SIDES)``
    (``reach = τ a_max``; inscribed in the disc, so the force controller is not saturated inside
    it) as rows ``−N_k·uᵢ ≥ −N_k·vᵢ − reach·cos(π/SIDES)``; tags ``1 … SIDES``."""
    k = len(who)
    i = np.repeat(who, SIDES)
    a = -np.tile(_NORMALS, (k, 1))
    b = (a * v[i]).sum(axis=1) - reach * _APOTHEM
    return (i, np.full(len(i), -1), a, np.zeros_like(a), b,
            np.full(len(i), int(Kind.DEFENDERS)), np.tile(np.arange(1, SIDES + 1), k))


def saturated(u: np.ndarray, v: np.ndarray, tau: float, a_max: float) -> np.ndarray:
    """The accelerations (n, 2) the force controller gives commands ``u`` at velocities ``v``:
    ``(u − v)/τ`` clipped in length to ``a_max`` (the ice drag neglected)."""
    a = (u - v) / tau
    norm = np.hypot(a[:, 0], a[:, 1])
    over = norm > a_max
    a[over] *= (a_max / norm[over])[:, None]
    return a


def failing_pairs(x: np.ndarray, v: np.ndarray, u: np.ndarray, gap: float, accel: float,
                  gamma: float, tau: float, a_max: float, tol: float) -> np.ndarray:
    """(k, 2) the pairs ``i < j`` whose barrier condition ``q + e·Δa + γh ≥ 0`` fails at the
    accelerations the physics gives ``u`` (:func:`saturated`), by more than ``tol`` [m/s] in the
    rows' scale (times ``τ/√2``)."""
    n = len(x)
    i, j = np.triu_indices(n, 1)
    if len(i) == 0:
        return np.zeros((0, 2), dtype=np.intp)
    acc = saturated(u, v, tau, a_max)
    h, q, e = brake_barrier(x[i] - x[j], v[i] - v[j], gap, accel)
    da = acc[i] - acc[j]
    lhs = q + e[:, 0] * da[:, 0] + e[:, 1] * da[:, 1] + gamma * h
    bad = lhs * (tau / _ROOT2) < -tol
    return np.column_stack([i[bad], j[bad]]).astype(np.intp)


def stack(rows: Rows, parts: list[tuple[np.ndarray, ...]], n: int,
          replaced: np.ndarray | None = None) -> Rows:
    """``rows`` (with ``dense``) followed by the row columns ``parts``, with their dense matrix
    over the stacked command of n defenders, keys and bit masks; ``replaced`` (n, n) bool: the
    pairs ``i < j`` whose single-integrator rows (``Kind.DEFENDERS``, tag −1) are left out."""
    if replaced is not None and len(rows):
        pair = (rows.kind == int(Kind.DEFENDERS)) & (rows.tag == -1) & (rows.i2 >= 0)
        drop = np.zeros(len(rows), dtype=bool)
        drop[pair] = replaced[rows.i1[pair], rows.i2[pair]]
        if drop.any():
            keep = np.flatnonzero(~drop)
            rows = Rows(rows.i1[keep], rows.i2[keep], rows.a1[keep], rows.a2[keep],
                        rows.b[keep], rows.kind[keep], rows.tag[keep],
                        None if rows.dense is None else rows.dense[keep], rows.keys()[keep],
                        None if rows.bits is None else rows.bits[keep])
    cols = [np.concatenate([p[c] for p in parts]) for c in range(7)]
    i1, i2, a1, a2, b, kind, tag = cols
    i1, i2, kind, tag = (c.astype(np.intp) for c in (i1, i2, kind, tag))
    k = len(b)
    D = np.zeros((k, n + 1, 2))
    r = np.arange(k)
    D[r, i1] = a1
    D[r, np.where(i2 >= 0, i2, n)] = a2
    key = ((kind.astype(np.int64) * 1024 + i1) * 1024 + i2 + 1) * 65536 + tag + 1
    bits = np.left_shift(1, i1) | np.where(i2 >= 0, np.left_shift(1, np.maximum(i2, 0)), 0)
    dense = D[:, :n].reshape(k, 2 * n)
    return Rows(np.concatenate([rows.i1, i1]), np.concatenate([rows.i2, i2]),
                np.concatenate([rows.a1, a1]), np.concatenate([rows.a2, a2]),
                np.concatenate([rows.b, b]), np.concatenate([rows.kind, kind]),
                np.concatenate([rows.tag, tag]),
                None if rows.dense is None else np.concatenate([rows.dense, dense]),
                np.concatenate([rows.keys(), key]),
                None if rows.bits is None or n >= 63 else np.concatenate([rows.bits, bits]))


@dataclass(frozen=True, eq=False)
class ExtraRows:
    """Rows a frame adds to the filter's (``SafetyFilter.filter(…, extra_rows=…)``): the row
    columns ``parts`` and the pairs whose single-integrator rows they replace (``replaced``,
    (n, n) bool over ``i < j``, or None). False when there is nothing to add."""

    parts: list[tuple[np.ndarray, ...]]
    replaced: np.ndarray | None = None

    def __bool__(self) -> bool:
        return bool(self.parts)

    def __call__(self, rows: Rows, n: int) -> Rows:
        return stack(rows, self.parts, n, self.replaced)


def brake_filter(f: SafetyFilter, x: np.ndarray, att: np.ndarray, vel: np.ndarray,
                 holder: int | None, u_nom: np.ndarray, target: np.ndarray | None,
                 force_qp: bool, def_vel: np.ndarray) -> SafetyResult:
    """:meth:`SafetyFilter.filter` with the braking rows of the pairs that need them (module
    docstring); the filter's counters count the frame once (its last solve)."""
    s = f.safety
    x0 = np.asarray(x, dtype=float)
    v = np.asarray(def_vel, dtype=float)
    n = len(x0)
    gap = 2.0 * s.radius + s.margin_defenders
    gamma = s.gains[1]
    args = (gap, s.brake_accel, gamma, s.tau, s.a_max, s.tol)
    un = np.array(u_nom, dtype=float).reshape(n, 2)
    chosen = np.zeros((n, n), dtype=bool)
    u = un
    saved = None
    res = None
    for _ in range(ROUNDS):
        new = failing_pairs(x0, v, u, *args)
        new = new[~chosen[new[:, 0], new[:, 1]]]
        if res is not None and len(new) == 0:
            break
        chosen[new[:, 0], new[:, 1]] = True
        extra = ExtraRows([])
        if chosen.any():  # the pairs' braking rows replace their single-integrator rows
            pairs = np.argwhere(chosen)
            who = np.flatnonzero(chosen.any(axis=0) | chosen.any(axis=1))
            extra = ExtraRows([brake_rows(x0, v, pairs, gap, s.brake_accel, gamma, s.tau),
                               track_rows(v, who, s.tau * s.a_max)], chosen.copy())
        if saved is not None:  # solve again: count the frame once
            f.stats = copy.deepcopy(saved)
        saved = copy.deepcopy(f.stats)
        res = f.filter(x0, att, vel, holder, un, target, force_qp, def_vel, extra_rows=extra)
        u = res.u
    assert res is not None
    return res
