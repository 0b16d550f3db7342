"""The safety filter: one always-feasible QP per control frame over all defenders jointly.

Given every defender's command from a defence (the nominal ``u_nom``, (n, 2)), the filter returns

    u* = argmin_{u, s}  ½‖u − u_nom‖² + Σ_k (w_k s_k + ½ ρ s_k²)
         s.t.  a_k·u + s_k ≥ b_k,  s_k ≥ 0          (one CBF row ḣ ≥ −α h per k, with slack)
               N·uᵢ ≤ vmax cos(π/32)  for each i    (the 32-gon speed limit, hard, no slack)

with the rows of :mod:`controllers.safety_rows`: the boards (the rink outline shrunk by the radius,
corners included), the goal frames, every pair of defenders, every defender–attacker pair (moving
attackers), and the pass cut of every defender the defence paired. ``u = 0, s = max(b, 0)`` is
always feasible, so the QP always has a solution; with the exact (linear) penalty a row is kept
exactly whenever the rows can all hold and its weight exceeds its multiplier (m/s; in practice a
few m/s), and when they cannot, the cheapest rows give way first.

**Priority order** (weights of :class:`SafetyParams`, each tier 10-100x the next):

1. the speed limit ``|uᵢ| ≤ vmax`` — hard, never relaxed;
2. the boards and the goal frames (10⁶) — being pushed into them hurts most and cannot be undone;
3. defender–defender separation (10⁵);
4. defender–attacker no-contact (10⁴) — an attacker faster than ``vmax`` cannot always be escaped;
5. the paper's pass cut (10²) — a tactic, softer than every collision row;
6. staying close to the defence's command (the quadratic cost).

Solved (:mod:`controllers.safety_solve`) by an active-set iteration warm-started from the
previous frame's active rows, which returns only a point meeting the QP's KKT conditions (the
optimum); without a previous frame's rows (or when that does not converge) by Goldfarb and
Idnani's dual method from ``u_nom`` (:mod:`controllers.safety_dual`), certified the same way;
when neither finishes, by piqp's own API (``piqp.SparseSolver``; the module says why the hot path
does not go through qpsolvers, ``SafetyParams(solver="qpsolvers:piqp")`` does), whose point the
active-set iteration then polishes. With numba the whole frame runs compiled
(:mod:`controllers.safety_frame`); this module's numpy path is the reference and the fallback.
What else keeps the filter fast is exact:
when ``u_nom`` already satisfies every row (and the speed limit), it is the QP's unique optimum
(cost 0) and no solver runs; only the connected groups of defenders holding a violated row enter
the QP; the speed polygon's edges are added as needed. A solver error, a missing or non-finite
solution falls back to braking (``u = 0`` for the
defenders of the QP, which keeps every static and defender–defender barrier from decreasing) and
is counted in :attr:`SafetyFilter.stats`.
"""

from __future__ import annotations

import math

import numpy as np

from controllers import safety_active as sa
from controllers import safety_brake as sbk
from controllers import safety_builder as sb
from controllers import safety_frame, safety_jit
from controllers import safety_rows as sr
from controllers import safety_solve as ss
from controllers.cbf import _NORMALS
from controllers.params import Params
from controllers.safety_types import SafetyParams as SafetyParams  # re-exported
from controllers.safety_types import SafetyResult as SafetyResult
from controllers.safety_types import SafetyStats as SafetyStats


def _inward_normals(outline: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    poly = np.ascontiguousarray(outline, dtype=float)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise ValueError(f"SafetyFilter: outline shape {poly.shape}; allowed (K >= 3, 2) finite")
    edge = np.roll(poly, -1, axis=0) - poly
    nxt = np.roll(edge, -1, axis=0)
    turn = edge[:, 0] * nxt[:, 1] - edge[:, 1] * nxt[:, 0]
    if np.any(turn < -1e-12):
        raise ValueError("SafetyFilter: outline must be convex and counter-clockwise "
                         "(the boards' half-planes describe only such an ice)")
    length = np.hypot(edge[:, 0], edge[:, 1])
    if np.any(length <= 0):
        raise ValueError("SafetyFilter: outline has repeated vertices")
    return poly, np.column_stack([-edge[:, 1], edge[:, 0]]) / length[:, None]


_NONE = np.zeros(0, dtype=np.intp)
_NONE.setflags(write=False)


class SafetyFilter:
    """The safety QP of the module docstring; build once per run, call :meth:`filter` per frame.

    Args:
        params: the controller's parameters (``vmax``, and ``d``, ``alpha_gain`` of the pass cut).
        safety: the filter's own settings (default :class:`SafetyParams`).
        outline: (K, 2) convex, counter-clockwise ice outline (the boards' inner face).
        segments: (S, 2, 2) static segments to keep clear of (the goal frames), or None.
    """

    def __init__(self, params: Params, safety: SafetyParams | None = None,
                 outline: np.ndarray | None = None, segments: np.ndarray | None = None) -> None:
        from controllers.geometry import paper_outline

        self.params = params
        self.safety = safety if safety is not None else SafetyParams()
        self.vertices, self.normals = _inward_normals(
            paper_outline() if outline is None else outline)
        seg = np.zeros((0, 2, 2)) if segments is None else np.array(segments, dtype=float)
        if seg.ndim != 3 or seg.shape[1:] != (2, 2) or not np.all(np.isfinite(seg)):
            raise ValueError(f"SafetyFilter: segments shape {seg.shape}; allowed (S, 2, 2) finite")
        self.segments = seg
        self.stats = SafetyStats()
        self._weights = self.safety.weights()
        self._gains = np.array(self.safety.gains)
        self._after_qp = False
        self._warm: tuple[np.ndarray, np.ndarray] = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        self._warm_masks: tuple[tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray,
                                np.ndarray] | None = None
        self._qp_buffers: dict[int, tuple[np.ndarray, ...]] = {}
        self._offsets = np.einsum("kj,kj->k", self.vertices, self.normals)
        sp_ = self.safety
        self._seg_clear = sp_.radius + sp_.post_radius + sp_.margin_boards
        self._seg_a = seg[:, 0]
        self._seg_e = seg[:, 1] - seg[:, 0]
        self._seg_inv = 1.0 / np.maximum(np.einsum("sj,sj->s", self._seg_e, self._seg_e), 1e-300)
        r, prm = sp_.radius, params
        self._builder = sb.RowBuilder(
            self.vertices, self.normals, seg, r + sp_.margin_boards, self._seg_clear,
            2 * r + sp_.margin_defenders, 2 * r + sp_.margin_attackers, sp_.alpha, prm.vmax,
            prm.d, prm.alpha_gain, *sp_.gains[1:])

    def rows(self, x: np.ndarray, att: np.ndarray, vel: np.ndarray, holder: int | None,
             target: np.ndarray) -> sr.Rows:
        """Every CBF row of this frame (:class:`controllers.safety_builder.RowBuilder`)."""
        return self._builder.rows(x, att, vel, target, holder)

    def already_safe(self, x: np.ndarray, att: np.ndarray, vel: np.ndarray,
                     un: np.ndarray) -> bool:
        """Whether ``un`` (within the speed limit) satisfies every collision row, computed on
        whole distance matrices without building the rows (the common case costs a few numpy
        calls). The same test as ``rows.violation(un) <= tol`` on the collision rows: a row
        holds when ``ḣ + α h ≥ −tol·N`` with N its coefficients' norm."""
        s, tol = self.safety, self.safety.tol
        alpha, alpha_d, alpha_a = s.gains
        r = s.radius
        cb = r + s.margin_boards
        if safety_jit.ENABLED:
            return bool(safety_jit.screen(
                x, un, att, vel, self.normals, self._offsets, self._seg_a, self._seg_e,
                self._seg_inv, cb, self._seg_clear, 2 * r + s.margin_defenders,
                2 * r + s.margin_attackers, alpha, alpha_d, alpha_a, tol))
        if ((cb - x @ self.normals.T + self._offsets) * alpha - un @ self.normals.T > tol).any():
            return False
        x0, x1, u0, u1 = x[:, 0], x[:, 1], un[:, 0], un[:, 1]
        if len(x) > 1:
            dx, dy = x0[:, None] - x0[None, :], x1[:, None] - x1[None, :]
            d2 = dx * dx + dy * dy
            rate = 2.0 * (dx * (u0[:, None] - u0[None, :]) + dy * (u1[:, None] - u1[None, :]))
            rate += alpha_d * (d2 - (2 * r + s.margin_defenders) ** 2)
            np.fill_diagonal(rate, np.inf)
            if (-rate > (tol * 2.0 * math.sqrt(2.0)) * np.sqrt(d2)).any():
                return False
        if len(att):
            dx, dy = x0[:, None] - att[None, :, 0], x1[:, None] - att[None, :, 1]
            d2 = dx * dx + dy * dy
            rate = 2.0 * (dx * (u0[:, None] - vel[None, :, 0])
                          + dy * (u1[:, None] - vel[None, :, 1]))
            rate += alpha_a * (d2 - (2 * r + s.margin_attackers) ** 2)
            if (-rate > (2.0 * tol) * np.sqrt(d2)).any():
                return False
        if len(self.segments):
            a, e = self._seg_a, self._seg_e
            t = ((x0[:, None] - a[None, :, 0]) * e[None, :, 0]
                 + (x1[:, None] - a[None, :, 1]) * e[None, :, 1]) * self._seg_inv
            np.clip(t, 0.0, 1.0, out=t)
            dx = x0[:, None] - (a[None, :, 0] + t * e[None, :, 0])
            dy = x1[:, None] - (a[None, :, 1] + t * e[None, :, 1])
            d2 = dx * dx + dy * dy
            rate = 2.0 * (dx * u0[:, None] + dy * u1[:, None])
            rate += alpha * (d2 - self._seg_clear**2)
            if (-rate > (2.0 * tol) * np.sqrt(d2)).any():
                return False
        return True

    def filter(self, x: np.ndarray, att: np.ndarray, vel: np.ndarray, holder: int | None,
               u_nom: np.ndarray, target: np.ndarray | None = None,
               force_qp: bool = False, def_vel: np.ndarray | None = None,
               extra_rows: sbk.ExtraRows | None = None) -> SafetyResult:
        """The safe command for one frame.

        Args:
            x: (n, 2) defender positions; att, vel: (m, 2) present attackers and velocities.
            holder: index of the puck holder in ``att`` or None.
            u_nom: (n, 2) the defence's command. target: (n,) pass-cut receiver per defender
                (index into ``att``, −1 none), or None for no pass-cut rows.
            force_qp: solve the QP even when ``u_nom`` is already safe (tests).
            def_vel: (n, 2) the defenders' velocities; with ``SafetyParams.lookahead`` L > 0
                the rows are those of the predicted positions ``x + L·def_vel`` and
                ``att + L·vel`` (ignored when None or L = 0); with
                ``SafetyParams.brake_accel`` > 0 they also feed the braking rows
                (:func:`controllers.safety_brake.brake_filter`, which passes ``extra_rows``,
                the rows it adds to the frame's).
        """
        if extra_rows is None and self.safety.brake_accel > 0 and def_vel is not None:
            return sbk.brake_filter(self, x, att, vel, holder, u_nom, target, force_qp, def_vel)
        la = self.safety.lookahead
        if la > 0 and def_vel is not None:
            x = x + la * np.asarray(def_vel, dtype=float)
            att = att + la * vel
        n = len(x)
        tgt = (np.full(n, -1, dtype=np.intp) if target is None
               else np.asarray(target, dtype=np.intp))
        un = np.array(u_nom, dtype=float).reshape(n, 2)
        if safety_jit.ENABLED and self.safety.warm_start and not force_qp and not extra_rows:
            # the whole frame compiled (controllers.safety_frame), which checks the inputs
            got = safety_frame.filter_frame(self, x, att, vel, holder, un, tgt)
            if got is not None:
                return got
        else:
            safety_frame.check_finite(x, att, vel, un)
        self.stats.frames += 1
        vmax = self.params.vmax
        fast = np.hypot(un[:, 0], un[:, 1]) > vmax * (1.0 + 1e-12)
        any_fast = bool(fast.any())
        # the screen is a shortcut to the same answer; after a QP frame, the rows are needed
        if not force_qp and not self._after_qp and not any_fast and not extra_rows and \
                self.already_safe(x, att, vel, un):
            tol, ul = self.safety.tol, un.tolist()
            if not any(bh - (ax * ul[i][0] + ay * ul[i][1]) > tol
                       for i, ax, ay, bh in self._builder.passcut(x, att, vel, tgt, holder)):
                return SafetyResult(un, False, False, None, np.zeros(0), _NONE)
        rows = self.rows(x, att, vel, holder, tgt)
        if extra_rows:
            rows = extra_rows(rows, n)
        r0 = rows.b - rows.lhs(un)
        bad = r0 > self.safety.tol
        if not force_qp and not any_fast and not bad.any():
            self._after_qp = False
            return SafetyResult(un, False, False, rows, np.maximum(0.0, r0), _NONE)
        slack = r0
        self.stats.solves += 1
        self._after_qp = True
        movers = np.arange(n) if force_qp else self._qp_set(un, rows, slack, bad, fast)
        um = self._solve(un, rows, movers)
        if um is None:
            u = un.copy()
            self.stats.failures += 1
            u[movers] = 0.0
            return SafetyResult(u, True, True, rows, rows.violation(u), movers)
        if len(movers) == n:  # every defender moved: the solver's own (fresh) array
            u = um
        else:
            u = un.copy()
            u[movers] = um
        speed = np.hypot(u[:, 0], u[:, 1])
        if speed.max(initial=0.0) > vmax:
            over = speed > vmax
            u[over] *= (vmax / speed[over])[:, None]  # solver tolerance only
        slack = rows.violation(u)
        self._count_slack(rows, slack)
        return SafetyResult(u, True, False, rows, slack, movers)

    def _count_slack(self, rows: sr.Rows, slack: np.ndarray) -> None:
        """Add a solved frame's slack to :attr:`stats` (per row kind: the largest, and how many
        rows needed more than ``tol``)."""
        st, tol = self.stats, self.safety.tol
        used = np.flatnonzero(slack)  # (slack ≥ 0) rows without slack change no counter
        for kind, val in zip(rows.kind[used].tolist(), slack[used].tolist(), strict=True):
            if val > st.slack_max[kind]:
                st.slack_max[kind] = val
            if val > tol:
                st.slack_rows[kind] += 1

    def _qp_set(self, un: np.ndarray, rows: sr.Rows, slack: np.ndarray,
                bad: np.ndarray | None = None, fast: np.ndarray | None = None) -> np.ndarray:
        """The defenders the QP must move: every connected component (linked by the
        defender–defender rows) holding a violated row or an over-fast command. Every other
        component's part of the QP is solved by its nominal command at cost 0 (the QP is
        separable across components), so leaving it out is exact. ``bad`` (rows violated beyond
        ``tol``) and ``fast`` (over-fast commands) as the caller computed them, or None."""
        n = len(un)
        if bad is None:
            bad = slack > self.safety.tol
        if fast is None:
            fast = np.hypot(un[:, 0], un[:, 1]) > self.params.vmax * (1.0 + 1e-12)
        if rows.bits is not None and n < 63:  # the violated rows' defenders, as one bit mask
            held = 0
            for bits in rows.bits[bad].tolist():  # few rows: cheaper than a ufunc reduction
                held |= bits
            if fast.any():
                held |= sum(1 << i for i in np.flatnonzero(fast).tolist())
            full = (1 << n) - 1
            if held == full:  # every defender holds a violated row: all of them move
                return np.arange(n, dtype=np.intp)
            # the components holding them: grow the mask by every pair row touching it (a
            # pair row's bits are its two defenders) until no pair row crosses its border
            links = rows.bits[rows.i2 >= 0].tolist()
            grown = True
            while grown and held != full:
                grown = False
                for link in links:
                    if link & held and link & ~held:
                        held |= link
                        grown = True
            if held == full:
                return np.arange(n, dtype=np.intp)
            return np.array([i for i in range(n) if (held >> i) & 1], dtype=np.intp)
        hit = np.zeros(n + 1, dtype=bool)  # the last entry takes the rows' i2 = −1
        hit[rows.i1[bad]] = True
        hit[rows.i2[bad]] = True
        hit = hit[:n] | fast
        if hit.all():  # every defender holds a violated row: all of them move
            return np.arange(n, dtype=np.intp)
        return ss.components(n, rows.i1, rows.i2, np.flatnonzero(hit).tolist())

    def _solve(self, un: np.ndarray, rows: sr.Rows, movers: np.ndarray) -> np.ndarray | None:
        """The QP over the defenders ``movers`` (their rows only). First the active-set solve
        started from the previous frame's active rows (:func:`controllers.safety_solve.
        active_set`, certified by the KKT conditions); when it does not converge, the solver of
        ``SafetyParams.solver`` with the speed polygon's edges added as they are needed
        (constraint generation: a solution of the QP with a subset of edges that satisfies all 32
        is the solution of the full QP). Returns u of the movers, None when the solver failed."""
        n = len(un)
        if rows.dense is not None and len(movers) == n and rows.dense.shape[1] == 2 * n:
            A, b, w, keys = self._dense_all(rows, n)
        else:
            A, b, w, keys = self.dense(rows, movers)
        u0 = un.reshape(-1) if len(movers) == n else un[movers].ravel()
        rho = self.safety.slack_quadratic
        warm, last = self._warm, self._warm_masks
        if last is not None and last[0] is warm and len(last[1]) == len(keys) and bool(
                (last[1] == keys).all()):  # the previous frame's rows: its masks (keys unique)
            E0, V0 = last[2], last[3]
        else:
            E0, V0 = ss.member(keys, warm[0]), ss.member(keys, warm[1])
        if self.safety.warm_start:  # the previous frame's rows, else the dual method
            warm_ok = bool(E0.any() or V0.any())
            got = sa.solve(A, b, w, rho, u0, E0, V0) if warm_ok else None
            cold = got is None
            got = sa.solve_cold(A, b, w, rho, u0) if cold else got
            if got is not None:
                self._set_warm(keys, got[1], got[2])
                self.stats.dual += cold
                self.stats.active_set += not cold
                return got[0].reshape(-1, 2)
        z = self._generated(un, rows, movers)
        if z is not None:
            # polish: the active-set solve from piqp's active rows gives the exact optimum
            # (piqp's point is within ~1e-5 m/s of it, with slack weights up to 1e6)
            r = b - A @ z.ravel()
            at = np.abs(r) <= 1e-5 * (1.0 + float(np.max(np.abs(b), initial=0.0)))
            V = (r > 0) & ~at & np.isfinite(w)
            got = sa.solve(A, b, w, rho, u0, at, V)
            if got is not None:
                z = got[0].reshape(-1, 2)
                at, V = got[1], got[2]
            self._set_warm(keys, at, V)
        return z

    def _set_warm(self, keys: np.ndarray, E: np.ndarray, V: np.ndarray) -> None:
        """Keep the active rows (E) and the violated soft rows (V) for the next frame's start,
        by key, and as masks over this frame's keys (reused when the next frame has the same)."""
        self._warm = (np.sort(keys[E]), np.sort(keys[V]))
        self._warm_masks = (self._warm, keys.copy(), E, V)

    def _dense_all(self, rows: sr.Rows, n: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`dense` when every defender moves, the polygon edges first: written into
        buffers kept per team size whose polygon part is filled once (valid until the next
        frame; the same rows as :meth:`dense`, in another order)."""
        k = len(rows)
        P = len(_NORMALS) * n
        got = self._qp_buffers.get(n)
        if got is None or len(got[1]) < P + k:
            pb, pw, pk, poly = ss._polygon_rows(n, np.arange(n), self.params.vmax)
            size = P + max(k, 2 * len(got[1]) - P if got is not None else 256)
            bufs: tuple[np.ndarray, ...] = (np.zeros((size, 2 * n)), np.zeros(size),
                                            np.zeros(size), np.zeros(size, dtype=np.int64))
            for buf, part in zip(bufs, (poly, pb, pw, pk), strict=True):
                buf[:P] = part
            got = bufs
            self._qp_buffers[n] = got
        A, b, w, keys = (arr[:P + k] for arr in got)
        A[P:] = rows.dense
        b[P:] = rows.b
        np.take(self._weights, rows.kind, out=w[P:])
        keys[P:] = rows.keys()
        return A, b, w, keys

    def _generated(self, un: np.ndarray, rows: sr.Rows, movers: np.ndarray
                   ) -> np.ndarray | None:
        """The movers' QP by the solver of ``SafetyParams.solver``, the speed polygon's edges
        generated as needed (:func:`controllers.safety_solve.generated`); None on failure."""
        return ss.generated(lambda e: self.dense(rows, movers, e), un[movers],
                            self.params.vmax, self._call)

    def _call(self, A: np.ndarray, b: np.ndarray, w: np.ndarray,
              u0: np.ndarray) -> np.ndarray | None:
        return ss.solve_with(A, b, w, self.safety.slack_quadratic, u0, self.safety.solver)

    def dense(self, rows: sr.Rows, movers: np.ndarray, edges: list[np.ndarray] | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The QP of the defenders ``movers`` as dense ``A u ≥ b`` with slack weights and row
        keys (:func:`controllers.safety_solve.dense_qp`)."""
        return ss.dense_qp(rows, movers, self._weights, self.params.vmax, edges)
