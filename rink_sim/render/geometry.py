"""Plane geometry of the renderer: the rink -> pixel transform, the frame layout, Voronoi cells.

Pure numpy, no drawing. The one coordinate transform of the video lives here
(:class:`PixelTransform`): rink metres (origin at the bottom-left corner of the rink's bounding box,
x along the length, y across, docs/ARCHITECTURE.md) to continuous pixel coordinates of the frame
(origin at the top-left corner of the image, pixel column ``i`` covering ``[i, i + 1)``, y down), so
that rink y points *up* on screen and the defended goal is on the left.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from controllers.geometry import DensityGeometry, GridLayout
    from rink_sim.sim.rink import Rink


@dataclass(frozen=True)
class PixelTransform:
    """Rink metres -> frame pixels: ``px = x0 + s·x``, ``py = y0 − s·y`` (y up on screen).

    Attributes:
        scale: pixels per metre ``s``.
        x0: pixel x of rink ``x = 0``.
        y0: pixel y of rink ``y = 0`` (the bottom edge of the rink's bounding box).
    """

    scale: float
    x0: float
    y0: float

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) rink points [m] -> (..., 2) pixel coordinates (float)."""
        # two operations on both columns at once instead of six on views: the same floats
        # (s·x + x0 = x0 + s·x; (−s)·y + y0 = y0 − s·y exactly), a fraction of the calls for the
        # handful of points a mark has
        q = np.asarray(xy, dtype=float)
        out = q * self._gain
        out += self._offset
        return out

    @functools.cached_property
    def _gain(self) -> np.ndarray:
        return np.array([self.scale, -self.scale])

    @functools.cached_property
    def _offset(self) -> np.ndarray:
        return np.array([self.x0, self.y0])

    def to_rink(self, px: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_px`: (..., 2) pixel coordinates -> rink points [m]."""
        q = np.asarray(px, dtype=float)
        out = np.empty_like(q)
        out[..., 0] = (q[..., 0] - self.x0) / self.scale
        out[..., 1] = (self.y0 - q[..., 1]) / self.scale
        return out

    def scaled(self, factor: float) -> PixelTransform:
        """The same mapping onto an image ``factor`` times larger (for supersampled drawing)."""
        return PixelTransform(self.scale * factor, self.x0 * factor, self.y0 * factor)


@dataclass(frozen=True)
class Layout:
    """Where everything sits in a frame of ``width`` × ``height`` pixels (both multiples of 16).

    Attributes:
        width, height: frame size in pixels.
        top: height of the title bar (scene, clock, p) at the top.
        bottom: height of the legend bar at the bottom.
        transform: rink -> pixel transform of the ice area between the bars.
        unit: the size of one "design pixel" (``width / 1280``); line widths and fonts scale by it.
        zoom: how much larger than in the full-rink view of the same width the players, their
            labels and the telestrator marks are drawn (1 in the full view; the bars never zoom).
    """

    width: int
    height: int
    top: int
    bottom: int
    transform: PixelTransform
    unit: float
    zoom: float = 1.0


LEGEND_ROW = 40.0
"""Height of one row of the legend bar at unit scale [px]."""


def make_layout(length: float, width_m: float, width_px: int, legend_rows: int = 1,
                unit: float | None = None) -> Layout:
    """Fit a ``length`` × ``width_m`` rink into a frame ``width_px`` wide, with title and legend.

    The rink fills the width minus a margin that leaves room for the boards; the height is rounded
    up to a multiple of 16 and the slack is shared equally above and below the rink. At 1280 px a
    paper rink (61 × 30 m) gives a 1280 × 720 frame. ``unit`` (default ``width_px / 1280``) sizes
    the bars, their text and the margins.
    """
    unit = width_px / 1280.0 if unit is None else unit
    top = int(round(48 * unit))
    bottom = int(round((4 + LEGEND_ROW * legend_rows) * unit))
    margin_x = 26 * unit
    scale = (width_px - 2 * margin_x) / length
    rink_h = width_m * scale
    need = top + bottom + rink_h + 2 * 10 * unit
    height = int(math.ceil(need / 16.0) * 16)
    margin_y = (height - top - bottom - rink_h) / 2
    y0 = top + margin_y + rink_h
    return Layout(width_px, height, top, bottom, PixelTransform(scale, margin_x, y0), unit)


ZONE_MARGIN = 3.0
"""The zone view shows this much [m] of the neutral zone beyond the defending blue line."""


def make_zone_layout(length: float, width_m: float, blue_line: float, width_px: int,
                     margin: float = ZONE_MARGIN) -> Layout:
    """The defensive-zone view: x from the end boards to ``blue_line + margin``, the full width.

    The frame is 3/4 as wide as the full view of ``width_px`` and has its bars (same text sizes,
    a legend of two rows); the framed zone is about square, so the frame is too, with about the
    full view's pixel count (960 × 1072 against the NHL rink's 1280 × 640: 1.26x the pixels to
    draw, encode and play). The ice is ``zoom`` times larger than in the full view (1.75x on an
    NHL rink); players and marks are drawn ``zoom`` times larger, keeping their size on the ice.
    """
    visible = min(length, blue_line + margin)
    full = make_layout(length, width_m, width_px)
    w = max(320, int(round(0.75 * width_px / 16)) * 16)
    best = make_layout(visible, width_m, w, legend_rows=2, unit=full.unit)
    zoom = best.transform.scale / full.transform.scale
    return Layout(best.width, best.height, best.top, best.bottom, best.transform, best.unit, zoom)


def view_layout(rink: Rink, view: str, width_px: int) -> Layout:
    """The frame layout of ``view`` (``"zone"``: the defensive zone, else the whole rink)."""
    if view == "zone":
        return make_zone_layout(rink.length, rink.width, min(rink.blue_lines_x), width_px)
    return make_layout(rink.length, rink.width, width_px)


def density_layout(rink: Rink, geometry: DensityGeometry, grid: float) -> GridLayout:
    """The grid ``controllers.density.DensityGrid(rink.outline, Params(grid=grid), geometry)``
    lays the density φ on (``TraceFrame.phi``'s shape), without building the density itself."""
    from controllers.geometry import GridLayout

    lo, hi = rink.outline.min(axis=0), rink.outline.max(axis=0)
    return GridLayout.covering(float(lo[0]), geometry.half_x, float(lo[1]), float(hi[1]), grid)


# ---------------------------------------------------------------------------------------- Voronoi
@dataclass(frozen=True)
class Cell:
    """A defender's Voronoi cell clipped to the ice (paper §2.1, eq. 2).

    Attributes:
        owner: index of the defender.
        polygon: (K, 2) vertices [m], counter-clockwise (K may be 0 for an empty cell).
        edge_owner: (K,) for the edge from vertex k to vertex k + 1, the index of the neighbouring
            defender whose bisector it lies on, or −1 when it lies on the boards.
    """

    owner: int
    polygon: np.ndarray
    edge_owner: np.ndarray


Point = tuple[float, float]


def _clip(poly: list[Point], labels: list[int], n: Point, c: float, label: int
          ) -> tuple[list[Point], list[int]]:
    """Keep the part of convex ``poly`` where ``n·q <= c`` (Sutherland-Hodgman, one half-plane).

    ``labels[k]`` names the edge k -> k+1; the new edge along the clip line gets ``label``. Plain
    floats: the cells have a handful of vertices, where numpy's per-call overhead dominates.

    Sutherland-Hodgman walks the edges k -> k+1 and emits vertex k when it is inside, then the
    crossing point when the edge crosses the line. Between two crossings every vertex is on the
    same side, so the walk here emits those runs as slices and computes only the crossings: the
    same vertices, labels and floats, without a Python step per vertex.
    """
    k = len(poly)
    if k == 0:
        return poly, labels
    nx, ny = n
    inside = [px * nx + py * ny - c <= 0 for px, py in poly]
    if all(inside):
        return poly, labels
    after = inside[1:] + inside[:1]
    crossings = [i for i, (a, b) in enumerate(zip(inside, after, strict=True)) if a != b]
    out: list[Point] = []
    out_labels: list[int] = []
    start = 0
    for i in crossings:
        if inside[i]:  # vertices start..i are all inside (none of start..i-1 crosses)
            out.extend(poly[start:i + 1])
            out_labels.extend(labels[start:i + 1])
        j = i + 1 if i + 1 < k else 0
        (ax, ay), (bx, by) = poly[i], poly[j]
        si, sj = ax * nx + ay * ny - c, bx * nx + by * ny - c
        t = si / (si - sj)
        out.append((ax + t * (bx - ax), ay + t * (by - ay)))
        # leaving: the clip line starts here; entering: the cut edge continues
        out_labels.append(label if inside[i] else labels[i])
        start = i + 1
    if start < k and inside[start]:  # the run after the last crossing
        out.extend(poly[start:])
        out_labels.extend(labels[start:])
    return out, out_labels


def voronoi_cells(sites: np.ndarray, region: np.ndarray) -> list[Cell]:
    """Voronoi cells of ``sites`` (n, 2) inside the convex polygon ``region`` (K, 2, CCW).

    Cell i is ``region`` cut by the half-planes ``(q − (x_i + x_j)/2)·(x_j − x_i) <= 0`` for every
    other site j — the points closer to x_i than to x_j (paper eq. 2). Coincident sites (closer
    than 1 mm) and non-finite sites are skipped as neighbours; a non-finite site has an empty cell.
    Cost O(n² K), cheap for the <= 10 defenders drawn.
    """
    # tolist(): the same floats as float() of each element, without a view per row
    pts = [(x, y) for x, y in np.asarray(sites, dtype=float).reshape(-1, 2).tolist()]
    reg = [(x, y) for x, y in np.asarray(region, dtype=float).reshape(-1, 2).tolist()]
    finite = [math.isfinite(x) and math.isfinite(y) for x, y in pts]
    cells = []
    for i, (xi, yi) in enumerate(pts):
        poly, labels = reg, [-1] * len(reg)
        if not finite[i]:
            poly, labels = [], []
        for j, (xj, yj) in enumerate(pts):
            if j == i or not finite[j] or not poly:
                continue
            nx, ny = xj - xi, yj - yi
            if nx * nx + ny * ny < 1e-6:
                continue
            c = (nx * (xi + xj) + ny * (yi + yj)) / 2.0
            poly, labels = _clip(poly, labels, (nx, ny), c, j)
        cells.append(Cell(i, np.array(poly, dtype=float).reshape(-1, 2),
                          np.array(labels, dtype=int)))
    return cells


def voronoi_edges(cells: list[Cell]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The interior cell edges (between two defenders), each once, as (start, end) pairs [m]."""
    edges = []
    for cell in cells:
        k = len(cell.polygon)
        for e in range(k):
            other = int(cell.edge_owner[e])
            # boards (−1) are skipped; a shared edge is drawn once, by its lower id
            if other > cell.owner:
                edges.append((cell.polygon[e], cell.polygon[(e + 1) % k]))
    return edges


# ---------------------------------------------------------------------------------------- shapes
def ellipse_polygon(x1: np.ndarray, x2: np.ndarray, semi_minor: float, n: int = 48) -> np.ndarray:
    """The pass-cut ellipse of paper eqs. 30-35 as an (n, 2) polygon [m].

    Centre ``X_o = (X1 + X2)/2``, semi-major ``l/2`` along ``X2 − X1`` (cos θ, sin θ from the
    difference vector, eqs. 34-35, no arctan), semi-minor ``semi_minor``. A zero-length lane gives a
    circle of radius ``semi_minor``.
    """
    a = np.asarray(x1, dtype=float)
    b = np.asarray(x2, dtype=float)
    diff = b - a
    length = float(np.hypot(diff[0], diff[1]))
    c, s = (diff / length) if length > 1e-12 else (1.0, 0.0)
    semi_major = max(length / 2.0, semi_minor)
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    ex, ey = semi_major * np.cos(t), semi_minor * np.sin(t)
    centre = (a + b) / 2.0
    return np.column_stack([centre[0] + c * ex - s * ey, centre[1] + s * ex + c * ey])


def arrow_heads(tails: np.ndarray, heads: np.ndarray, head_len: float, head_width: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (k, 3, 2) of arrowheads pointing at ``heads`` from ``tails`` ((k, 2) each),
    the point first, and which of them exist: False for an arrow shorter than 1e-9 (its row is
    then not a triangle). All k at once, each with the operations of one."""
    tails = np.asarray(tails, dtype=float).reshape(-1, 2)
    heads = np.asarray(heads, dtype=float).reshape(-1, 2)
    d = heads - tails
    length = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):  # the arrows of no length
        u = d / length[:, None]
        n = np.column_stack([-u[:, 1], u[:, 0]])
        base = heads - u * np.minimum(head_len, length)[:, None]
        tri = np.stack([heads, base + n * head_width / 2, base - n * head_width / 2], axis=1)
    return tri, length >= 1e-9
