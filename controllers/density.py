"""The density phi(q) of paper section 5.1 (eqs. 21-29 and Alg. 3).

phi is the sum of one weight per attacker and one for the goal:

* weight centre of attacker i (eq. 21): ``P_wi = P_i + o * (P_goal - P_i)/|P_goal - P_i| + Pdot_i``
  (``o`` = 1 m; an attacker exactly on the goal point gets the unit vector 0);
* each weight is the normalised 2-D Gaussian pdf with covariance ``sigma2 * I`` (eq. 22). All
  weights share one covariance, so the normalisation ``1 / (2 pi sigma2)`` is a common factor: it
  scales every cell mass alike and leaves centroids and commands unchanged;
* attacker weights * distance gain ``max(0, (25 - |P_goal - q|) / 25)`` (eq. 23, clamped: a density
  is >= 0) and * ``p`` inside the house area Y (eqs. 24-27);
* the goal weight is the Gaussian at ``P_goal`` * ``1.5 p`` inside Y and 0 outside (eq. 27). Eq. 23
  defines the distance gain for ``i in {1..n}`` only, so the goal weight carries none;
* Alg. 3 (puck holder ``pu`` with ``x_pu <= 10``): every other attacker's weight * 0.1 on the puck
  holder's side of ``y = 15`` and * 0.05 on the far side; the goal weight kept only on the puck
  holder's side and ``x < 10`` (lower case: ``y < 15``; upper case: ``y > 15``). "i != J" of Alg. 3
  is read as i != pu: the puck holder's own weight is never lowered;
* blue-line box (eq. 28): non-puck-holder attacker weights * 0.1 inside the closed box;
* zero for ``x > 30`` (eq. 29) and off the ice Q (the rink's outline polygon).

Without a puck holder Alg. 3 does nothing and every attacker counts as a non-puck-holder for the
blue-line gain. :func:`phi_points` evaluates this plainly at arbitrary points; :class:`DensityGrid`
evaluates the same maths on the controller's grid with every static factor precomputed and the
Gaussians separated, ``exp(-|q-c|^2/2v) = exp(-(x-cx)^2/2v) exp(-(y-cy)^2/2v)``.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np

from controllers.geometry import (
    DensityGeometry,
    GridLayout,
    grid_in_polygon,
    paper_outline,
    points_in_polygon,
)
from controllers.params import Params


class Alg3Case(Enum):
    """Which branch of Alg. 3 the puck holder's position selects."""

    NONE = 0
    """No puck holder, or ``x_pu > 10``: nothing changes."""
    LOWER = 1
    """``x_pu <= 10`` and ``y_pu <= 15``."""
    UPPER = 2
    """``x_pu <= 10`` and ``y_pu > 15``."""


def check_attackers(
    attackers: np.ndarray, attacker_vel: np.ndarray, puck_holder: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Validate and return ``attackers`` (m, 2) and ``attacker_vel`` (m, 2) as float arrays.

    Raises:
        ValueError: wrong shape, a non-finite value, or ``puck_holder`` not None / in [0, m).
    """
    att = np.asarray(attackers, dtype=float)
    vel = np.asarray(attacker_vel, dtype=float)
    if att.size == 0:
        att = att.reshape(0, 2)
    if vel.size == 0:
        vel = vel.reshape(0, 2)
    if att.ndim != 2 or att.shape[1] != 2:
        raise ValueError(f"attackers: shape {att.shape}; allowed (m, 2)")
    if vel.shape != att.shape:
        raise ValueError(f"attacker_vel: shape {vel.shape}; allowed {att.shape} like attackers")
    for name, arr in (("attackers", att), ("attacker_vel", vel)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: non-finite value(s) in rows "
                             f"{np.flatnonzero(~np.all(np.isfinite(arr), axis=1)).tolist()}; "
                             "allowed finite numbers only (drop absent attackers first)")
    if puck_holder is not None:
        if isinstance(puck_holder, bool) or not isinstance(puck_holder, int | np.integer):
            raise ValueError(f"puck_holder: got {puck_holder!r}; allowed None or an int index")
        if not 0 <= puck_holder < len(att):
            raise ValueError(f"puck_holder: got {puck_holder}; allowed None or 0..{len(att) - 1}")
    return att, vel


def alg3_case(
    attackers: np.ndarray, puck_holder: int | None, geometry: DensityGeometry,
    puck: np.ndarray | None = None,
) -> Alg3Case:
    """The branch of Alg. 3 selected by the puck holder's position, or, without a holder, by
    ``puck`` (the puck in flight, :attr:`Params.puck_in_flight`) when given."""
    if puck_holder is None:
        if puck is None:
            return Alg3Case.NONE
        x_pu, y_pu = float(puck[0]), float(puck[1])
    else:
        x_pu, y_pu = attackers[puck_holder]
    if x_pu <= geometry.alg3_x:
        return Alg3Case.LOWER if y_pu <= geometry.alg3_y else Alg3Case.UPPER
    return Alg3Case.NONE


def weight_centres(
    attackers: np.ndarray, attacker_vel: np.ndarray, geometry: DensityGeometry
) -> np.ndarray:
    """Eq. 21: ``P_wi = P_i + o (P_goal - P_i)/|P_goal - P_i| + Pdot_i``; at the goal the unit
    vector is 0."""
    att = np.asarray(attackers, dtype=float).reshape(-1, 2)
    to_goal = np.asarray(geometry.goal) - att
    dist = np.hypot(to_goal[:, 0], to_goal[:, 1])
    unit = np.zeros_like(to_goal)
    np.divide(to_goal, dist[:, None], out=unit, where=dist[:, None] > 0)
    return att + geometry.goal_offset * unit + np.asarray(attacker_vel, dtype=float).reshape(-1, 2)


def distance_gain(points: np.ndarray, geometry: DensityGeometry) -> np.ndarray:
    """Eq. 23 with the clamp: ``max(0, (R - |P_goal - q|) / R)``, R = 25 m on the paper rink."""
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    r = geometry.distance_radius
    dist = np.hypot(q[:, 0] - geometry.goal[0], q[:, 1] - geometry.goal[1])
    return np.maximum(0.0, (r - dist) / r)


def alg3_attacker_gain(
    points: np.ndarray, case: Alg3Case, params: Params, geometry: DensityGeometry
) -> np.ndarray:
    """Alg. 3's gain on a non-puck-holder attacker weight at ``points``."""
    y = np.asarray(points, dtype=float).reshape(-1, 2)[:, 1]
    near, far = params.alg3_near_gain, params.alg3_far_gain
    if case is Alg3Case.LOWER:
        return np.where(y < geometry.alg3_y, near, far)
    if case is Alg3Case.UPPER:
        return np.where(y >= geometry.alg3_y, near, far)
    return np.ones_like(y)


def alg3_goal_kept(points: np.ndarray, case: Alg3Case, geometry: DensityGeometry) -> np.ndarray:
    """Alg. 3: where the goal weight is kept (True) rather than zeroed."""
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    x, y = q[:, 0], q[:, 1]
    if case is Alg3Case.LOWER:
        return (y < geometry.alg3_y) & (x < geometry.alg3_x)
    if case is Alg3Case.UPPER:
        return (y > geometry.alg3_y) & (x < geometry.alg3_x)
    return np.ones(len(q), dtype=bool)


def gaussian(points: np.ndarray, centre: np.ndarray, variance: float) -> np.ndarray:
    """Normalised isotropic 2-D Gaussian pdf ``N(q; centre, variance * I)`` (eq. 22)."""
    q = np.asarray(points, dtype=float).reshape(-1, 2)
    d2 = (q[:, 0] - centre[0]) ** 2 + (q[:, 1] - centre[1]) ** 2
    return np.exp(-d2 / (2.0 * variance)) / (2.0 * math.pi * variance)


def phi_points(
    q: np.ndarray,
    attackers: np.ndarray,
    attacker_vel: np.ndarray,
    puck_holder: int | None,
    params: Params | None = None,
    geometry: DensityGeometry | None = None,
    outline: np.ndarray | None = None,
    puck: np.ndarray | None = None,
) -> np.ndarray:
    """phi at arbitrary points ``q`` (N, 2), written plainly from eqs. 21-29 and Alg. 3.

    ``puck`` (2,): without a puck holder, Alg. 3's case is chosen by this point (the puck in
    flight) and every attacker's weight takes its gain (no attacker is the holder).

    ``params`` defaults to the paper's, ``geometry`` to ``DensityGeometry.paper(params)``, and
    ``outline`` (the ice Q) to the paper rink's; pass all three for another rink. Returns (N,)
    float64.
    """
    prm = params if params is not None else Params()
    geom = geometry if geometry is not None else DensityGeometry.paper(prm)
    poly = outline if outline is not None else paper_outline()
    att, vel = check_attackers(attackers, attacker_vel, puck_holder)
    pts = np.asarray(q, dtype=float).reshape(-1, 2)
    var = geom.variance(prm.sigma2)
    case = alg3_case(att, puck_holder, geom, puck)
    house = geom.in_house(pts)
    blue = geom.in_blue_box(pts)
    gain_d = distance_gain(pts, geom)

    phi = np.zeros(len(pts))
    for i, centre in enumerate(weight_centres(att, vel, geom)):
        w = gaussian(pts, centre, var) * gain_d  # W*_i, eq. 23
        w = np.where(house, w * prm.p, w)  # W**_i, eq. 27
        if i != puck_holder:
            w = w * alg3_attacker_gain(pts, case, prm, geom)  # W***_i, Alg. 3
            w = np.where(blue, w * prm.blue_gain, w)  # W****_i, eq. 28
        phi += w
    w_goal = gaussian(pts, np.asarray(geom.goal), var)
    w_goal = np.where(house, w_goal * prm.goal_house_gain * prm.p, 0.0)  # eq. 27
    w_goal = np.where(alg3_goal_kept(pts, case, geom), w_goal, 0.0)  # Alg. 3
    phi += w_goal
    phi[pts[:, 0] > geom.half_x] = 0.0  # eq. 29
    phi[~points_in_polygon(pts, poly)] = 0.0  # q in Q only
    return phi


class DensityGrid:
    """phi on the controller's cell-centred grid, fast (same maths as :func:`phi_points`).

    The grid (:class:`GridLayout`, spacing ``params.grid``) spans x in [min x of the outline,
    ``geometry.half_x``] and the rink's full y range. Everything that does not depend on the
    attackers is computed once: ``F`` = ice and half-line mask * distance gain * house gain, and
    per Alg. 3 case the whole goal term. Alg. 3's attacker gain depends on y only and the
    blue-line box is a rectangle, so a frame is

        phi = F * (L @ R) + goal_case,   L[:, i] = a_case(y) g_y,i,   R[i, :] = g_x,i

    with the separable Gaussians ``g_x,i(x) g_y,i(y)`` (the puck holder's column without the
    gain), the box's sub-rectangle recomputed with the blue gain. The 1-D Gaussian factors are
    floored at ``exp(-27)`` (2e-12 of their peak): phi stays > 0 wherever ``F`` is, and float32
    products never go subnormal. Arrays are float32 (ample for 1 cm centroids) and stored
    column-major: ``phi`` has shape (ny, nx) with each column (one x) contiguous, which is what
    :func:`controllers.coverage.cell_mass_centroid` sums along.
    """

    def __init__(
        self,
        outline: np.ndarray | None = None,
        params: Params | None = None,
        geometry: DensityGeometry | None = None,
    ) -> None:
        self.params = params if params is not None else Params()
        self.geometry = geometry if geometry is not None else DensityGeometry.paper(self.params)
        self.outline = np.asarray(outline if outline is not None else paper_outline(), dtype=float)
        prm, geom = self.params, self.geometry
        lo, hi = self.outline.min(axis=0), self.outline.max(axis=0)
        self.layout = GridLayout.covering(lo[0], geom.half_x, lo[1], hi[1], prm.grid)
        lay = self.layout
        pts = lay.points()
        on = grid_in_polygon(lay.xs, lay.ys, self.outline) & (pts[:, 0] <= geom.half_x)
        house = geom.in_house(pts)
        base = on * distance_gain(pts, geom) * np.where(house, prm.p, 1.0)
        w_goal = on * gaussian(pts, np.asarray(geom.goal), geom.variance(prm.sigma2))
        w_goal *= np.where(house, prm.goal_house_gain * prm.p, 0.0)
        var = geom.variance(prm.sigma2)
        self._inv2var = 1.0 / (2.0 * var)
        # (nx, ny) C-contiguous == (ny, nx) column-major; the Gaussians' 1/(2 pi var) lives in F
        self._base_t = _transposed(base / (2.0 * math.pi * var), lay.shape)
        row_pts = np.column_stack([np.zeros(lay.ny), lay.ys])
        self._row_gain: dict[Alg3Case, np.ndarray] = {}
        self._goal: dict[Alg3Case, tuple[slice, slice, np.ndarray]] = {}
        for case in Alg3Case:
            self._row_gain[case] = alg3_attacker_gain(row_pts, case, prm, geom).astype(np.float32)
            goal_t = _transposed(w_goal * alg3_goal_kept(pts, case, geom), lay.shape)
            cols, rows = np.nonzero(goal_t)  # the goal term lives in the house only
            box = (slice(0, 0), slice(0, 0))
            if len(cols):
                box = (slice(cols.min(), cols.max() + 1), slice(rows.min(), rows.max() + 1))
            self._goal[case] = (*box, np.ascontiguousarray(goal_t[box]))
        x0, x1, y0, y1 = geom.blue_box
        cols = np.flatnonzero((lay.xs >= x0) & (lay.xs <= x1))
        rows = np.flatnonzero((lay.ys >= y0) & (lay.ys <= y1))
        self._box = (slice(0, 0), slice(0, 0))
        if len(cols) and len(rows):
            self._box = (slice(cols[0], cols[-1] + 1), slice(rows[0], rows[-1] + 1))
        self._coords = np.zeros((2, max(lay.nx, lay.ny)), dtype=np.float32)  # padded x; y
        self._coords[0, :lay.nx] = lay.xs
        self._coords[1, :lay.ny] = lay.ys
        self._goal_xy = np.asarray(geom.goal, dtype=float)
        self._box_gains: dict[tuple[int, int | None], np.ndarray] = {}
        self._alg3: dict[tuple[Alg3Case, int, int | None], np.ndarray] = {}

    def empty(self) -> np.ndarray:
        """An uninitialised (ny, nx) column-major float32 array to pass as ``out``."""
        return np.empty((self.layout.nx, self.layout.ny), dtype=np.float32).T

    def phi(
        self,
        attackers: np.ndarray,
        attacker_vel: np.ndarray,
        puck_holder: int | None,
        out: np.ndarray | None = None,
        puck: np.ndarray | None = None,
    ) -> np.ndarray:
        """phi on the grid, a (ny, nx) float32 array (row = y, column-major storage).

        Written into ``out`` (from :meth:`empty`) if given; ``puck`` as in :func:`phi_points`.

        Raises:
            ValueError: bad attackers / velocities / puck holder, or an unsuitable ``out``.
        """
        att, vel = check_attackers(attackers, attacker_vel, puck_holder)
        lay = self.layout
        if out is None:
            out = self.empty()
        elif (out.shape != lay.shape or out.dtype != np.float32
              or not out.T.flags.c_contiguous):
            raise ValueError(f"DensityGrid.phi: out must be a column-major float32 {lay.shape} "
                             "array (see DensityGrid.empty)")
        if puck is not None:
            puck = np.asarray(puck, dtype=float)
            if puck.shape != (2,) or not np.all(np.isfinite(puck)):
                raise ValueError(f"DensityGrid.phi: puck {puck!r}; allowed a finite (x, y)")
        return self.phi_unchecked(att, vel, puck_holder, out, puck)

    def phi_unchecked(
        self, att: np.ndarray, vel: np.ndarray, puck_holder: int | None, out: np.ndarray,
        puck: np.ndarray | None = None,
    ) -> np.ndarray:
        """:meth:`phi` for inputs already validated (a :class:`controllers.command.State`);
        ``puck`` as in :func:`phi_points`."""
        out_t = out.T
        nx, ny, m = self.layout.nx, self.layout.ny, len(att)
        case = alg3_case(att, puck_holder, self.geometry, puck)
        gc, gr, goal = self._goal[case]
        if m == 0:
            out_t.fill(0.0)
            out_t[gc, gr] = goal
            return out
        # weight centres (eq. 21)
        to_goal = self._goal_xy - att
        dist = np.hypot(to_goal[:, 0], to_goal[:, 1])
        centres = att + vel
        if dist.all():
            scale = self.geometry.goal_offset / dist
        else:  # an attacker on the goal point: unit vector 0
            scale = np.divide(self.geometry.goal_offset, dist, out=np.zeros(m), where=dist > 0)
        centres += to_goal * scale[:, None]
        # 1-D Gaussian factors exp(-(q - c)^2 / 2 var), exponent capped at 27 (class docstring);
        # x (row 0) and y (row 1) side by side, padded to the longer axis, in one call each
        ex = np.empty((m, *self._coords.shape), dtype=np.float32)
        np.subtract(self._coords, centres[:, :, None], out=ex)  # float64 maths, float32 out
        ex *= ex
        ex *= -self._inv2var
        np.maximum(ex, -27.0, out=ex)
        np.exp(ex, out=ex)
        right, left = ex[:, 0, :nx].T, ex[:, 1, :ny]  # R^T (nx, m), L^T (m, ny)
        if case is not Alg3Case.NONE:  # Alg. 3 gain of the others' weights, a function of y
            left *= self._alg3_gains(case, m, puck_holder)
        np.matmul(right, left, out=out_t)
        cols, rows = self._box
        if cols.stop > cols.start:  # blue-line box: the others' weights * blue_gain
            np.matmul(right[cols], left[:, rows] * self._box_gain(m, puck_holder),
                      out=out_t[cols, rows])
        out_t *= self._base_t
        out_t[gc, gr] += goal
        return out


    def _alg3_gains(self, case: Alg3Case, m: int, puck_holder: int | None) -> np.ndarray:
        """(m, ny) Alg. 3 gains of the attackers' y factors: the case's row gain for all but the
        puck holder, whose row is 1 (its weight is never lowered); cached."""
        key = (case, m, puck_holder)
        got = self._alg3.get(key)
        if got is None:
            if len(self._alg3) > 64:
                self._alg3.clear()
            got = np.repeat(self._row_gain[case][None, :], m, axis=0)
            if puck_holder is not None:
                got[puck_holder] = 1.0
            got.setflags(write=False)
            self._alg3[key] = got
        return got

    def _box_gain(self, m: int, puck_holder: int | None) -> np.ndarray:
        """(m, 1) blue-line gains (eq. 28): ``blue_gain`` for all but the puck holder (cached)."""
        key = (m, puck_holder)
        got = self._box_gains.get(key)
        if got is None:
            if len(self._box_gains) > 64:
                self._box_gains.clear()
            got = np.full((m, 1), self.params.blue_gain, dtype=np.float32)
            if puck_holder is not None:
                got[puck_holder] = 1.0
            got.setflags(write=False)
            self._box_gains[key] = got
        return got


def _transposed(values: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Row-major (ny*nx,) values as a C-contiguous (nx, ny) float32 array."""
    return np.ascontiguousarray(values.reshape(shape).T, dtype=np.float32)
