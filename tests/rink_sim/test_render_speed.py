"""The render speed work keeps every pixel: the heatmap's blend table against blending each pixel,
the bounded house mask against the whole-half one, frames spliced into the pipe or written from
Pillow's memory against their bytes, and a stalled encoder that still lets a signal through."""

from __future__ import annotations

import errno
import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image, ImageChops, ImageDraw, ImageFilter

from controllers.density import DensityGrid
from controllers.params import Params
from rink_sim.errors import ConfigError
from rink_sim.render import geometry, heat, heat_jit, yuv
from rink_sim.render import style as st
from rink_sim.render.geometry import PixelTransform, density_layout
from rink_sim.render.overlay import _px, draw_clock, format_clock
from rink_sim.render.pipe import BACKLOG, FramePipe
from rink_sim.render.renderer import Renderer, RenderOptions
from rink_sim.render.rink import build_static_layers, erode
from rink_sim.render.video import Mp4Writer
from rink_sim.sim.rink import Rink, RinkPreset


def blend_each_pixel(renderer: Renderer, background: Image.Image, phi: np.ndarray
                     ) -> np.ndarray:
    """The heatmap composited the direct way (the renderer's former per-frame code): φ's levels
    resized over the box of the cells that show, opacity lookup times ``keep``, colormap, masked
    paste onto a copy of the background."""
    heat = renderer._heat
    img = background.copy()
    phi = np.where(np.isfinite(phi), phi, 0.0)
    peak = float(phi.max())
    idx = (np.clip(phi[::-1], 0.0, peak) * (255.0 / peak)).astype(np.uint8)
    rows, cols = np.flatnonzero(idx.any(axis=1)), np.flatnonzero(idx.any(axis=0))
    r0, r1 = max(0, rows[0] - 1), min(idx.shape[0], rows[-1] + 2)
    c0, c1 = max(0, cols[0] - 1), min(idx.shape[1], cols[-1] + 2, heat.last_col)
    box = (int(heat.col_px[c0]), int(heat.row_px[r0]), int(heat.col_px[c1]),
           int(heat.row_px[r1]))
    big = Image.fromarray(np.ascontiguousarray(idx[r0:r1, c0:c1]), "L").resize(
        (box[2] - box[0], box[3] - box[1]), Image.Resampling.BILINEAR)
    ox, oy = heat.box[:2]
    keep = heat.keep.crop((box[0] - ox, box[1] - oy, box[2] - ox, box[3] - oy))
    alpha = ImageChops.multiply(big.point(st.phi_alpha().tolist()), keep)
    big.putpalette(np.array(st.phi_colormap(), dtype=np.uint8).ravel().tolist())
    img.paste(big.convert("RGB"), box, alpha)
    return np.asarray(img)


@pytest.mark.parametrize("jit", [True, False])
@pytest.mark.parametrize("width", [320, 640, 1280])  # cells of ~0.5, ~1 and ~2 pixels
@pytest.mark.parametrize("view", ["full", "zone"])
def test_heatmap_table_gives_the_pixels_of_blending_each_pixel(view, width, jit, monkeypatch):
    # compiled (rink_sim.render.heat_jit, where the cells are enlarged) or Pillow's resize
    monkeypatch.setattr(heat, "USE_JIT", jit)
    rink = Rink.from_preset("paper")
    geom = rink.density_geometry()
    r = Renderer(rink, RenderOptions(width=width, view=view), geometry=geom)
    assert (r._heat._jit is not None) == (jit and heat_jit.ENABLED)
    grid = DensityGrid(rink.outline, Params(), geom)
    rng = np.random.default_rng(3)
    background = r._background(False, False)
    for k in range(5):  # boxes of every size one after the other: the reused buffers
        att = np.column_stack([rng.uniform(2, rink.half_x, 5), rng.uniform(2, rink.width - 2, 5)])
        phi = np.array(grid.phi(att, rng.normal(0, 2, (5, 2)), k % 5), dtype=float)
        if k == 3:  # NaN cells show as no density
            phi[::7, ::5] = np.nan
        if k == 4:  # one cell: the smallest box
            phi = np.zeros_like(phi)
            phi[40, 60] = 1.0
        img = background.copy()
        r._heat.paste(img, phi, background)
        assert np.array_equal(np.asarray(img), blend_each_pixel(r, background, phi))


def test_heatmap_of_the_wrong_shape_names_both_shapes():
    rink = Rink.from_preset("paper")
    r = Renderer(rink, RenderOptions(width=320), geometry=rink.density_geometry())
    img = r._background(False, False).copy()
    with pytest.raises(ConfigError, match=r"shape \(3, 4\).*expects.*\(300, 300\)"):
        r._heat.paste(img, np.ones((3, 4)), r._background(False, False))


@pytest.mark.parametrize("preset", list(RinkPreset))
def test_house_mask_tested_in_its_circle_gives_the_same_layers(preset):
    rink = Rink.from_preset(preset)
    geom = rink.density_geometry()
    r = Renderer(rink, RenderOptions(width=480), geometry=geom)
    (hx, hy), hr = geom.house_centre, geom.house_radius
    bounded = build_static_layers(rink, r.layout, geom.in_house, True, (hx - hr, hx + hr,
                                                                        hy - hr, hy + hr))
    whole = build_static_layers(rink, r.layout, geom.in_house, True, None)
    for name in ("plain", "full", "marks_alpha", "ice_mask"):
        assert np.array_equal(np.asarray(getattr(bounded, name)),
                              np.asarray(getattr(whole, name))), name
    assert np.asarray(whole.plain).std() > 0  # the house is there to compare


@pytest.mark.parametrize("grid", [0.1, 0.25, 0.4])
@pytest.mark.parametrize("preset", list(RinkPreset))
def test_density_layout_is_the_density_grids_layout(preset, grid):
    rink = Rink.from_preset(preset)
    geom = rink.density_geometry()
    assert density_layout(rink, geom, grid) == DensityGrid(rink.outline, Params(grid=grid),
                                                           geom).layout


def _received(chunks: list[Image.Image], capacity: int | None, splice: bool | None = None,
              refuse: bool = False) -> str:
    """SHA-1 of what a child process reads from a :class:`FramePipe` fed ``chunks``; with
    ``refuse``, every ``vmsplice`` fails as where it is not allowed."""
    child = subprocess.Popen([sys.executable, "-c", "import hashlib, sys; "
                              "print(hashlib.sha1(sys.stdin.buffer.read()).hexdigest())"],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    assert child.stdin is not None and child.stdout is not None
    pipe = FramePipe(child.stdin, splice=splice)
    if pipe.capacity is not None:
        pipe.capacity = capacity if capacity is not None else None
    if refuse and pipe.splicing:
        def refused(fd: int, payload: np.ndarray, at: int) -> int:
            raise OSError(errno.EPERM, "not allowed")
        pipe._splicer = refused
    for im in chunks:
        pipe.write_image(im)
    pipe.flush()
    assert not pipe._spliced  # every spliced frame was read before flush returned
    child.stdin.close()
    digest = child.stdout.read().decode().strip()
    child.wait()
    return digest


def _frames(n: int, size: tuple[int, int] = (160, 90)) -> list[Image.Image]:
    rng = np.random.default_rng(1)
    return [Image.fromarray(rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8), "RGB")
            for _ in range(n)]


def _sha1(frames: list[Image.Image]) -> str:
    """SHA-1 of the frames' yuv420p bytes by the numpy definition."""
    return hashlib.sha1(b"".join(yuv.i420_reference(np.asarray(im)).tobytes()
                                 for im in frames)).hexdigest()


@pytest.mark.parametrize("splice", [None, False])
@pytest.mark.parametrize("capacity", [1 << 20, 9000, None])
def test_frames_go_through_the_pipe_byte_for_byte(capacity, splice):
    frames = _frames(7)
    assert _received(frames, capacity, splice) == _sha1(frames)


def test_frames_larger_than_the_pipe_are_spliced_byte_for_byte():
    """Frames of several times the pipe's size, more of them than the backlog holds: each goes
    in over several calls, and every one is read whole."""
    frames = _frames(BACKLOG + 4, (1280, 720))
    assert _received(frames, 1 << 20) == _sha1(frames)


def test_a_refused_vmsplice_writes_the_frames_instead():
    frames = _frames(3)
    assert _received(frames, 1 << 20, refuse=True) == _sha1(frames)


def test_a_frame_packs_to_its_bytes():
    for im in _frames(2, (161, 7)):
        packed = yuv.pack_rgbx(im)
        assert packed == im.tobytes("raw", yuv.RAWMODE)
        pixels = np.frombuffer(packed, dtype=np.uint8).reshape(7, 161, 4)
        assert np.array_equal(pixels[..., :3], np.asarray(im))  # ffmpeg's rgb0: R, G, B, unused


def test_frames_are_spliced_into_a_pipe_on_linux_only_when_asked():
    r, w = os.pipe()
    try:
        with os.fdopen(w, "wb") as stream:
            pipe = FramePipe(stream)
            assert pipe.splicing == (sys.platform.startswith("linux")
                                     and pipe.capacity is not None)
            assert not FramePipe(stream, splice=False).splicing
    finally:
        os.close(r)


@pytest.mark.parametrize("splice", [None, False])
def test_a_pipe_nobody_reads_any_more_fails_the_flush_instead_of_waiting(splice):
    """ffmpeg gone with frames still in the pipe or waiting for room: flush raises (EPIPE)
    rather than waiting for ever for the pipe to drain."""
    read_fd, write_fd = os.pipe()
    with os.fdopen(write_fd, "wb") as stream:
        pipe = FramePipe(stream, splice=splice)
        if pipe.capacity is None:
            os.close(read_fd)
            pytest.skip("the pipe's fill level cannot be read here")
        for im in _frames(2, (1280, 720)):  # 2.8 MB of yuv420p: no room for it in a 1 MB pipe
            pipe.write_image(im)
        os.close(read_fd)
        start = time.perf_counter()
        with pytest.raises(BrokenPipeError):
            pipe.flush()
        assert time.perf_counter() - start < 5


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="needs setitimer")
def test_a_signal_gets_through_while_the_encoder_stalls():
    """Nobody reads the pipe: the writer waits for room, interruptibly, instead of blocking in a
    write with the signals held back."""
    read_fd, write_fd = os.pipe()

    class Alarm(Exception):
        pass

    def ring(signum, frame):
        raise Alarm

    old = signal.signal(signal.SIGALRM, ring)
    stream = os.fdopen(write_fd, "wb")
    try:
        pipe = FramePipe(stream)
        if pipe.capacity is None:
            pytest.skip("the pipe's fill level cannot be read here")
        frame = Image.new("RGB", (1280, 720), (9, 9, 9))
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        start = time.perf_counter()
        with pytest.raises(Alarm):
            for _ in range(10):  # ~14 MB into a pipe of at most a few MB
                pipe.write_image(frame)
        assert time.perf_counter() - start < 5
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        stream.close()
        os.close(read_fd)


def test_an_image_and_its_array_make_the_same_mp4(tmp_path: Path):
    rink = Rink.from_preset("paper")
    r = Renderer(rink, RenderOptions(width=320), geometry=rink.density_geometry())
    frames = [r._background(False, False).copy() for _ in range(3)]
    for k, im in enumerate(frames):
        im.paste((200, 30 * k, 40), (10 * k, 60, 10 * k + 40, 100))
    for name, as_array in (("image.mp4", False), ("array.mp4", True)):
        with Mp4Writer(tmp_path / name, 10, r.size) as w:
            for im in frames:
                w.append(np.asarray(im) if as_array else im)
    assert (tmp_path / "image.mp4").read_bytes() == (tmp_path / "array.mp4").read_bytes()


def test_a_wrong_image_is_refused_naming_the_frame(tmp_path: Path):
    with Mp4Writer(tmp_path / "v.mp4", 10, (64, 48)) as w:
        w.append(Image.new("RGB", (64, 48)))
        with pytest.raises(ConfigError, match=r"frame 1 is a 64x32 RGB image; allowed 64x48"):
            w.append(Image.new("RGB", (64, 32)))
        with pytest.raises(ConfigError, match=r"frame 1 is a 64x48 L image"):
            w.append(Image.new("L", (64, 48)))


def walk_each_vertex(poly, labels, n, c, label):
    """Sutherland-Hodgman one vertex at a time (the clip's former code): the reference."""
    k = len(poly)
    if k == 0:
        return poly, labels
    nx, ny = n
    side = [px * nx + py * ny - c for px, py in poly]
    if all(sd <= 0 for sd in side):
        return poly, labels
    out, out_labels = [], []
    for i in range(k):
        j = i + 1 if i + 1 < k else 0
        si, sj = side[i], side[j]
        a_in, b_in = si <= 0, sj <= 0
        if a_in:
            out.append(poly[i])
            out_labels.append(labels[i])
        if a_in != b_in:
            t = si / (si - sj)
            (ax, ay), (bx, by) = poly[i], poly[j]
            out.append((ax + t * (bx - ax), ay + t * (by - ay)))
            out_labels.append(label if a_in else labels[i])
    return out, out_labels


def test_voronoi_clip_by_runs_is_the_walk_over_each_vertex():
    """The same vertices, floats and labels, also with vertices on the line (integer grids)
    and lines through no, one or every vertex."""
    rng = np.random.default_rng(5)
    outline = [tuple(p) for p in Rink.from_preset("paper").outline.tolist()]
    square = [(0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]
    for trial in range(3000):
        poly = outline if trial % 3 == 0 else square if trial % 3 == 1 else \
            [tuple(p) for p in np.round(rng.uniform(-5, 5, (rng.integers(1, 9), 2)), 0).tolist()]
        labels = list(rng.integers(-1, 9, len(poly)).tolist())
        n = tuple(np.round(rng.normal(0, 2, 2), int(rng.integers(0, 3))).tolist())
        c = float(np.round(rng.normal(0, 20 if poly is outline else 3), int(rng.integers(0, 2))))
        assert geometry._clip(poly, labels, n, c, 7) == walk_each_vertex(poly, labels, n, c, 7)


def test_pixel_transform_is_its_formula_bit_for_bit():
    rng = np.random.default_rng(6)
    tf = PixelTransform(21.33, 13.7, 640.25)
    q = rng.uniform(-70, 70, (50, 3, 2))
    q[0, 0] = (0.0, -0.0)
    want = np.empty_like(q)
    want[..., 0] = tf.x0 + tf.scale * q[..., 0]
    want[..., 1] = tf.y0 - tf.scale * q[..., 1]
    assert tf.to_px(q).tobytes() == want.tobytes()
    assert tf.to_px([1, 2]).tolist() == [tf.x0 + tf.scale, tf.y0 - 2 * tf.scale]


def draw_clock_as_text(img: Image.Image, layout: Any, t: float, frame: int) -> None:
    """The clock written with ``ImageDraw.text`` every frame (the former code): the reference."""
    u = layout.unit
    d = ImageDraw.Draw(img)
    mid, cx = layout.top / 2, layout.width * 0.62
    f = st.font(_px(24, u), True)
    d.text((cx, mid), format_clock(t), fill=st.BAR_TEXT, font=f, anchor="mm")
    w = d.textlength(format_clock(t), font=f)
    d.text((cx + w / 2 + 10 * u, mid + 2 * u), f"frame {frame}", fill=st.BAR_MUTED,
           font=st.font(_px(12, u)), anchor="lm")


@pytest.mark.parametrize(("width", "view"), [(320, "full"), (1280, "full"), (1920, "full"),
                                             (1280, "zone")])
def test_the_clock_laid_from_its_rendered_text_is_the_text_drawn(width, view):
    """Frame after frame (the clock's text is rendered once per tenth of a second), also over
    players' marks reaching into the title bar."""
    rink = Rink.from_preset("paper")
    r = Renderer(rink, RenderOptions(width=width, view=view), geometry=rink.density_geometry())
    base = r._background(False, False).copy()
    ImageDraw.Draw(base).ellipse([base.width * 0.6, 2, base.width * 0.66, r.layout.top],
                                 fill=(200, 40, 40))
    for frame in (0, 1, 2, 3, 599, 600, 601, 7199, 36000):
        t = frame / 30
        ours, want = base.copy(), base.copy()
        draw_clock(ours, r.layout, t, frame)
        draw_clock_as_text(want, r.layout, t, frame)
        assert np.array_equal(np.asarray(ours), np.asarray(want)), (width, view, frame)


def test_erosion_is_pillows_min_filter():
    """Random masks of every shape from one pixel up, edges included."""
    rng = np.random.default_rng(8)
    for _ in range(300):
        h, w = (int(v) for v in rng.integers(1, 30, 2))
        a = np.where(rng.random((h, w)) < 0.6, rng.integers(0, 256, (h, w)), 0).astype(np.uint8)
        im = Image.fromarray(a, "L")
        for size in (3, 5):
            assert np.array_equal(np.asarray(erode(im, size)),
                                  np.asarray(im.filter(ImageFilter.MinFilter(size)))), (h, w)
