"""The static layers of a frame: the rink with its markings, the house area Y, the bars and legend.

Drawn once per renderer at twice the frame resolution and shrunk with a box filter, which gives
antialiased lines and circles for free; each frame then starts from a copy of the result.

Layers (all at frame resolution):

* ``plain``: the ice, the outside and the house tint — what the density heatmap is blended onto;
* ``full``: ``plain`` plus the markings, the boards and the house outline;
* ``marks_alpha``: coverage of everything ``full`` adds to ``plain``, so the markings can be laid
  back on top of the heatmap (lines stay crisp under the density).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageChops, ImageDraw

from rink_sim.render import style as st
from rink_sim.render.geometry import Layout, PixelTransform
from rink_sim.sim.rink import Rink

SUPERSAMPLE = 2
"""The static layers are drawn at this multiple of the frame size, then box-filtered down."""

HouseTest = Callable[[np.ndarray], np.ndarray]
"""(N, 2) rink points [m] -> (N,) bool: inside the house area Y."""

Bounds = tuple[float, float, float, float]
"""A box ``(x_min, x_max, y_min, y_max)`` [m]."""


@dataclass(frozen=True)
class StaticLayers:
    """The pre-rendered, frame-independent images (see the module docstring)."""

    plain: Image.Image
    full: Image.Image
    marks_alpha: Image.Image
    ice_mask: Image.Image


class _Painter:
    """Draws rink-metre shapes onto a supersampled image (line widths in frame pixels)."""

    def __init__(self, img: Image.Image, tf: PixelTransform, unit: float) -> None:
        self.draw = ImageDraw.Draw(img)
        self.tf = tf
        self.ss = SUPERSAMPLE
        self.unit = unit

    def px(self, pts: np.ndarray) -> list[tuple[float, float]]:
        return [tuple(p) for p in self.tf.to_px(np.asarray(pts, dtype=float).reshape(-1, 2))]

    def width(self, metres: float, min_px: float) -> int:
        """Stroke width: the true width in metres, never thinner than ``min_px`` frame pixels."""
        return max(1, int(round(max(metres * self.tf.scale, min_px * self.unit * self.ss))))

    def line(self, a: tuple[float, float], b: tuple[float, float], fill: int | st.RGB,
             w: int) -> None:
        self.draw.line(self.px(np.array([a, b])), fill=fill, width=w)

    def circle(self, c: tuple[float, float], r: float, outline: int | st.RGB | None = None,
               fill: int | st.RGB | None = None, w: int = 1) -> None:
        (x, y), rp = self.tf.to_px(np.array(c)), r * self.tf.scale
        self.draw.ellipse([x - rp, y - rp, x + rp, y + rp], outline=outline, fill=fill, width=w)

    def polygon(self, pts: np.ndarray, fill: int | st.RGB | None = None,
                outline: int | st.RGB | None = None, w: int = 1) -> None:
        self.draw.polygon(self.px(pts), fill=fill, outline=outline, width=w)


def _markings(p: _Painter, rink: Rink, colour: bool) -> None:
    """Lines, circles, spots, creases and goals. ``colour=False`` paints coverage (255) only."""
    m = rink.markings
    cy, W = rink.width / 2, rink.width

    def c(rgb: st.RGB) -> int | st.RGB:
        return rgb if colour else 255

    thick = p.width(m.line_width, 3.0)
    thin = p.width(m.goal_line_width, 1.6)
    # creases first (filled light blue), lines over them
    for x_line, sign in ((rink.goal_line, 1.0), (rink.length - rink.goal_line, -1.0)):
        r = m.crease_radius
        a = np.linspace(-np.pi / 2, np.pi / 2, 33)
        arc = np.column_stack([x_line + sign * r * np.cos(a), cy + r * np.sin(a)])
        p.polygon(arc, fill=c(st.CREASE_FILL), outline=c(st.RED_LINE), w=thin)
    for x in rink.goal_lines_x:
        p.line((x, 0.0), (x, W), c(st.RED_LINE), thin)
    for x in rink.blue_lines_x:
        p.line((x, 0.0), (x, W), c(st.BLUE_LINE), thick)
    p.line((rink.length / 2, 0.0), (rink.length / 2, W), c(st.RED_LINE), thick)
    p.circle(rink.centre, m.centre_circle_radius, outline=c(st.BLUE_LINE), w=thin)
    spot = max(0.3, 4.0 * p.unit / p.tf.scale * p.ss)
    p.circle(rink.centre, spot * 0.8, fill=c(st.BLUE_LINE))
    for centre in rink.end_zone_spots:
        p.circle(centre, m.faceoff_radius, outline=c(st.RED_LINE), w=thin)
        p.circle(centre, spot, fill=c(st.RED_LINE))
    for centre in rink.neutral_zone_spots:
        p.circle(centre, spot, fill=c(st.RED_LINE))
    for frame in rink.goal_frames():
        p.polygon(frame, fill=c((214, 219, 226)))
        p.draw.line(p.px(frame), fill=c(st.RED_LINE), width=p.width(0.1, 2.5), joint="curve")


def build_static_layers(rink: Rink, layout: Layout, in_house: HouseTest | None,
                        house_visible: bool, house_bounds: Bounds | None = None) -> StaticLayers:
    """Draw the rink, the house area Y (when ``house_visible``) and return the frame-size layers.

    ``in_house`` is evaluated once on the centre of every supersampled pixel (the paper's house
    definition, eqs. 24-26, mapped onto the rink by ``controllers.geometry.DensityGeometry``) that
    lies in ``house_bounds``, a box known to contain Y (e.g. its circle's, eq. 26); None tests the
    whole defensive half. The house's tint and outline are composited only over the box its mask
    covers, which gives the same pixels as compositing the whole (zero elsewhere) mask.
    """
    ss = SUPERSAMPLE
    size = (layout.width * ss, layout.height * ss)
    tf = layout.transform.scaled(ss)
    outline_px = [tuple(q) for q in tf.to_px(rink.outline)]

    ice = Image.new("L", size, 0)
    ImageDraw.Draw(ice).polygon(outline_px, fill=255)

    plain = Image.new("RGB", size, st.OUTSIDE)
    plain.paste(st.ICE, (0, 0, *size), ice)

    house = Image.new("L", size, 0)
    box = None  # where the house mask is non-zero, grown by a margin for the outline's filter
    if house_visible and in_house is not None:
        house = _house_mask(rink, tf, size, in_house, house_bounds)
        house = ImageChops.multiply(house, ice)
        found = house.getbbox()
        if found is not None:
            m = _EDGE // 2 + 1
            box = (max(0, found[0] - m), max(0, found[1] - m), min(size[0], found[2] + m),
                   min(size[1], found[3] + m))
            tint = house.crop(box).point(lambda v: v * 46 // 255)
            plain.paste(st.HOUSE, box, tint)

    marks = Image.new("L", size, 0)
    full = plain.copy()
    _markings(_Painter(full, tf, layout.unit), rink, colour=True)
    _markings(_Painter(marks, tf, layout.unit), rink, colour=False)
    # markings never spill over the boards: restore the outside where the ice mask is 0
    outside = ImageChops.invert(ice)
    full.paste(st.OUTSIDE, (0, 0, *size), outside)
    marks = ImageChops.multiply(marks, ice)
    if box is not None:
        # the outline: the mask minus its erosion; the crop keeps a zero margin around the mask,
        # so the filter sees the same neighbourhoods as on the whole image
        crop = house.crop(box)
        edge = ImageChops.subtract(crop, erode(crop, _EDGE))
        full.paste(st.HOUSE, box, edge)
        marks.paste(ImageChops.lighter(marks.crop(box), edge), box)
    # the boards: a dark band just outside the outline
    boards_w = max(2, int(round(4 * layout.unit * ss)))
    bd = ImageDraw.Draw(full)
    bd.line([*outline_px, outline_px[0]], fill=st.BOARDS, width=boards_w, joint="curve")
    ImageDraw.Draw(marks).line([*outline_px, outline_px[0]], fill=255, width=boards_w,
                               joint="curve")

    def shrink(img: Image.Image) -> Image.Image:
        return img.reduce(ss)

    return StaticLayers(shrink(plain), shrink(full), shrink(marks), shrink(ice))


_EDGE = 5
"""Width [supersampled px] of the house outline: the size of the erosion that finds it."""


def erode(img: Image.Image, size: int) -> Image.Image:
    """``img.filter(ImageFilter.MinFilter(size))`` of an L image, pixel for pixel: the minimum
    over each ``size`` x ``size`` square (edges repeated outwards, as Pillow's filter expands
    the image), taken along the rows and then the columns, which is the same minimum for a
    fraction of the rank filter's time (~2 ms against ~35 ms for the house at 1280 px)."""
    a = np.asarray(img)
    m = size // 2
    padded = np.pad(a, m, mode="edge")
    rows = padded[:, :a.shape[1]].copy()
    for k in range(1, size):
        np.minimum(rows, padded[:, k:k + a.shape[1]], out=rows)
    out = rows[:a.shape[0]].copy()
    for k in range(1, size):
        np.minimum(out, rows[k:k + a.shape[0]], out=out)
    return Image.fromarray(out, "L")


def _house_mask(rink: Rink, tf: PixelTransform, size: tuple[int, int], in_house: HouseTest,
                bounds: Bounds | None = None) -> Image.Image:
    """L mask (255 inside Y) at the resolution of ``size``, tested on the pixel centres.

    Only the pixels of ``bounds`` (a box containing Y) are tested, else the columns up to the
    half line (Y lies within the house circle, in the defensive half).
    """
    w, h = size
    c0, c1 = 0, int(min(w, np.ceil(tf.to_px(np.array([rink.half_x, 0.0]))[0])))
    r0, r1 = 0, h
    if bounds is not None:  # pixel columns / rows whose centres can lie in the box, plus one
        x_lo, x_hi, y_lo, y_hi = bounds
        (px_lo, py_hi), (px_hi, py_lo) = tf.to_px(np.array([[x_lo, y_lo], [x_hi, y_hi]]))
        c0, c1 = max(c0, int(np.floor(px_lo)) - 1), min(c1, int(np.ceil(px_hi)) + 1)
        r0, r1 = max(r0, int(np.floor(py_lo)) - 1), min(r1, int(np.ceil(py_hi)) + 1)
    mask = np.zeros((h, w), dtype=np.uint8)
    if c1 > c0 and r1 > r0:
        # the rink coordinates of the columns and of the rows, then every pixel's pair of them
        # (row by row): the floats to_rink gives each pixel centre, without mapping each one
        xs = tf.to_rink(np.column_stack([np.arange(c0, c1) + 0.5, np.zeros(c1 - c0)]))[:, 0]
        ys = tf.to_rink(np.column_stack([np.zeros(r1 - r0), np.arange(r0, r1) + 0.5]))[:, 1]
        pts = np.column_stack([np.tile(xs, r1 - r0), np.repeat(ys, c1 - c0)])
        inside = np.asarray(in_house(pts), dtype=bool).reshape(r1 - r0, c1 - c0)
        mask[r0:r1, c0:c1] = np.where(inside, 255, 0)
    return Image.fromarray(mask, "L")
