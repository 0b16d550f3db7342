"""Title bar, clock and legend of a frame (at frame resolution; FreeType antialiases the text).

The bars are static except the clock, so :func:`draw_bars` runs once per renderer and
:func:`draw_clock` once per frame.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from rink_sim.render import style as st
from rink_sim.render.geometry import LEGEND_ROW, Layout
from rink_sim.render.options import RenderOptions


def format_clock(t: float) -> str:
    """``t`` seconds as ``M:SS.s`` (tenths), e.g. 72.34 -> ``1:12.3``."""
    tenths = int(round(max(0.0, t) * 10))
    minutes, rest = divmod(tenths, 600)
    return f"{minutes}:{rest // 10:02d}.{rest % 10}"


def format_p(p: float | None) -> str:
    """The house-area gain as shown in titles and labels: ``p = 2``, ``p = 0.5``."""
    return "p = –" if p is None else f"p = {p:g}"


def draw_bars(img: Image.Image, layout: Layout, options: RenderOptions, scene_name: str,
              p: float | None, with_ghosts: bool, with_goalie: bool = False) -> None:
    """Draw the title bar (scene, p, playback speed) and the legend bar onto ``img`` in place."""
    u = layout.unit
    d = ImageDraw.Draw(img)
    d.rectangle([0, 0, layout.width, layout.top - 1], fill=st.BAR)
    mid = layout.top / 2
    pad = 18 * u
    # the left part of the bar ends where the clock (centred at 0.62 of the width) begins
    room = layout.width * 0.62 - CLOCK_HALF_WIDTH * u - pad
    name_font = st.font(_px(21, u), True)
    name = _fit(d, scene_name or "scene", name_font, room)
    d.text((pad, mid), name, fill=st.BAR_TEXT, font=name_font, anchor="lm")
    name_w = d.textlength(name, font=name_font)
    sub_font = st.font(_px(14, u))
    for subtitle in ("simulated defence  ·  coverage control + ellipsoidal CBF",
                     "simulated defence", ""):
        if d.textlength(subtitle, font=sub_font) <= room - name_w - 14 * u:
            break
    if subtitle:
        d.text((pad + name_w + 14 * u, mid), subtitle, fill=st.BAR_MUTED, font=sub_font,
               anchor="lm")
    # p as a pill on the right
    label = format_p(p)
    f = st.font(_px(18, u), True)
    w = d.textlength(label, font=f)
    x1 = layout.width - pad
    x0 = x1 - w - 22 * u
    d.rounded_rectangle([x0, mid - 14 * u, x1, mid + 14 * u], radius=14 * u, fill=(55, 65, 81))
    d.text(((x0 + x1) / 2, mid), label, fill=st.BAR_TEXT, font=f, anchor="mm")
    if options.speed != 1:  # slow motion (or fast forward) in a second pill
        slow = f"{options.speed:g}× speed"
        w = d.textlength(slow, font=f)
        x1 = x0 - 10 * u
        x0 = x1 - w - 22 * u
        d.rounded_rectangle([x0, mid - 14 * u, x1, mid + 14 * u], radius=14 * u,
                            fill=(120, 53, 15))
        d.text(((x0 + x1) / 2, mid), slow, fill=st.BAR_TEXT, font=f, anchor="mm")
    if options.legend:  # shrink the legend until it fits the width
        for shrink in (1.0, 0.93, 0.86, 0.8, 0.74, 0.68):
            trial = img.copy()
            if _legend(trial, layout, options, with_ghosts, layout.unit * shrink,
                       with_goalie) <= layout.width - pad:
                break
        img.paste(trial)


CLOCK_HALF_WIDTH = 70.0
"""Half the width of the clock text at unit scale [px] (``draw_clock``), kept clear of the title."""


def _fit(d: ImageDraw.ImageDraw, text: str, font: object, room: float) -> str:
    """``text``, shortened with an ellipsis until it fits in ``room`` pixels."""
    if d.textlength(text, font=font) <= room:  # type: ignore[arg-type]
        return text
    while len(text) > 1 and d.textlength(text + "…", font=font) > room:  # type: ignore[arg-type]
        text = text[:-1]
    return text + "…"


def _px(size: float, u: float) -> int:
    return max(6, int(round(size * u)))


Glyph = Callable[[Image.Image, ImageDraw.ImageDraw, float, float, float], float]
"""Draws a legend glyph at ``(x, cy)`` with scale ``u``; returns its width."""


def _disc(colour: st.RGB | None, dashed: bool = False, label: str = "",
          text: st.RGB = (255, 255, 255)) -> Glyph:
    def draw(img: Image.Image, d: ImageDraw.ImageDraw, x: float, cy: float, u: float) -> float:
        r = 7 * u
        if dashed or colour is None:
            s = st.disc_sprite(r, None, (170, 190, 220), 1.6 * u, dashed=True)
        else:
            s = st.disc_sprite(r, colour, (255, 255, 255), 1.5 * u)
        s.paste(img, (x + r, cy))
        if label:
            d.text((x + r, cy), label, fill=text, font=st.font(_px(9, u), True), anchor="mm")
        return 2 * r
    return draw


def _lane(img: Image.Image, d: ImageDraw.ImageDraw, x: float, cy: float, u: float) -> float:
    r = 7 * u  # a ringed defender on its lane
    d.rounded_rectangle([x, cy - 4 * u, x + 30 * u, cy + 4 * u], radius=4 * u,
                        fill=(*st.LANE, 110), outline=(*st.LANE, 255), width=max(1, round(u)))
    st.disc_sprite(r + 2.5 * u, None, st.LANE, 2.0 * u).paste(img, (x + 15 * u, cy))
    st.disc_sprite(r - 1.0 * u, st.DEFENDER, (255, 255, 255), 1.2 * u).paste(img, (x + 15 * u, cy))
    return 30 * u


def _house(img: Image.Image, d: ImageDraw.ImageDraw, x: float, cy: float, u: float) -> float:
    d.rectangle([x, cy - 7 * u, x + 18 * u, cy + 7 * u], fill=(*st.HOUSE, 90), outline=st.HOUSE,
                width=max(1, round(1.5 * u)))
    return 18 * u


def _line(colour: st.RGB, width: float, dashed: bool = False) -> Glyph:
    def draw(img: Image.Image, d: ImageDraw.ImageDraw, x: float, cy: float, u: float) -> float:
        w = max(1, round(width * u))
        if dashed:
            for k in range(4):
                d.line([(x + k * 6 * u, cy), (x + k * 6 * u + 3.5 * u, cy)], fill=colour, width=w)
        else:
            d.line([(x, cy), (x + 22 * u, cy)], fill=colour, width=w)
        return 22 * u
    return draw


def _arrow(img: Image.Image, d: ImageDraw.ImageDraw, x: float, cy: float, u: float) -> float:
    d.line([(x, cy), (x + 16 * u, cy)], fill=st.BAR_TEXT, width=max(1, round(2 * u)))
    d.polygon([(x + 24 * u, cy), (x + 15 * u, cy - 5 * u), (x + 15 * u, cy + 5 * u)],
              fill=st.BAR_TEXT)
    return 24 * u


def _density(img: Image.Image, d: ImageDraw.ImageDraw, x: float, cy: float, u: float) -> float:
    bar_w, bar_h = int(round(70 * u)), max(2, int(round(10 * u)))
    lut = st.phi_colormap()
    alpha = st.phi_alpha().astype(float) / 255.0
    ramp = np.linspace(0, 255, bar_w).astype(int)
    ice = np.array(st.ICE, dtype=float)
    row = (alpha[ramp, None] * lut[ramp] + (1 - alpha[ramp, None]) * ice).astype(np.uint8)
    img.paste(Image.fromarray(np.repeat(row[None], bar_h, axis=0), "RGB"),
              (int(round(x)), int(round(cy - bar_h / 2))))
    return bar_w


def legend_items(options: RenderOptions, with_ghosts: bool, with_goalie: bool = False
                 ) -> list[tuple[Glyph | None, str, Glyph | None]]:
    """The legend's entries in order: (glyph before the text, text, glyph after the text)."""
    ghosts = with_ghosts and options.ghosts
    items: list[tuple[Glyph | None, str, Glyph | None]] = [
        (_disc(st.DEFENDER), "Defender (simulated)", None)]
    if ghosts:
        items.append((_disc(None, True, "23", (170, 190, 220)),
                      "Killer (recorded)", None))
        if options.links:
            items.append((_line((150, 175, 215), 1.6, dashed=True), "Matched pair [m]",
                          None))
            items.append((_line(st.WORST, 3.0), "Worst pair", None))
    if with_goalie and options.goalie:
        items.append((_disc(st.GOALIE, label="G"), "Goalie", None))
    items.append((_disc(st.PUCK_HOLDER), "Puck holder", None))
    items.append((_disc(st.ATTACKER), "Attacker" + (" (t1: no jersey)" if ghosts else ""), None))
    if options.passcut:
        items.append((_lane, "Pass-cut lane (CBF)", None))
    if options.house:
        items.append((_house, "House Y", None))
    if options.voronoi:
        items.append((_line((160, 174, 192), 1.6), "Voronoi cell", None))
    if options.arrows:
        items.append((_arrow, f"Velocity ({options.arrow_seconds:g} s)", None))
    if options.heatmap:
        items.append((None, "Density φ", _density))
    return items


def _legend(img: Image.Image, layout: Layout, options: RenderOptions, with_ghosts: bool,
            u: float, with_goalie: bool = False) -> float:
    """Draw the legend bar, its entries wrapped over the bar's rows, glyphs and text scaled by
    ``u``; return where the longest row ends (px)."""
    y0 = layout.height - layout.bottom
    d = ImageDraw.Draw(img, "RGBA")
    d.rectangle([0, y0, layout.width, layout.height], fill=st.BAR)
    n_rows = max(1, int(round((layout.bottom / layout.unit - 4) / LEGEND_ROW)))
    row_h = layout.bottom / n_rows
    f = st.font(_px(13, u))
    gap, pad = 22 * u, 7 * u
    items = legend_items(options, with_ghosts, with_goalie)
    probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))

    def width(item: tuple[Glyph | None, str, Glyph | None]) -> float:
        before, text, after = item
        scratch = Image.new("RGB", (int(80 * u) + 1, int(30 * u) + 1))
        w = d.textlength(text, font=f) if text else 0.0
        for g in (before, after):
            if g is not None:
                w += g(scratch, probe, 0.0, 15 * u, u) + pad
        return w

    widths = [width(it) for it in items]
    limit = layout.width - 18 * u
    rows: list[list[int]] = [[]]
    x = 18 * u
    for k, w in enumerate(widths):
        if rows[-1] and x + w > limit and len(rows) < n_rows:
            rows.append([])
            x = 18 * u
        rows[-1].append(k)
        x += w + gap
    end = 0.0
    for r, row in enumerate(rows):
        cy = y0 + row_h * (r + 0.5)
        x = 18 * u
        for k in row:
            before, text, after = items[k]
            if before is not None:
                x += before(img, d, x, cy, u) + pad
            if text:
                d.text((x, cy), text, fill=st.BAR_TEXT, font=f, anchor="lm")
                x += d.textlength(text, font=f)
            if after is not None:
                x += pad + after(img, d, x + pad, cy, u)
            x += gap
        end = max(end, x - gap)
    return end


def draw_clock(img: Image.Image, layout: Layout, t: float, frame: int) -> None:
    """Write the clock (and the frame number, small) centred in the title bar.

    The clock reads the same for three frames at 30 fps: its text is rendered once
    (:func:`_text_mask`) and laid on each frame as ``ImageDraw.text`` lays it, its colour
    through that coverage; the frame number changes every frame and is drawn as text."""
    u = layout.unit
    mid = layout.top / 2
    cx = layout.width * 0.62
    mask, corner, w = _text_mask(format_clock(t), st.font(_px(24, u), True), cx, mid, "mm")
    img.paste(st.BAR_TEXT, (*corner, corner[0] + mask.width, corner[1] + mask.height), mask)
    ImageDraw.Draw(img).text((cx + w / 2 + 10 * u, mid + 2 * u), f"frame {frame}",
                             fill=st.BAR_MUTED, font=st.font(_px(12, u)), anchor="lm")


@functools.lru_cache(maxsize=4)
def _text_mask(text: str, font: ImageFont.FreeTypeFont | ImageFont.ImageFont, x: float, y: float,
               anchor: str) -> tuple[Image.Image, tuple[int, int], float]:
    """``text`` written at ``(x, y)`` of a frame: its coverage (L, 0 around it; the box may
    reach past the frame, which a paste clips), the frame pixel of the coverage's top-left
    corner, and the text's length (``textlength``).

    ``ImageDraw.text`` fills its ink through the glyphs' coverage, the very operation a paste
    of a colour through a mask is (Pillow's ``ImagingFill2``), and writing the text in 255 onto
    black gives that coverage unchanged; the text is written here at the same fractional
    position: the offset is whole pixels and at most ``(x, y)`` themselves, so ``x - x0`` is
    exact and the glyphs are rasterised the same way."""
    # a box the text fits in whatever the anchor (a text box would load every glyph once
    # more): a font size per character and two either side across, two sizes up and down
    size = int(getattr(font, "size", 24))
    rx, ry = (len(text) + 2) * size, 2 * size
    x0, y0 = max(0, math.floor(x) - rx), max(0, math.floor(y) - ry)
    mask = Image.new("L", (math.floor(x) - x0 + rx, math.floor(y) - y0 + ry), 0)
    draw = ImageDraw.Draw(mask)
    draw.text((x - x0, y - y0), text, fill=255, font=font, anchor=anchor)
    length = draw.textlength(text, font=font)
    ink = mask.getbbox()  # only the pixels the text covers are laid on the frames
    if ink is None:
        return mask.crop((0, 0, 0, 0)), (x0, y0), length
    return mask.crop(ink), (x0 + ink[0], y0 + ink[1]), length
