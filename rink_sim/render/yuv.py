"""A frame in the form x264 encodes it, yuv420p, converted here instead of inside ffmpeg.

ffmpeg used to take each frame as RGB and convert it (swscale, in its filter thread): ~2.3 ms of
CPU for a 1280x720 frame, two fifths of everything ffmpeg did, and more than a compiled pass
over the frame costs (:mod:`rink_sim.render.yuv_jit`, ~1 ms). The frames now go to ffmpeg as
yuv420p (:data:`PIX_FMT`, 1.5 bytes a pixel instead of 4), which x264 takes as they are.

The conversion is ITU-R BT.601 at limited range, the matrix swscale used and the one players
assume for an H.264 stream that names none (x264 writes no matrix here):

* ``Y  =  16 + 219/255 · ( 0.299    R + 0.587    G + 0.114    B)``
* ``Cb = 128 + 224/255 · (-0.168736 R - 0.331264 G + 0.5      B)``
* ``Cr = 128 + 224/255 · ( 0.5      R - 0.418688 G - 0.081312 B)``

Chroma has one sample per 2x2 block of pixels: the mean of the block's four values, sited at the
block's centre. In fixed point, each row of coefficients is scaled by ``2**15`` and rounded
(:data:`COEFFS`; the luma row to a sum of ``219/255 · 2**15``, the chroma rows to a sum of 0, so
black, white and every grey come out exactly 16/235 and 128), and each sum is rounded half up:
every value is within 0.512 of the formulas' exact one (tested against them). The result is the
same on every machine and ffmpeg build; it is swscale's for 99.9 % of the luma samples and ~95 %
of the chroma ones (swscale filtered the chroma with a wider window), and within a few levels on
the others, at sharp colour edges.

A frame's pixels are read where Pillow keeps them, without a copy, through the image's Arrow C
data interface (Pillow >= 11.2 exports an RGB image as fixed-size lists of four bytes, R, G, B
and an unused one); an image Pillow stores in more than one block of memory (above ~16 MB) is
packed into bytes first.
"""

from __future__ import annotations

import ctypes
import functools
import sys
from types import ModuleType
from typing import Any

import numpy as np
from PIL import Image

__all__ = ["COEFFS", "PIX_FMT", "RAWMODE", "SHIFT", "frame_bytes", "i420", "i420_reference",
           "kernel", "pack_rgbx", "rgbx_view"]

PIX_FMT = "yuv420p"
"""ffmpeg's name of the frames' layout on its stdin: the Y plane, then Cb and Cr at half width
and half height (I420)."""

SHIFT = 15
"""Fraction bits of the fixed-point coefficients."""

USE_JIT = True
"""Convert with the compiled pass where numba is there (False: numpy, for tests)."""

RAWMODE = "RGBX"
"""Pillow's raw mode of its own layout of an RGB pixel in memory: R, G, B and an unused byte."""


def _row(weights: tuple[float, float, float], total: float) -> tuple[int, int, int]:
    """A row of coefficients scaled by ``2**SHIFT`` and rounded, the middle one taking what
    makes the row's sum ``round(total · 2**SHIFT)``."""
    one = 1 << SHIFT
    first, last = round(weights[0] * one), round(weights[2] * one)
    return first, round(total * one) - first - last, last


_LUMA, _CHROMA = 219.0 / 255.0, 224.0 / 255.0
COEFFS = np.array([
    _row((0.299 * _LUMA, 0.587 * _LUMA, 0.114 * _LUMA), _LUMA),
    _row((-0.168736 * _CHROMA, -0.331264 * _CHROMA, 0.5 * _CHROMA), 0.0),
    _row((0.5 * _CHROMA, -0.418688 * _CHROMA, -0.081312 * _CHROMA), 0.0),
], dtype=np.int32)
"""(3, 3) int32: rows Y, Cb, Cr; columns R, G, B; each the formula's coefficient × ``2**15``."""

Y_OFFSET = (16 << SHIFT) + (1 << (SHIFT - 1))
"""Added to a pixel's luma sum before the shift: 16, and one half (rounding half up)."""
C_OFFSET = (128 << (SHIFT + 2)) + (1 << (SHIFT + 1))
"""Added to a 2x2 block's chroma sum (four pixels) before the shift by ``SHIFT + 2``: 128, and
one half (an even number: the compiled pass adds half of it to each of the block's columns)."""


def i420_reference(rgb: np.ndarray) -> np.ndarray:
    """The I420 bytes of ``rgb`` ((h, w, 3 or 4) uint8, R, G, B first; h and w even) with numpy:
    the definition the compiled pass (:func:`rink_sim.render.yuv_jit.rgbx_to_i420`) is tested
    against, and what runs without numba."""
    h, w = rgb.shape[:2]
    if h % 2 or w % 2:
        raise ValueError(f"yuv420p needs an even frame size; got {w}x{h}")
    chan = [rgb[..., k].astype(np.int32) for k in range(3)]
    ky, ku, kv = (COEFFS[k].tolist() for k in range(3))
    y = (ky[0] * chan[0] + ky[1] * chan[1] + ky[2] * chan[2] + Y_OFFSET) >> SHIFT
    block = [c.reshape(h // 2, 2, w // 2, 2).sum(axis=(1, 3)) for c in chan]
    u = (ku[0] * block[0] + ku[1] * block[1] + ku[2] * block[2] + C_OFFSET) >> (SHIFT + 2)
    v = (kv[0] * block[0] + kv[1] * block[1] + kv[2] * block[2] + C_OFFSET) >> (SHIFT + 2)
    return np.concatenate([p.astype(np.uint8).ravel() for p in (y, u, v)])


def frame_bytes(size: tuple[int, int]) -> int:
    """Bytes of one yuv420p frame of ``size = (width, height)``."""
    w, h = size
    return w * h * 3 // 2


class _ArrowSchema(ctypes.Structure):
    pass


_ArrowSchema._fields_ = [
    ("format", ctypes.c_char_p), ("name", ctypes.c_char_p), ("metadata", ctypes.c_char_p),
    ("flags", ctypes.c_int64), ("n_children", ctypes.c_int64),
    ("children", ctypes.POINTER(ctypes.POINTER(_ArrowSchema))), ("dictionary", ctypes.c_void_p),
    ("release", ctypes.c_void_p), ("private_data", ctypes.c_void_p)]


class _ArrowArray(ctypes.Structure):
    pass


_ArrowArray._fields_ = [
    ("length", ctypes.c_int64), ("null_count", ctypes.c_int64), ("offset", ctypes.c_int64),
    ("n_buffers", ctypes.c_int64), ("n_children", ctypes.c_int64),
    ("buffers", ctypes.POINTER(ctypes.c_void_p)),
    ("children", ctypes.POINTER(ctypes.POINTER(_ArrowArray))), ("dictionary", ctypes.c_void_p),
    ("release", ctypes.c_void_p), ("private_data", ctypes.c_void_p)]

_capsule_pointer = ctypes.pythonapi.PyCapsule_GetPointer
_capsule_pointer.restype = ctypes.c_void_p
_capsule_pointer.argtypes = [ctypes.py_object, ctypes.c_char_p]


def rgbx_view(image: Image.Image) -> tuple[np.ndarray, Any] | None:
    """The pixels of ``image`` (mode RGB) where Pillow keeps them: ``(view, keep)``, ``view`` a
    (w·h,) uint32 array of R | G << 8 | B << 16 (on a little-endian machine), valid while
    ``keep`` (the exported Arrow capsules) is referred to; None where Pillow cannot export the
    image in one piece, or the export is not the expected one."""
    if image.mode != "RGB" or sys.byteorder != "little":
        return None
    try:
        schema_capsule, array_capsule = image.__arrow_c_array__()
    except (AttributeError, ValueError, TypeError, OSError):
        return None  # an older Pillow, or an image in several blocks
    schema = _ArrowSchema.from_address(_capsule_pointer(schema_capsule, b"arrow_schema"))
    array = _ArrowArray.from_address(_capsule_pointer(array_capsule, b"arrow_array"))
    n = image.width * image.height
    if (schema.format != b"+w:4" or schema.n_children != 1 or array.length != n
            or array.offset != 0 or array.n_children != 1):
        return None
    child_format = schema.children[0].contents.format
    child = array.children[0].contents
    if child_format != b"C" or child.length != 4 * n or child.offset != 0 or \
            child.n_buffers != 2 or not child.buffers[1]:
        return None
    pixels = (ctypes.c_uint32 * n).from_address(child.buffers[1])
    return np.ctypeslib.as_array(pixels), (schema_capsule, array_capsule)


def pack_rgbx(image: Image.Image) -> bytes:
    """``image`` (mode RGB) as :data:`RAWMODE` rows, in one piece (``tobytes`` without its
    join): the pixels of an image :func:`rgbx_view` cannot see in place."""
    image.load()
    w, h = image.size
    encoder = Image._getencoder(image.mode, "raw", (RAWMODE, 0, 1))
    try:
        encoder.setimage(image.im, (0, 0, w, h))
        chunks = []
        while True:
            _, code, data = encoder.encode(max(1, 4 * w * h))
            chunks.append(data)
            if code:
                break
    finally:
        encoder.cleanup()
    if code < 0:
        raise OSError(f"packing a frame failed (Pillow encoder status {code})")
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


@functools.cache
def kernel() -> ModuleType | None:
    """The compiled pass (:mod:`rink_sim.render.yuv_jit`, its machine code loaded), or None
    without numba's JIT or where it cannot be used (:data:`USE_JIT` False); memoised."""
    if not USE_JIT or sys.byteorder != "little":  # the kernel reads a pixel as one uint32
        return None
    from rink_sim.render import yuv_jit

    if not yuv_jit.ENABLED:
        return None
    yuv_jit.warn_if_compiling()
    yuv_jit.load()
    return yuv_jit


def i420(image: Image.Image, out: np.ndarray, jit: ModuleType | None = None) -> np.ndarray:
    """Write the I420 bytes of ``image`` (mode RGB, even width and height) into ``out`` (uint8,
    at least :func:`frame_bytes` long) and return the frame's part of it. ``jit``: the compiled
    module (:func:`kernel`), else numpy (:func:`i420_reference`); both give the same bytes."""
    w, h = image.size
    if w % 2 or h % 2:
        raise ValueError(f"yuv420p needs an even frame size; got {w}x{h}")
    dest = out[:frame_bytes((w, h))]
    if jit is None:
        dest[:] = i420_reference(np.asarray(image))
        return dest
    got = rgbx_view(image)  # Pillow's memory in place, else the pixels packed into bytes
    pixels = got[0] if got is not None else np.frombuffer(pack_rgbx(image), dtype=np.uint32)
    jit.rgbx_to_i420(pixels, h, w, COEFFS, SHIFT, Y_OFFSET, C_OFFSET, dest)
    del pixels, got  # Pillow's memory is let go of only now
    return dest
