"""Rink geometry: the presets, the one outline polygon, the markings and the density mapping.

Coordinates (docs/ARCHITECTURE.md): metres, origin at the bottom-left corner of the rink's bounding
box, x along the length, y across, the defended goal on the LEFT.

One polygon, :attr:`Rink.outline` (from :func:`controllers.geometry.rounded_rectangle`, 16 chords
per corner arc), is both the physics boards (:mod:`rink_sim.sim.world`) and the controller's ice
mask Q. The chord vertices lie on the true arcs, so the polygon lies inside the true rounded
rectangle.

Sources of the numbers:

* IIHF Official Rule Book 2021-2022 (Section 1, "Rink"): rink 60 × 30 m, corner radius 7.0-8.5 m
  (8.5 m used), goal lines 4.0 m and blue lines 22.86 m from the end boards, lines 0.30 m wide (goal
  lines 0.05 m), goal crease a semicircle of radius 1.83 m, goal mouth 1.83 m wide, goal frame
  0.6-1.12 m deep (1.0 m used), face-off circles and the centre circle of radius 4.5 m, end-zone
  face-off spots 6 m out from the goal line and 7 m either side of the long axis, neutral-zone
  spots 1.5 m from the blue line and 7 m either side of the long axis.
* NHL Official Rules 2023-2024 (Section 1, Rules 1-3): rink 200 × 85 ft with 28 ft corners, goal
  lines 11 ft and blue lines 75 ft from the end boards, blue and centre lines 12 in wide (goal
  lines 2 in), crease radius 6 ft, goal mouth 6 ft wide and 40 in deep, face-off circles and centre
  circle of radius 15 ft, end-zone spots 20 ft from the goal line and 22 ft either side of the long
  axis, neutral-zone spots 5 ft from the blue line. Converted with 1 ft = 0.3048 m exactly.
* The paper (§3): a 61 × 30 m rink with goal point (6, 15) and the density cut at x = 30. The paper
  gives no markings; the ``paper`` preset assumes the IIHF corner radius, lines and markings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from controllers.geometry import points_in_polygon, rounded_rectangle
from rink_sim.errors import ConfigError

if TYPE_CHECKING:
    from controllers.geometry import DensityGeometry
    from controllers.params import Params

FOOT = 0.3048
"""One international foot in metres (exact)."""

SEGMENTS_PER_ARC = 16
"""Chords per quarter-circle corner of :attr:`Rink.outline`."""


class RinkPreset(StrEnum):
    """The rinks rink_sim ships."""

    PAPER = "paper"
    IIHF = "iihf"
    NHL = "nhl"


@dataclass(frozen=True)
class Markings:
    """Ice markings the renderer draws (lengths in metres; sources in the module docstring).

    Attributes:
        crease_radius: radius of the goal crease semicircle, centred on the goal line's midpoint.
        goal_width: inside width of the goal mouth between the posts.
        goal_depth: depth of the goal frame behind the goal line.
        faceoff_radius: radius of the four end-zone face-off circles.
        centre_circle_radius: radius of the centre face-off circle.
        end_spot_from_goal_line: distance of the end-zone face-off spots from the goal line (towards
            centre ice).
        neutral_spot_from_blue_line: distance of the neutral-zone spots from the blue line (towards
            centre ice).
        spot_offset_y: distance of all non-centre face-off spots from the long axis.
        line_width: width of the blue lines and the centre line.
        goal_line_width: width of the goal lines.
    """

    crease_radius: float
    goal_width: float
    goal_depth: float
    faceoff_radius: float
    centre_circle_radius: float
    end_spot_from_goal_line: float
    neutral_spot_from_blue_line: float
    spot_offset_y: float
    line_width: float
    goal_line_width: float


IIHF_MARKINGS = Markings(
    crease_radius=1.83,
    goal_width=1.83,
    goal_depth=1.0,
    faceoff_radius=4.5,
    centre_circle_radius=4.5,
    end_spot_from_goal_line=6.0,
    neutral_spot_from_blue_line=1.5,
    spot_offset_y=7.0,
    line_width=0.30,
    goal_line_width=0.05,
)

NHL_MARKINGS = Markings(
    crease_radius=6 * FOOT,
    goal_width=6 * FOOT,
    goal_depth=40 / 12 * FOOT,
    faceoff_radius=15 * FOOT,
    centre_circle_radius=15 * FOOT,
    end_spot_from_goal_line=20 * FOOT,
    neutral_spot_from_blue_line=5 * FOOT,
    spot_offset_y=22 * FOOT,
    line_width=1 * FOOT,
    goal_line_width=2 / 12 * FOOT,
)


@dataclass(frozen=True)
class Rink:
    """A rink: its size, lines, the density's goal point and half line, and its markings.

    Attributes:
        preset: which preset this rink is.
        length, width: bounding box ``[0, length] × [0, width]`` [m].
        corner_radius: radius of the rounded corners [m].
        goal_line: distance of each goal line from its end boards [m].
        blue_line: distance of each blue line from its end boards [m].
        goal_point: the density's goal point G_r (docs/ARCHITECTURE.md, "Mapping the paper's
            constants"): 2 m in front of the left goal line on the long axis; (6, 15) on the paper
            rink.
        density_half_x: the density's half line c_r (the density is zero for x > c_r): the centre
            line ``length / 2``, except the paper rink, which keeps the paper's own 30.
        markings: lines, circles and spots for the renderer.
    """

    preset: RinkPreset
    length: float
    width: float
    corner_radius: float
    goal_line: float
    blue_line: float
    goal_point: tuple[float, float]
    density_half_x: float
    markings: Markings = field(default=IIHF_MARKINGS)

    def __post_init__(self) -> None:
        where = f"rink {str(self.preset)!r}"
        size = f"got length={self.length}, width={self.width}"
        if not (np.isfinite(self.length) and np.isfinite(self.width)):
            raise ConfigError(f"{where}: length and width must be finite, {size}")
        if not (self.length > 0 and self.width > 0):
            raise ConfigError(f"{where}: length and width must be > 0, {size}")
        if not 0 <= self.corner_radius <= min(self.length, self.width) / 2:
            raise ConfigError(
                f"{where}: corner_radius must be in [0, {min(self.length, self.width) / 2}], "
                f"got {self.corner_radius}"
            )
        if not 0 < self.goal_line < self.blue_line < self.length / 2:
            raise ConfigError(
                f"{where}: need 0 < goal_line < blue_line < length/2, got goal_line="
                f"{self.goal_line}, blue_line={self.blue_line}, length/2={self.length / 2}"
            )
        gx, gy = self.goal_point
        if not (0 < gx < self.density_half_x <= self.length and 0 < gy < self.width):
            raise ConfigError(
                f"{where}: goal_point {self.goal_point} and density_half_x {self.density_half_x} "
                f"must satisfy 0 < x < density_half_x <= length and 0 < y < width"
            )

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_preset(cls, preset: RinkPreset | str) -> Rink:
        """The rink of a preset, by enum or by name (``"paper"``, ``"iihf"``, ``"nhl"``).

        Raises:
            ConfigError: the name is not a preset; the message lists the allowed names.
        """
        try:
            key = RinkPreset(preset.strip().lower() if isinstance(preset, str) else preset)
        except ValueError:
            allowed = ", ".join(p.value for p in RinkPreset)
            raise ConfigError(f"rink preset: unknown {preset!r}; allowed: {allowed}") from None
        if key is RinkPreset.PAPER:
            # the paper's 61 x 30 m rink; corners, lines and markings are IIHF (assumed)
            return cls(key, 61.0, 30.0, 8.5, 4.0, 22.86, (6.0, 15.0), 30.0, IIHF_MARKINGS)
        if key is RinkPreset.IIHF:
            return cls(key, 60.0, 30.0, 8.5, 4.0, 22.86, (4.0 + 2.0, 15.0), 30.0, IIHF_MARKINGS)
        length, width, goal_line = 200 * FOOT, 85 * FOOT, 11 * FOOT
        return cls(
            key,
            length,
            width,
            28 * FOOT,
            goal_line,
            75 * FOOT,
            (goal_line + 2.0, width / 2),
            length / 2,
            NHL_MARKINGS,
        )

    # ------------------------------------------------------------------ geometry
    @cached_property
    def outline(self) -> np.ndarray:
        """The boards / ice-mask polygon: (K, 2), counter-clockwise, first vertex not repeated.

        Read-only (shared by every caller).
        """
        poly = rounded_rectangle(self.length, self.width, self.corner_radius, SEGMENTS_PER_ARC)
        poly.setflags(write=False)
        return poly

    @property
    def half_x(self) -> float:
        """The density's half line x = c_r (alias of :attr:`density_half_x`)."""
        return self.density_half_x

    @property
    def centre(self) -> tuple[float, float]:
        """Centre of the ice (centre face-off spot)."""
        return (self.length / 2, self.width / 2)

    @property
    def goal_lines_x(self) -> tuple[float, float]:
        """x of the left (defended) and right goal lines."""
        return (self.goal_line, self.length - self.goal_line)

    @property
    def blue_lines_x(self) -> tuple[float, float]:
        """x of the left and right blue lines."""
        return (self.blue_line, self.length - self.blue_line)

    @property
    def end_zone_spots(self) -> tuple[tuple[float, float], ...]:
        """The four end-zone face-off spots (the centres of the face-off circles)."""
        m, cy = self.markings, self.width / 2
        xs = (self.goal_line + m.end_spot_from_goal_line,
              self.length - self.goal_line - m.end_spot_from_goal_line)
        return tuple((x, cy + s * m.spot_offset_y) for x in xs for s in (-1.0, 1.0))

    @property
    def neutral_zone_spots(self) -> tuple[tuple[float, float], ...]:
        """The four neutral-zone face-off spots (no circles)."""
        m, cy = self.markings, self.width / 2
        xs = (self.blue_line + m.neutral_spot_from_blue_line,
              self.length - self.blue_line - m.neutral_spot_from_blue_line)
        return tuple((x, cy + s * m.spot_offset_y) for x in xs for s in (-1.0, 1.0))

    def goal_frames(self) -> np.ndarray:
        """Both goal frames as polylines: (2, 4, 2) = [left, right] × [post, back, back, post].

        Each frame's posts stand on the goal line at ``width/2 ± goal_width/2``; the back lies
        ``goal_depth`` behind the goal line (towards the end boards). The mouth faces centre ice.
        """
        m, cy = self.markings, self.width / 2
        frames = []
        for x_line, back in ((self.goal_line, -1.0), (self.length - self.goal_line, 1.0)):
            xb = x_line + back * m.goal_depth
            y0, y1 = cy - m.goal_width / 2, cy + m.goal_width / 2
            frames.append([(x_line, y0), (xb, y0), (xb, y1), (x_line, y1)])
        return np.array(frames, dtype=float)

    def density_geometry(self, params: Params | None = None) -> DensityGeometry:
        """The density constants of ``params`` (the paper's by default) mapped onto this rink
        (docs/ARCHITECTURE.md).

        ``q_r = G_r + s·(q_p − G_p)`` with ``s = (c_r − G_r.x) / (30 − 6)``; the identity on the
        paper rink.
        """
        from controllers.geometry import DensityGeometry

        return DensityGeometry.mapped(self.goal_point, self.density_half_x, params)

    def distance_to_boards(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of ``points`` (N, 2) to the outline polygon: > 0 inside, < 0 outside."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        a = self.outline
        b = np.roll(a, -1, axis=0)
        ab = b - a  # (K, 2)
        ap = pts[:, None, :] - a[None, :, :]  # (N, K, 2)
        t = np.clip(np.einsum("nkj,kj->nk", ap, ab) / np.einsum("kj,kj->k", ab, ab), 0.0, 1.0)
        diff = ap - t[..., None] * ab[None, :, :]
        dist = np.sqrt(np.einsum("nkj,nkj->nk", diff, diff)).min(axis=1)
        inside = points_in_polygon(pts, a)
        return np.where(inside, dist, -dist)

    def clamp_inside(self, points: np.ndarray, margin: float) -> np.ndarray:
        """Move ``points`` (N, 2) onto the ice, each inside the outline by at least ``margin``.

        The target set is the core box ``[R, L−R] × [R, W−R]`` grown by a disc of radius
        ``ρ = R·cos(π/64) − margin`` (R the corner radius; ``R·cos(π/64)`` is the distance from a
        corner centre to the outline's chords, 16 per quarter arc). It is convex and lies inside the
        polygon by at least ``margin``; points already in it are returned unchanged, the others are
        projected onto it (nearest point; within 1e-12 relative, so the clamp is idempotent). NaN
        rows stay NaN.

        Raises:
            ConfigError: ``margin`` is negative or too large for this rink's corners.
        """
        pts = np.array(points, dtype=float).reshape(-1, 2)
        if len(pts) <= 256 and self._surely_unchanged(pts.tolist(), margin):
            return pts  # a fresh array already, equal to what the projection would return
        lo, hi_x, hi_y, rho = self._clamp_region(margin)
        q = np.column_stack([np.clip(pts[:, 0], lo, hi_x), np.clip(pts[:, 1], lo, hi_y)])
        d = pts - q
        n = np.hypot(d[:, 0], d[:, 1])
        outside = n > rho * (1 + 1e-12)  # a projected point stays put (idempotent) despite rounding
        out = pts.copy()
        out[outside] = q[outside] + d[outside] * (rho / n[outside])[:, None]
        return out

    def _surely_unchanged(self, rows: list[list[float]], margin: float) -> bool:
        """True when :meth:`clamp_inside` leaves every row as it is, by a scalar test: NaN in
        the row, or inside the core box along one axis and within ``rho − 1e-9`` of it along
        the other (:meth:`clamp_box`; the distance to the box is then that one coordinate's
        ``|d| < rho``, whatever the rounding). False is no verdict (raises ConfigError for a
        margin :meth:`clamp_inside` does not allow)."""
        lo, hi_x, hi_y, lo_r, hx_r, hy_r = self.unchanged_box(margin)
        for x, y in rows:
            if x != x or y != y:  # NaN: the projection keeps the row
                continue
            if not ((lo <= x <= hi_x and lo_r <= y <= hy_r)
                    or (lo <= y <= hi_y and lo_r <= x <= hx_r)):
                return False
        return True

    @cached_property
    def _unchanged_boxes(self) -> dict[float, tuple[float, ...]]:
        return {}

    def unchanged_box(self, margin: float) -> tuple[float, ...]:
        """``(lo, hi_x, hi_y, lo - r, hi_x + r, hi_y + r)`` of :meth:`clamp_box` with a slack
        of 1e-9 m, kept per margin: a point inside ``[lo, hi_x] × [lo - r, hi_y + r]`` or
        ``[lo - r, hi_x + r] × [lo, hi_y]`` is surely left as it is by :meth:`clamp_inside`."""
        box = self._unchanged_boxes.get(margin)
        if box is None:
            lo, hi_x, hi_y, rho = self.clamp_box(margin, slack=1e-9)
            box = (lo, hi_x, hi_y, lo - rho, hi_x + rho, hi_y + rho)
            self._unchanged_boxes[margin] = box
        return box

    def _clamp_region(self, margin: float) -> tuple[float, float, float, float]:
        """``(lo, hi_x, hi_y, rho)`` of :meth:`clamp_inside`: the core box ``[lo, hi_x] × [lo,
        hi_y]`` and the radius of the disc it is grown by."""
        r_chord = self.corner_radius * np.cos(np.pi / (4 * SEGMENTS_PER_ARC))
        # core box [lo, L - lo] x [lo, W - lo], grown by a disc of radius rho
        if self.corner_radius > 0:
            lo, rho = self.corner_radius, r_chord - margin
        else:
            lo, rho = margin, 0.0
        hi_x, hi_y = self.length - lo, self.width - lo
        if not (margin >= 0 and rho >= 0 and lo <= hi_x and lo <= hi_y):
            raise ConfigError(
                f"rink {str(self.preset)!r}: clamp margin must be in [0, {r_chord}], got {margin}"
            )
        return float(lo), float(hi_x), float(hi_y), float(rho)

    def clamp_box(self, margin: float, slack: float = 0.0) -> tuple[float, float, float, float]:
        """``(lo, hi_x, hi_y, r)``: a point with ``lo <= x <= hi_x`` and ``lo - r <= y <= hi_y +
        r``, or the same with x and y swapped, lies in :meth:`clamp_inside`'s target set by at
        least ``slack`` (r is the corner disc's radius less ``slack``), so the clamp leaves it
        unchanged: a cheap scalar test before the full projection."""
        lo, hi_x, hi_y, rho = self._clamp_region(margin)
        return lo, hi_x, hi_y, max(0.0, rho - slack)

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which of ``points`` (N, 2) lie inside the outline polygon by at least ``margin`` [m]?

        Returns an (N,) bool array; NaN points are not contained.
        """
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        ok = np.all(np.isfinite(pts), axis=1)
        out = np.zeros(len(pts), dtype=bool)
        if np.any(ok):
            d = self.distance_to_boards(pts[ok])
            out[ok] = (d > 0) & (d >= margin)
        return out
