"""The frames' conversion to yuv420p (rink_sim.render.yuv): against BT.601's formulas, by hand on
the primaries, the compiled pass against numpy's, and through ffmpeg untouched."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs
from hypothesis.extra import numpy as hnp
from PIL import Image

from rink_sim.render import yuv, yuv_jit
from rink_sim.render.video import Mp4Writer

BT601 = np.array([[0.299, 0.587, 0.114],
                  [-0.168736, -0.331264, 0.5],
                  [0.5, -0.418688, -0.081312]])


def planes(data: np.ndarray, w: int, h: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = w * h
    return (data[:n].reshape(h, w), data[n:n + n // 4].reshape(h // 2, w // 2),
            data[n + n // 4:].reshape(h // 2, w // 2))


def exact(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The formulas in floating point: Y per pixel, Cb and Cr of each 2x2 block's mean."""
    x = rgb[..., :3].astype(float)
    y = 16 + 219 / 255 * x @ BT601[0]
    h, w = rgb.shape[:2]
    mean = x.reshape(h // 2, 2, w // 2, 2, 3).mean(axis=(1, 3))
    return y, 128 + 224 / 255 * mean @ BT601[1], 128 + 224 / 255 * mean @ BT601[2]


@pytest.mark.parametrize(("colour", "want"), [
    ((0, 0, 0), (16, 128, 128)),
    ((255, 255, 255), (235, 128, 128)),
    ((255, 0, 0), (81, 90, 240)),     # 16 + 65.48; 128 - 37.80; 128 + 112
    ((0, 255, 0), (145, 54, 34)),     # 16 + 128.55; 128 - 74.20; 128 - 93.79
    ((0, 0, 255), (41, 240, 110)),    # 16 + 24.97; 128 + 112; 128 - 18.21
])
def test_the_primaries_black_and_white_by_hand(colour, want):
    rgb = np.empty((2, 4, 3), np.uint8)
    rgb[:] = colour
    y, u, v = planes(yuv.i420_reference(rgb), 4, 2)
    assert (y == want[0]).all() and (u == want[1]).all() and (v == want[2]).all()


def test_every_grey_has_no_colour_and_luma_rises_with_it():
    rgb = np.repeat(np.arange(256, dtype=np.uint8), 3).reshape(1, 256, 3).repeat(2, axis=0)
    y, u, v = planes(yuv.i420_reference(rgb), 256, 2)
    assert (u == 128).all() and (v == 128).all()
    assert (np.diff(y[0].astype(int)) >= 0).all() and y[0, 0] == 16 and y[0, -1] == 235
    assert (yuv.COEFFS[1:].sum(axis=1) == 0).all()


@settings(max_examples=60, deadline=None)
@given(hnp.arrays(np.uint8, hs.tuples(hs.integers(1, 8).map(lambda k: 2 * k),
                                      hs.integers(1, 8).map(lambda k: 2 * k), hs.just(3))))
def test_each_value_is_within_half_a_level_of_the_formulas(rgb):
    got = planes(yuv.i420_reference(rgb), rgb.shape[1], rgb.shape[0])
    for plane, want in zip(got, exact(rgb), strict=True):
        assert np.abs(plane - want).max() <= 0.512  # rounding, and 2**-15 coefficients


@pytest.mark.skipif(not yuv_jit.ENABLED, reason="numba's JIT is off")
@pytest.mark.parametrize("size", [(2, 2), (160, 90), (1280, 720), (322, 18)])
def test_the_compiled_pass_gives_numpys_bytes(size):
    rng = np.random.default_rng(sum(size))
    w, h = size
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    rgb[: h // 2, : w // 2] = (255, 255, 255)  # flat areas and every extreme too
    rgb[h // 2:, w // 2:] = 0
    image = Image.fromarray(rgb, "RGB")
    out = np.full(yuv.frame_bytes(size) + 5, 7, np.uint8)
    got = yuv.i420(image, out, yuv.kernel())
    assert np.array_equal(got, yuv.i420_reference(rgb))
    assert (out[len(got):] == 7).all()  # nothing past the frame's bytes
    assert np.array_equal(yuv.i420(image, out), got)  # numpy's path of the same call


@pytest.mark.skipif(not yuv_jit.ENABLED, reason="numba's JIT is off")
def test_an_image_pillow_keeps_in_pieces_is_packed_first():
    """Above Pillow's block size the pixels are not one piece of memory: no view of them, and
    the frame still converts (packed into bytes first)."""
    rgb = np.random.default_rng(5).integers(0, 256, (1800, 2560, 3), dtype=np.uint8)
    image = Image.fromarray(rgb, "RGB")
    assert yuv.rgbx_view(image) is None
    out = np.empty(yuv.frame_bytes(image.size), np.uint8)
    assert np.array_equal(yuv.i420(image, out, yuv.kernel()), yuv.i420_reference(rgb))


def test_the_view_is_the_images_pixels():
    rgb = np.random.default_rng(2).integers(0, 256, (6, 10, 3), dtype=np.uint8)
    image = Image.fromarray(rgb, "RGB")
    got = yuv.rgbx_view(image)
    if got is None:
        pytest.skip("this Pillow exports no Arrow array, or the machine is big-endian")
    view, keep = got
    assert view.tobytes() == image.tobytes("raw", yuv.RAWMODE)
    assert yuv.rgbx_view(image.convert("L")) is None  # RGB images only


def test_an_odd_frame_size_is_refused():
    with pytest.raises(ValueError, match="even frame size; got 5x4"):
        yuv.i420(Image.new("RGB", (5, 4)), np.empty(64, np.uint8))


def test_ffmpeg_encodes_the_planes_as_they_are(tmp_path: Path):
    """Lossless (crf 0): the MP4 decodes to the very yuv420p bytes the writer computed, so
    ffmpeg converted nothing on the way."""
    import imageio_ffmpeg

    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    with Mp4Writer(tmp_path / "v.mp4", 10, (64, 48), crf=0) as w:
        for f in frames:
            w.append(f)
    decoded = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(tmp_path / "v.mp4"),
         "-f", "rawvideo", "-pix_fmt", "yuv420p", "-"], capture_output=True, check=True).stdout
    assert decoded == b"".join(yuv.i420_reference(f).tobytes() for f in frames)


@pytest.mark.parametrize("cached", [True, False])
def test_a_first_compilation_is_announced_and_only_then(monkeypatch, caplog, cached):
    from controllers import safety_jit

    monkeypatch.setattr(safety_jit, "in_cache", lambda kernel: cached)
    with caplog.at_level("WARNING"):
        yuv_jit.warn_if_compiling()
    said = [r.getMessage() for r in caplog.records if r.name == "rink_sim.render.yuv_jit"]
    assert said == ([] if cached else [
        "compiling the video's colour conversion with numba: once per installation, a few "
        "seconds; later videos load it from the cache"])
