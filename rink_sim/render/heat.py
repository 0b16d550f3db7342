"""The density heatmap layer: φ of a frame (paper eqs. 21-29) blended over the static ice.

φ (normalised by its peak, 256 levels) is resized bilinearly onto the pixels of its grid cells;
each pixel then takes the colour of its level from the colormap (:func:`style.phi_colormap`) with
the opacity of that level (:func:`style.phi_alpha`) times ``keep``: zero off the ice and under
the markings, which so stay on top.

Every step after the resize is per pixel, and the heatmap is laid onto the static background, so
a pixel's result depends only on its level, its ``keep`` and the background's colour there. The
heat box holds only a few dozen distinct (background colour, keep) pairs (ice, the house tint,
the antialiased edges of the markings); :class:`HeatLayer` composites all 256 levels of each pair
once, with the very Pillow operations the per-frame blend used (opacity lookup, multiply by
``keep``, palette colours, masked paste), into a table. A frame is then the resize and one table
lookup per pixel: the same pixels as blending every frame, at a fraction of the cost. Where
numba's JIT is on, the resize and the lookup are one compiled pass with Pillow's arithmetic
(:mod:`rink_sim.render.heat_jit`), about half their time; Pillow and numpy do them otherwise,
and for a grid whose cells are smaller than a pixel.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageChops

from rink_sim.errors import ConfigError
from rink_sim.render import style as st
from rink_sim.render.geometry import PixelTransform
from rink_sim.render.yuv import rgbx_view

if TYPE_CHECKING:
    from controllers.geometry import GridLayout

Box = tuple[int, int, int, int]

USE_JIT = True
"""Resize and look up with :mod:`rink_sim.render.heat_jit` where numba's JIT is on (the same
pixels: False is the reference the tests compare it with)."""


def _kernel() -> ModuleType | None:
    """:mod:`rink_sim.render.heat_jit`, its machine code loaded, when it is to be used; warns
    (logging) when numba has yet to compile it. The drawing process calls it before it waits for
    its set-up (:func:`rink_sim.render.drawworker.draw`), so that importing numba and loading
    the kernel (~0.6 s of its start-up) overlap whatever the parent still does before sending
    it (building the defence)."""
    return _load_kernel() if USE_JIT else None


@functools.cache  # once a process
def _load_kernel() -> ModuleType | None:
    try:
        from rink_sim.render import heat_jit
    except ImportError:  # pragma: no cover - numba is a dependency; a broken install uses Pillow
        return None
    if heat_jit.ENABLED:
        heat_jit.warn_if_compiling()
        heat_jit.load()
        return heat_jit
    return None


@dataclass(frozen=True, eq=False)
class HeatCells:
    """What a frame's heatmap draws, φ reduced to what shows: small enough to send to the
    drawing process in place of φ (:func:`heat_cells`).

    Attributes:
        levels: (rows, cols) uint8, φ's level (``255 φ / max φ``) in each cell of the rows
            ``r0..`` (top to bottom: of ``φ[::-1]``) and columns ``c0..``: every cell above
            zero and one zero cell around them (the bilinear fade); 0 x 0 when no cell is.
        r0, c0: where ``levels`` starts in ``φ[::-1]``.
        shape: φ's shape (the renderer checks it against its grid).
    """

    levels: np.ndarray
    r0: int
    c0: int
    shape: tuple[int, ...]


def heat_cells(phi: np.ndarray) -> HeatCells:
    """φ (a frame's density grid) reduced to its :class:`HeatCells`, with no levels (0 x 0)
    when nothing shows (no cell above zero). NaN and infinite cells count as no density."""
    phi = np.asarray(phi)
    shape = tuple(int(n) for n in phi.shape)
    peak = float(phi.max()) if phi.size else 0.0
    if not np.isfinite(peak):  # tolerate NaN / inf cells: they show as no density
        phi = np.where(np.isfinite(phi), phi, 0.0)
        peak = float(phi.max())
    if not peak > 0:
        return HeatCells(np.zeros((0, 0), np.uint8), 0, 0, shape)
    levels = np.clip(phi[::-1], 0.0, peak)
    levels *= 255.0 / peak  # in place: the same floats as a new product
    idx = levels.astype(np.uint8)
    # only the cells that show, plus one zero cell around them for the bilinear fade
    rows, cols = np.flatnonzero(idx.any(axis=1)), np.flatnonzero(idx.any(axis=0))
    r0, r1 = max(0, rows[0] - 1), min(idx.shape[0], rows[-1] + 2)
    c0, c1 = max(0, cols[0] - 1), min(idx.shape[1], cols[-1] + 2)
    return HeatCells(np.ascontiguousarray(idx[r0:r1, c0:c1]), int(r0), int(c0),
                     shape)


class HeatLayer:
    """The heatmap of one renderer: φ's grid mapped onto the frame, and the blend tables.

    Args:
        layout: the grid ``TraceFrame.phi`` lies on.
        transform: rink -> frame pixels.
        frame_width: the frame's width [px]; grid columns past it are never drawn.
        keep: L image of the frame: 255 where the heatmap may show fully, 0 where never.
    """

    def __init__(self, layout: GridLayout, transform: PixelTransform, frame_width: int,
                 keep: Image.Image) -> None:
        self.layout = layout
        # pixel edges of the grid's columns (left to right) and of its rows top to bottom, i.e.
        # of the rows of phi[::-1]
        x_lo, _, _, y_hi = layout.extent
        h = layout.h
        col = np.round(transform.to_px(np.column_stack(
            [x_lo + h * np.arange(layout.nx + 1), np.zeros(layout.nx + 1)]))[:, 0])
        row = np.round(transform.to_px(np.column_stack(
            [np.zeros(layout.ny + 1), y_hi - h * np.arange(layout.ny + 1)]))[:, 1])
        self.col_px, self.row_px = col.astype(int), row.astype(int)
        self.box: Box = (int(self.col_px[0]), int(self.row_px[0]), int(self.col_px[-1]),
                         int(self.row_px[-1]))
        self.keep = keep.crop(self.box)
        self.last_col = min(int(layout.nx), int(np.searchsorted(self.col_px, frame_width)))
        self._lut = np.array(st.phi_colormap(), dtype=np.uint8).ravel().tolist()
        self._alpha_lut = st.phi_alpha().tolist()
        self._tables: dict[int, tuple[Image.Image, np.ndarray, np.ndarray]] = {}
        # a frame's table indices and colours are written into these (views of their first
        # h·w entries), not into new arrays: no allocation, no fresh pages a frame
        n = self.keep.width * self.keep.height
        self._index = np.empty(n, dtype=np.uint16)  # of the codes' type (_table)
        self._rgbx = np.empty(n, dtype=np.uint32)
        self._jit = _kernel()

    def blend(self, background: Image.Image, level: Image.Image, keep: Image.Image) -> None:
        """Blend the colours of ``level`` (L, colormap index per pixel) over ``background`` in
        place, with the opacity of each level times ``keep`` (all three the same size)."""
        alpha = ImageChops.multiply(level.point(self._alpha_lut), keep)
        colours = level.copy()
        colours.putpalette(self._lut)
        background.paste(colours.convert("RGB"), (0, 0), alpha)

    def _check(self, shape: tuple[int, ...]) -> None:
        if shape != tuple(self.layout.shape):
            raise ConfigError(
                f"render: TraceFrame.phi has shape {shape}; the renderer expects the density "
                f"grid's {self.layout.shape} (pass grid=params.grid or phi_layout to Renderer)"
            )

    def paste(self, img: Image.Image, phi: np.ndarray, background: Image.Image) -> None:
        """Blend φ over ``img``, a fresh copy of ``background`` (a static layer of the frame)."""
        self._check(tuple(phi.shape))  # before φ's values are looked at
        self.paste_cells(img, heat_cells(phi), background)

    def paste_cells(self, img: Image.Image, cells: HeatCells, background: Image.Image) -> None:
        """Blend a frame's :func:`heat_cells` over ``img``, a fresh copy of ``background``."""
        self._check(cells.shape)
        if not cells.levels.size:
            return
        r0, c0 = cells.r0, cells.c0
        r1 = r0 + cells.levels.shape[0]
        c1 = min(c0 + cells.levels.shape[1], self.last_col)  # columns past the frame: never
        box = (int(self.col_px[c0]), int(self.row_px[r0]), int(self.col_px[c1]),
               int(self.row_px[r1]))
        if box[2] <= box[0] or box[3] <= box[1]:
            return
        levels = cells.levels if c1 == c0 + cells.levels.shape[1] \
            else np.ascontiguousarray(cells.levels[:, :c1 - c0])
        size = (box[2] - box[0], box[3] - box[1])
        _, codes, table = self._table(background)
        ox, oy = self.box[:2]
        where = codes[box[1] - oy:box[3] - oy, box[0] - ox:box[2] - ox]
        rgbx = self._rgbx[:size[0] * size[1]].reshape(size[::-1])  # packed R, G, B, X bytes
        if self._jit is not None and size[0] >= levels.shape[1] and size[1] >= levels.shape[0]:
            inside = 0 <= box[0] and 0 <= box[1] and box[2] <= img.width and \
                box[3] <= img.height
            got = rgbx_view(img) if inside else None
            if got is not None:  # straight into the frame's pixels
                view, keep = got
                frame = view.reshape(img.height, img.width)
                self._jit.heat_rgbx(levels, size[0], size[1], where, table,
                                    frame[box[1]:box[3], box[0]:box[2]])
                del frame, view, keep  # Pillow's memory is let go of only now
                return
            self._jit.heat_rgbx(levels, size[0], size[1], where, table, rgbx)
        else:
            level = np.asarray(Image.fromarray(levels, "L").resize(size,
                                                                   Image.Resampling.BILINEAR))
            if self._index.dtype != codes.dtype:
                self._index = np.empty(self._index.size, dtype=codes.dtype)
            index = self._index[:level.size].reshape(level.shape)
            np.add(where, level, out=index)
            # every index is in range (256 x pair + level): "wrap" never wraps, and numpy's
            # take runs it faster than "clip"
            table.take(index, mode="wrap", out=rgbx)
        img.paste(Image.frombytes("RGB", size, rgbx, "raw", "RGBX"), box[:2])

    def _table(self, background: Image.Image) -> tuple[Image.Image, np.ndarray, np.ndarray]:
        """For ``background``: each heat-box pixel's code (256 x its (colour, keep) pair) and the
        blended colour of every (pair, level) as packed RGBX (a uint32 per entry)."""
        cached = self._tables.get(id(background))
        if cached is not None and cached[0] is background:
            return cached
        bg = np.asarray(background.crop(self.box)).reshape(-1, 3).astype(np.uint32)
        keep = np.asarray(self.keep).ravel().astype(np.uint32)
        pair = (bg[:, 0] << 24) | (bg[:, 1] << 16) | (bg[:, 2] << 8) | keep
        pairs, which = np.unique(pair, return_inverse=True)
        n = len(pairs)
        # every pair at every level, laid out in one row: pair k's levels are entries 256k..
        level = np.tile(np.arange(256, dtype=np.uint8), n)[None, :]
        colour = np.stack([(np.repeat(pairs, 256) >> s) & 255 for s in (24, 16, 8)], axis=-1)
        strip = Image.fromarray(colour.astype(np.uint8)[None, :, :], "RGB")
        self.blend(strip, Image.fromarray(level, "L"),
                   Image.fromarray((np.repeat(pairs, 256) & 255).astype(np.uint8)[None, :], "L"))
        rgbx = np.full((n * 256, 4), 255, dtype=np.uint8)
        rgbx[:, :3] = np.asarray(strip)[0]
        # the narrowest type that holds every index: adding a frame's levels to uint16 codes
        # moves a quarter of the bytes of intp ones, more than numpy's take then spends
        # converting the indices to intp
        kind = np.uint16 if n * 256 <= 1 << 16 else np.intp
        codes = which.reshape(self.keep.height, self.keep.width).astype(kind) * kind(256)
        entry = (background, codes, rgbx.view(np.uint32).ravel())
        self._tables[id(background)] = entry
        return entry
