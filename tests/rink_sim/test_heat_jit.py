"""The heatmap's compiled upscale and lookup (rink_sim.render.heat_jit) against Pillow's bilinear
resize followed by the table lookup, pixel for pixel."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from rink_sim.render import heat_jit

pytestmark = pytest.mark.skipif(not heat_jit.ENABLED, reason="numba's JIT is off")


def pillow(levels: np.ndarray, w: int, h: int, codes: np.ndarray, table: np.ndarray
           ) -> np.ndarray:
    big = np.asarray(Image.fromarray(levels, "L").resize((w, h), Image.Resampling.BILINEAR))
    return table[codes.astype(np.int64) + big]


def compiled(levels: np.ndarray, w: int, h: int, codes: np.ndarray, table: np.ndarray
             ) -> np.ndarray:
    out = np.empty((h, w), np.uint32)
    heat_jit.heat_rgbx(levels, w, h, codes, table, out)
    return out


@pytest.mark.parametrize("kind", ["uniform", "extremes", "smooth"])
def test_every_enlargement_is_pillows_resize_then_the_lookup(kind):
    rng = np.random.default_rng({"uniform": 1, "extremes": 2, "smooth": 3}[kind])
    table = rng.integers(0, 2**32, 40 * 256, dtype=np.uint32)
    for _ in range(300):
        ih, iw = (int(v) for v in rng.integers(1, 40, 2))
        h, w = ih + int(rng.integers(0, 90)), iw + int(rng.integers(0, 90))
        if kind == "uniform":
            levels = rng.integers(0, 256, (ih, iw), dtype=np.uint8)
        elif kind == "extremes":  # 0 and 255 side by side: the clamp and the rounding edges
            levels = (rng.integers(0, 2, (ih, iw)) * 255).astype(np.uint8)
        else:
            y, x = np.mgrid[0:ih, 0:iw]
            levels = (127.5 + 127.5 * np.sin(x / 3.0) * np.cos(y / 5.0)).astype(np.uint8)
        codes = (rng.integers(0, 40, (h, w)) * 256).astype(np.uint16)
        assert np.array_equal(compiled(levels, w, h, codes, table),
                              pillow(levels, w, h, codes, table)), (ih, iw, h, w)


def test_a_window_of_the_codes_as_a_frame_passes_them():
    # the codes are a view into the heat box's codes (not contiguous), of uint16 or intp
    rng = np.random.default_rng(4)
    table = rng.integers(0, 2**32, 300 * 256, dtype=np.uint32)
    levels = rng.integers(0, 256, (30, 50), dtype=np.uint8)
    for dtype in (np.uint16, np.intp):
        whole = (rng.integers(0, 300, (200, 260)) * 256).astype(dtype)
        window = whole[17:17 + 64, 23:23 + 105]
        assert np.array_equal(compiled(levels, 105, 64, window, table),
                              pillow(levels, 105, 64, window, table))


@pytest.mark.parametrize(("n_in", "n_out"), [(1, 1), (1, 7), (2, 5), (3, 3), (5, 11), (40, 87)])
def test_coefficients_sum_to_one_in_fixed_point_and_a_flat_image_stays_flat(n_in, n_out):
    k, start = heat_jit.coefficients(n_in, n_out)
    # each output pixel's weights are >= 0 and sum to 2**22 within the rounding of each
    assert (k >= 0).all()
    assert (np.abs(k.sum(axis=0) - (1 << heat_jit.PRECISION_BITS)) <= 3).all()
    assert ((start >= 0) & (start + min(3, n_in) <= n_in)).all()
    table = np.arange(256, dtype=np.uint32)
    for value in (0, 1, 128, 254, 255):
        flat = np.full((n_in, n_in + 1), value, np.uint8)
        out = compiled(flat, n_in + 1 + n_out, n_out, np.zeros((n_out, n_in + 1 + n_out),
                                                               np.uint16), table)
        assert (out == value).all()


def test_two_pixels_enlarged_to_four_are_the_hand_computed_blend():
    # centres (x + 0.5) / 2 = 0.25, 0.75, 1.25, 1.75: weights (1, 0), (0.75, 0.25),
    # (0.25, 0.75), (0, 1) after Pillow's window and normalisation; 100 and 200 give
    # 100, 125, 175, 200
    levels = np.array([[100, 200]], np.uint8)
    out = compiled(levels, 4, 1, np.zeros((1, 4), np.uint16), np.arange(256, dtype=np.uint32))
    assert out.tolist() == [[100, 125, 175, 200]]
