"""The RGB -> yuv420p pass of :mod:`rink_sim.render.yuv`, compiled with numba.

:func:`rgbx_to_i420` computes what :func:`rink_sim.render.yuv.i420_reference` computes, the same
integers in the same fixed point, in two passes over the frame shaped for the vector units: the
luma of each pixel in one loop over the frame's pixels (read as one uint32 each), then, for each
pair of rows, every column's chroma sum over the two rows and the sum of each pair of columns.
~1 ms for a 1280x720 frame, against ~2.3 ms for swscale's conversion inside ffmpeg. Cached on
disk (numba's ``cache=True``): only an installation's first video compiles it (a warning says
so).
"""

from __future__ import annotations

import numpy as np

from controllers.safety_jit import ENABLED, njit, warn_compiling

__all__ = ["ENABLED", "load", "rgbx_to_i420", "warn_if_compiling"]


@njit(cache=True, nogil=True, boundscheck=False)
def rgbx_to_i420(rgbx: np.ndarray, h: int, w: int, coeffs: np.ndarray, shift: int,
                 y_offset: int, c_offset: int, out: np.ndarray) -> None:
    """``out[:w·h·3/2]`` = the I420 bytes of the frame ``rgbx`` ((w·h,) uint32, a pixel's R, G,
    B in its low three bytes; h and w even), with the fixed-point ``coeffs`` ((3, 3) int32, rows
    Y, Cb, Cr) of ``shift`` fraction bits and the offsets added before the shifts
    (:data:`rink_sim.render.yuv.COEFFS`, ``SHIFT``, ``Y_OFFSET``, ``C_OFFSET``)."""
    n = h * w
    cw = w // 2
    ry, gy, by = np.int32(coeffs[0, 0]), np.int32(coeffs[0, 1]), np.int32(coeffs[0, 2])
    y_off = np.int32(y_offset)
    for i in range(n):
        p = rgbx[i]
        r = np.int32(p & 255)
        g = np.int32((p >> 8) & 255)
        b = np.int32((p >> 16) & 255)
        out[i] = np.uint8((ry * r + gy * g + by * b + y_off) >> shift)
    ru, gu, bu = np.int32(coeffs[1, 0]), np.int32(coeffs[1, 1]), np.int32(coeffs[1, 2])
    rv, gv, bv = np.int32(coeffs[2, 0]), np.int32(coeffs[2, 1]), np.int32(coeffs[2, 2])
    # each of a block's two column sums carries half the offset (an even number), so they stay
    # >= 0 and two of them fit one uint64
    half = np.int32(c_offset // 2)
    cu = np.empty(w, np.uint32)
    cv = np.empty(w, np.uint32)
    pu = cu.view(np.uint64)
    pv = cv.view(np.uint64)
    low = np.uint64((1 << 32) - 1)
    up = np.uint64(32)
    block_shift = np.uint64(shift + 2)
    for cy in range(h // 2):
        top = 2 * cy * w
        for x in range(w):
            p0 = rgbx[top + x]
            p1 = rgbx[top + w + x]
            r = np.int32((p0 & 255) + (p1 & 255))
            g = np.int32(((p0 >> 8) & 255) + ((p1 >> 8) & 255))
            b = np.int32(((p0 >> 16) & 255) + ((p1 >> 16) & 255))
            cu[x] = np.uint32(ru * r + gu * g + bu * b + half)
            cv[x] = np.uint32(rv * r + gv * g + bv * b + half)
        at_u = n + cy * cw
        at_v = n + (n >> 2) + cy * cw
        for k in range(cw):
            a = pu[k]
            c = pv[k]
            out[at_u + k] = np.uint8(((a & low) + (a >> up)) >> block_shift)
            out[at_v + k] = np.uint8(((c & low) + (c >> up)) >> block_shift)


def load() -> None:
    """Load :func:`rgbx_to_i420`'s machine code now (numba reads its cache on a kernel's first
    call), while the drawing process sets up rather than on its first frame."""
    rgbx_to_i420(np.zeros(4, np.uint32), 2, 2, np.zeros((3, 3), np.int32), 15, 0, 0,
                 np.empty(6, np.uint8))


def warn_if_compiling() -> None:
    """Warns (logging) when :func:`rgbx_to_i420` is about to be compiled."""
    warn_compiling(rgbx_to_i420, __name__,
                   "compiling the video's colour conversion with numba: once per installation, "
                   "a few seconds; later videos load it from the cache")
