"""Plane geometry the controller needs: the rink outline, point-in-polygon, the density's constants
as positions on a rink (:class:`DensityGeometry`) and the cell grid the density lives on
(:class:`GridLayout`).

Pure numpy. The rink outline built here is the single outline used both for the physics boards
(:mod:`rink_sim.sim.world`) and for the controller's ice mask Q.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from controllers.params import Params

PAPER_RINK = (61.0, 30.0, 8.5)
"""The paper's rink: length, width, corner radius [m]."""


def rounded_rectangle(
    length: float, width: float, radius: float, segments_per_arc: int = 16
) -> np.ndarray:
    """Outline of a ``length`` × ``width`` rectangle with corners rounded to ``radius``.

    The rectangle spans ``[0, length] × [0, width]``. Returns a (K, 2) float array of vertices in
    counter-clockwise order, the first vertex not repeated at the end; each quarter-circle corner is
    approximated by ``segments_per_arc`` chords whose vertices lie exactly on the arc.
    """
    if not (length > 0 and width > 0):
        raise ValueError(f"rounded_rectangle: length and width must be > 0, got {length}, {width}")
    if not 0 <= radius <= min(length, width) / 2:
        raise ValueError(
            f"rounded_rectangle: radius must be in [0, {min(length, width) / 2}], got {radius}"
        )
    if segments_per_arc < 1:
        raise ValueError(
            f"rounded_rectangle: segments_per_arc must be >= 1, got {segments_per_arc}"
        )
    if radius == 0:
        return np.array([[0.0, 0.0], [length, 0.0], [length, width], [0.0, width]])
    r = radius
    # corner centres, in counter-clockwise order starting bottom-right
    centres = [(length - r, r), (length - r, width - r), (r, width - r), (r, r)]
    starts = [-np.pi / 2, 0.0, np.pi / 2, np.pi]
    pts = []
    for (cx, cy), a0 in zip(centres, starts, strict=True):
        a = a0 + np.linspace(0.0, np.pi / 2, segments_per_arc + 1)
        pts.append(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))
    out = np.vstack(pts)
    # drop exact duplicates (radius == half a side makes straight edges vanish)
    keep = np.ones(len(out), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(out, axis=0)) > 1e-12, axis=1)
    if np.all(np.abs(out[-1] - out[0]) <= 1e-12):
        keep[-1] = False
    return out[keep]


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of ``points`` (N, 2) lie inside ``polygon`` (K, 2)?

    Points exactly on an edge may fall on either side; callers that need a margin should shrink the
    polygon or test distances instead. Returns an (N,) bool array.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    poly = np.asarray(polygon, dtype=float)
    x1, y1 = poly[:, 0][None, :], poly[:, 1][None, :]
    x2, y2 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    out = np.empty(len(pts), dtype=bool)
    step = max(1, 2_000_000 // max(1, len(poly)))  # bound the (N, K) temporaries' memory
    for start in range(0, len(pts), step):
        x = pts[start:start + step, 0][:, None]
        y = pts[start:start + step, 1][:, None]
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside = np.logical_and(crosses, x < x_at)
        out[start:start + step] = np.count_nonzero(inside, axis=1) % 2 == 1
    return out


def grid_in_polygon(xs: np.ndarray, ys: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """:func:`points_in_polygon` of the grid of every ``(x, y)`` for x in ``xs``, y in ``ys``,
    in row-major order (y outer, x inner; :meth:`GridLayout.points`), the same booleans.

    An edge's crossing abscissa depends on the row only, so it is formed once per row, with the
    very operations :func:`points_in_polygon` applies per point, and the crossings to a point's
    right are counted by a binary search in the row's sorted crossings instead of by one
    comparison per point and edge: a rink-sized grid in ~3 ms instead of ~90."""
    xs = np.asarray(xs, dtype=float)
    ys = np.asarray(ys, dtype=float)
    poly = np.asarray(polygon, dtype=float)
    x1, y1 = poly[:, 0], poly[:, 1]
    x2, y2 = np.roll(x1, -1), np.roll(y1, -1)
    out = np.empty((len(ys), len(xs)), dtype=bool)
    for r, y in enumerate(ys):
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = x1[crosses] + (y - y1[crosses]) * (x2[crosses] - x1[crosses]) \
                / (y2[crosses] - y1[crosses])
        x_at.sort()
        right = len(x_at) - np.searchsorted(x_at, xs, side="right")  # crossings with x < x_at
        out[r] = right % 2 == 1
    return out.reshape(-1)


def paper_outline() -> np.ndarray:
    """The ice Q of the paper's rink: ``rounded_rectangle(61, 30, 8.5)``."""
    return rounded_rectangle(*PAPER_RINK)


HalfPlane = tuple[float, float, float]
"""``(a, b, c)``: the closed half-plane ``a*x + b*y + c >= 0``."""


@dataclass(frozen=True)
class DensityGeometry:
    """The paper's positional density constants (eqs. 21-29, Alg. 3) placed on one rink.

    A paper position ``q_p`` maps to ``q_r = s*q_p + t`` with ``s = (half_x - G_r.x) / (30 - 6)``
    and ``t = G_r - s*G_p`` (docs/ARCHITECTURE.md); paper lengths scale by ``s``. On the paper rink
    ``s == 1`` and ``t == 0`` exactly, so every constant is reproduced bit for bit.

    Attributes:
        goal: density goal point ``P_goal`` (eq. 21). scale: ``s``. half_x: the half line (eq. 29).
        goal_offset: weight centres lie this far goal-side of an attacker (eq. 21).
        distance_radius: ``R`` of the distance gain ``max(0, (R - |P_goal - q|) / R)`` (eq. 23).
        house_centre, house_radius: the circle of the house area Y (eq. 26).
        house_lines: the two wedge lines (eqs. 24-25) as half-planes that contain Y; on the paper
            rink ``x + y - 20 >= 0`` (above ``y = -x + 20``) and ``x - y + 10 >= 0`` (below
            ``y = x + 10``): a 90 degree wedge with apex (5, 15), opening towards +x.
        alg3_x, alg3_y: Alg. 3's ``x <= 10`` threshold and ``y = 15`` split.
        blue_box: ``(x_lo, x_hi, y_lo, y_hi)`` of the blue-line box (eq. 28).
    """

    goal: tuple[float, float]
    scale: float
    half_x: float
    goal_offset: float
    distance_radius: float
    house_centre: tuple[float, float]
    house_radius: float
    house_lines: tuple[HalfPlane, HalfPlane]
    alg3_x: float
    alg3_y: float
    blue_box: tuple[float, float, float, float]

    @classmethod
    def paper(cls, params: Params | None = None) -> DensityGeometry:
        """The constants on the paper's own rink (the identity mapping)."""
        prm = params if params is not None else Params()
        return cls.mapped(prm.goal, prm.half_line, prm)

    @classmethod
    def mapped(
        cls, goal_xy: tuple[float, float] | np.ndarray, half_x: float, params: Params | None = None
    ) -> DensityGeometry:
        """The paper's constants (taken from ``params``, default :class:`Params`) on a rink with
        density goal point ``goal_xy`` and half line ``x = half_x``.

        Raises:
            ValueError: ``goal_xy`` is not two finite numbers or ``half_x <= goal_xy[0]``.
        """
        prm = params if params is not None else Params()
        g = tuple(float(v) for v in np.asarray(goal_xy, dtype=float).reshape(-1))
        if len(g) != 2 or not all(math.isfinite(v) for v in g):
            raise ValueError(
                f"DensityGeometry.mapped: goal_xy = {goal_xy!r}; allowed 2 finite numbers"
            )
        if not (math.isfinite(half_x) and half_x > g[0]):
            raise ValueError(f"DensityGeometry.mapped: half_x = {half_x!r}; allowed a finite x "
                             f"greater than the goal point's x = {g[0]}")
        gp = prm.goal
        s = (float(half_x) - g[0]) / (prm.half_line - gp[0])
        tx, ty = g[0] - s * gp[0], g[1] - s * gp[1]

        def pt(q: tuple[float, float]) -> tuple[float, float]:
            return (s * q[0] + tx, s * q[1] + ty)

        def line(a: float, b: float, c: float) -> HalfPlane:
            # a*x_p + b*y_p + c >= 0 with q_p = (q_r - t) / s
            #   <=>  a*x_r + b*y_r + (s*c - a*tx - b*ty) >= 0   (s > 0)
            return (a, b, s * c - (a * tx + b * ty))

        (m1, b1), (m2, b2) = prm.house_line_falling, prm.house_line_rising
        bx0, bx1, by0, by1 = prm.blue_box
        return cls(
            goal=g,  # type: ignore[arg-type]
            scale=s,
            half_x=float(half_x),
            goal_offset=s * prm.goal_offset,
            distance_radius=s * prm.distance_radius,
            house_centre=pt(prm.house_centre),
            house_radius=s * prm.house_radius,
            house_lines=(line(-m1, 1.0, -b1), line(m2, -1.0, b2)),
            alg3_x=s * prm.alg3_x + tx,
            alg3_y=s * prm.alg3_y + ty,
            blue_box=(s * bx0 + tx, s * bx1 + tx, s * by0 + ty, s * by1 + ty),
        )

    def variance(self, sigma2: float) -> float:
        """The Gaussians' variance on this rink: ``s**2 * sigma2`` (eq. 22, a paper area)."""
        return self.scale**2 * sigma2

    def in_house(self, points: np.ndarray) -> np.ndarray:
        """Which of ``points`` (N, 2) lie in the house area Y (eqs. 24-26); boundaries are in."""
        q = np.asarray(points, dtype=float).reshape(-1, 2)
        x, y = q[:, 0], q[:, 1]
        cx, cy = self.house_centre
        inside = (x - cx) ** 2 + (y - cy) ** 2 <= self.house_radius**2
        for a, b, c in self.house_lines:
            inside &= a * x + b * y + c >= 0
        return inside

    def in_blue_box(self, points: np.ndarray) -> np.ndarray:
        """Which of ``points`` (N, 2) lie in the closed blue-line box (eq. 28)."""
        q = np.asarray(points, dtype=float).reshape(-1, 2)
        x0, x1, y0, y1 = self.blue_box
        return (q[:, 0] >= x0) & (q[:, 0] <= x1) & (q[:, 1] >= y0) & (q[:, 1] <= y1)


@dataclass(frozen=True)
class GridLayout:
    """A cell-centred grid of ``ny`` rows (y) by ``nx`` columns (x), spacing ``h``, lower-left
    corner ``(x0, y0)``. Arrays on it have shape (ny, nx), row = y; cell (r, c) has centre
    ``(x0 + (c + 0.5) h, y0 + (r + 0.5) h)``.
    """

    x0: float
    y0: float
    h: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.h) and self.h > 0):
            raise ValueError(f"GridLayout.h: got {self.h!r}; allowed a finite spacing > 0")
        if self.nx < 1 or self.ny < 1:
            raise ValueError(f"GridLayout: nx = {self.nx}, ny = {self.ny}; allowed >= 1")

    @classmethod
    def covering(cls, x_min: float, x_max: float, y_min: float, y_max: float,
                 h: float) -> GridLayout:
        """The smallest such grid whose cells cover ``[x_min, x_max] x [y_min, y_max]``."""
        if not (x_max > x_min and y_max > y_min):
            raise ValueError(f"GridLayout.covering: empty box x [{x_min}, {x_max}], "
                             f"y [{y_min}, {y_max}]")
        nx = max(1, math.ceil((x_max - x_min) / h - 1e-9))
        ny = max(1, math.ceil((y_max - y_min) / h - 1e-9))
        return cls(float(x_min), float(y_min), float(h), nx, ny)

    @cached_property
    def xs(self) -> np.ndarray:
        """(nx,) cell-centre x."""
        return self.x0 + (np.arange(self.nx) + 0.5) * self.h

    @cached_property
    def ys(self) -> np.ndarray:
        """(ny,) cell-centre y."""
        return self.y0 + (np.arange(self.ny) + 0.5) * self.h

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def cell_area(self) -> float:
        return self.h * self.h

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the cells' outer edges (for plotting)."""
        return (self.x0, self.x0 + self.nx * self.h, self.y0, self.y0 + self.ny * self.h)

    def points(self) -> np.ndarray:
        """(ny*nx, 2) cell centres in row-major order (matches ``array.ravel()``)."""
        xx, yy = np.meshgrid(self.xs, self.ys)
        return np.column_stack([xx.ravel(), yy.ravel()])
