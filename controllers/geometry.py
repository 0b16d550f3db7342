"""Plane geometry the controller needs: the rink outline and point-in-polygon tests.

Pure numpy. The rink outline built here is the single outline used both for the physics boards
(:mod:`rink_sim.world`) and for the controller's ice mask Q.
"""

from __future__ import annotations

import numpy as np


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
        raise ValueError(f"rounded_rectangle: segments_per_arc must be >= 1, got {segments_per_arc}")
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
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    x1, y1 = poly[:, 0][None, :], poly[:, 1][None, :]
    x2, y2 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    crosses = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    inside = np.logical_and(crosses, x < x_at)
    return np.asarray(np.count_nonzero(inside, axis=1) % 2 == 1)
