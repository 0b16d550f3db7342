"""The heatmap's upscale and colour lookup compiled with numba, pixel for pixel Pillow's.

:meth:`rink_sim.render.heat.HeatLayer.paste` resizes a frame's φ levels (one uint8 per grid
cell) bilinearly onto the pixels of the cells that show and gives each pixel the colour of its
(code, level) entry of the blend table. Pillow's resize and numpy's ``take`` cost ~2 ms of the
drawing process's ~7 ms a frame, on the run's critical path. :func:`heat_rgbx` does both in one
pass, with Pillow's arithmetic (``libImaging/Resample.c``) for an enlargement in both
directions, the only case it takes:

* the coefficients of each output pixel as ``precompute_coeffs`` computes them for the bilinear
  filter (support 1, no filter scaling when enlarging): the window ``[int(c - 0.5),
  int(c + 1.5))`` around the centre ``c = (x + 0.5) * in / out``, clamped to the input, the
  weights ``1 - |x + xmin - c + 0.5|`` divided by their sum, then ``normalize_coeffs_8bpc``'s
  fixed point: ``int(0.5 + w * 2**22)``;
* two passes, each rounded to 8 bits as ``clip8`` rounds (``(2**21 + Σ pixel·k) >> 22``,
  clamped to 0..255): across the rows of the input first, then down the columns. Pillow runs
  the horizontal pass first for an enlargement (Pillow 13 runs the vertical one first only when
  the height shrinks by more than twice what the width does), and its horizontal pass covers
  only the input rows the vertical pass reads, which changes no value;
* an enlargement's window holds two or three pixels; each is read as three taps from a start
  moved inside the input, the missing taps with weight zero, which adds nothing to the integer
  sum.

The tests compare the pixels with Pillow's resize and the table lookup on random levels and
sizes and on real frames. The kernel is cached on disk (numba's ``cache=True``), so only an
installation's first video compiles it (a warning says so).
"""

from __future__ import annotations

import numpy as np

from controllers.safety_jit import ENABLED, njit, warn_compiling

__all__ = ["ENABLED", "coefficients", "heat_rgbx", "load", "warn_if_compiling"]

PRECISION_BITS = 22
"""Pillow's fixed-point fraction bits for 8-bit resampling (``32 - 8 - 2``)."""


@njit(cache=True, nogil=True)
def coefficients(in_size: int, out_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pillow's bilinear fixed-point coefficients for ``in_size -> out_size >= in_size``
    pixels: ``(k, start)``, (3, out_size) int32 and (out_size,) int64, output pixel ``x`` being
    ``Σ_t in[start[x] + t] · k[t, x]`` over the three taps (those past Pillow's window zero)."""
    scale = float(in_size) / out_size
    k = np.zeros((3, out_size), np.int32)
    start = np.empty(out_size, np.int64)
    w = np.empty(3)
    one = 1 << PRECISION_BITS
    for xx in range(out_size):
        center = (xx + 0.5) * scale
        xmin = int(center - 1.0 + 0.5)  # C's (int): toward zero, then clamped, as Pillow
        if xmin < 0:
            xmin = 0
        xmax = int(center + 1.0 + 0.5)
        if xmax > in_size:
            xmax = in_size
        xmax -= xmin
        ww = 0.0
        for x in range(xmax):
            a = (x + xmin) - center + 0.5
            if a < 0.0:
                a = -a
            v = 1.0 - a if a < 1.0 else 0.0
            w[x] = v
            ww += v
        s = xmin if xmin + 3 <= in_size else max(0, in_size - 3)
        for x in range(xmax):
            p = w[x] / ww if ww != 0.0 else w[x]
            k[x + xmin - s, xx] = int(0.5 + p * one)  # weights are >= 0
        start[xx] = s
    return k, start


@njit(cache=True, nogil=True)
def heat_rgbx(levels: np.ndarray, out_w: int, out_h: int, codes: np.ndarray,
              table: np.ndarray, out: np.ndarray) -> None:
    """``out[y, x] = table[codes[y, x] + L[y, x]]``, L being Pillow's bilinear resize of
    ``levels`` ((h, w) uint8) to ``(out_w, out_h)``, each at least the input's; ``codes`` and
    ``out`` are (out_h, out_w)."""
    in_h, in_w = levels.shape
    half = np.int32(1 << (PRECISION_BITS - 1))
    kv, sv = coefficients(in_h, out_h)
    y0 = sv[0]
    y1 = min(in_h, sv[out_h - 1] + 3)
    rows = np.empty((y1 - y0, out_w), np.int32)  # the horizontal pass, input rows y0..y1
    if out_w != in_w:
        kh, sh = coefficients(in_w, out_w)
        nt = min(3, in_w)
        for yy in range(y1 - y0):
            src = levels[yy + y0]
            dst = rows[yy]
            for xx in range(out_w):
                s = half
                b = sh[xx]
                for t in range(nt):
                    s += np.int32(src[b + t]) * kh[t, xx]
                v = s >> PRECISION_BITS
                dst[xx] = 0 if v < 0 else (255 if v > 255 else v)
    else:  # Pillow skips a pass that changes no size
        for yy in range(y1 - y0):
            for xx in range(out_w):
                rows[yy, xx] = levels[yy + y0, xx]
    line = np.empty(out_w, np.int32)
    nv = min(3, in_h)
    for yy in range(out_h):
        if out_h == in_h:
            for xx in range(out_w):
                line[xx] = rows[yy, xx]
        elif nv == 3:
            r = sv[yy] - y0
            a0, a1, a2 = rows[r], rows[r + 1], rows[r + 2]
            k0, k1, k2 = kv[0, yy], kv[1, yy], kv[2, yy]
            for xx in range(out_w):
                v = (half + a0[xx] * k0 + a1[xx] * k1 + a2[xx] * k2) >> PRECISION_BITS
                line[xx] = 0 if v < 0 else (255 if v > 255 else v)
        else:
            r = sv[yy] - y0
            for xx in range(out_w):
                s = half
                for t in range(nv):
                    s += rows[r + t, xx] * kv[t, yy]
                v = s >> PRECISION_BITS
                line[xx] = 0 if v < 0 else (255 if v > 255 else v)
        crow, orow = codes[yy], out[yy]
        for xx in range(out_w):
            orow[xx] = table[np.int64(crow[xx]) + line[xx]]


def load(code_type: type = np.uint16) -> None:
    """Load :func:`heat_rgbx`'s machine code for codes of ``code_type`` now (numba reads its
    cache on a kernel's first call), while the drawing process sets up rather than on its first
    frame."""
    codes: np.ndarray = np.zeros((1, 2), code_type)[:, :1]  # a window, as a frame passes
    for out in (np.empty((1, 1), np.uint32), np.empty((1, 2), np.uint32)[:, :1]):
        # into a buffer, and into a window of the frame's own pixels (HeatLayer.paste_cells)
        heat_rgbx(np.zeros((1, 1), np.uint8), 1, 1, codes, np.zeros(256, np.uint32), out)


def warn_if_compiling() -> None:
    """Warns (logging) when :func:`heat_rgbx` is about to be compiled."""
    warn_compiling(heat_rgbx, __name__,
                   "compiling the heatmap's kernel with numba: once per installation, "
                   "a few seconds; later videos load it from the cache")
