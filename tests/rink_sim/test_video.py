"""The MP4 writer, PNG snapshots and the stacked ``compare`` frame.

Every file goes under tmp_path; the videos are tiny (a few dozen frames of 64-320 px) so the whole
module runs in a few seconds.
"""

from __future__ import annotations

import os
from pathlib import Path

import imageio.v2 as iio
import numpy as np
import pytest
from PIL import Image

from controllers.command import Command
from rink_sim.errors import ConfigError, OutputError
from rink_sim.render.renderer import Renderer, RenderOptions
from rink_sim.render.video import Mp4Writer, stack_vertical, write_png
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.rink import Rink


def grey_frames(n: int, size: tuple[int, int] = (64, 48)) -> list[np.ndarray]:
    """``n`` flat frames whose grey level encodes their index (10, 20, 30, ...)."""
    w, h = size
    return [np.full((h, w, 3), 10 * (k + 1) % 250, dtype=np.uint8) for k in range(n)]


def one_defender(pos: tuple[float, float], k: int, fps: float) -> TraceFrame:
    """Frame ``k`` of a run with one defender at ``pos`` and no attackers."""
    z = np.zeros((1, 2))
    cmd = Command(u=z, u_nom=z, cent=np.array([pos]), mass=np.ones(1), target=np.array([-1]),
                  h=np.full(1, np.nan), clamp_overrode=np.zeros(1, bool),
                  qp_failed=np.zeros(1, bool))
    return TraceFrame(frame=k, t=k / fps, defender_ids=("D1",), def_pos=np.array([pos]),
                      def_vel=z, attacker_ids=(), att_pos=np.zeros((0, 2)),
                      att_vel=np.zeros((0, 2)), puck_holder=None, command=cmd,
                      passcut_target=(None,))


def decode(path: Path) -> tuple[list[np.ndarray], dict]:
    reader = iio.get_reader(path, format="FFMPEG")
    try:
        meta = reader.get_meta_data()
        frames = [np.asarray(f) for f in reader]
    finally:
        reader.close()
    return frames, meta


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("n, fps", [(17, 10.0), (30, 30.0)])
def test_frame_count_and_duration_match_what_was_written(tmp_path, n, fps):
    out = tmp_path / "clip.mp4"
    with Mp4Writer(out, fps, (64, 48)) as w:
        for f in grey_frames(n):
            w.append(f)
    assert w.frames_written == n
    frames, meta = decode(out)
    assert len(frames) == n
    assert meta["fps"] == pytest.approx(fps)
    assert meta["duration"] == pytest.approx(n / fps, abs=1.0 / fps)
    assert meta["size"] == (64, 48)
    # the content survives H.264: each frame's grey level is the one written, in order
    levels = [float(f.mean()) for f in frames]
    np.testing.assert_allclose(levels, [10 * (k + 1) % 250 for k in range(n)], atol=4)
    assert leftovers(tmp_path) == ["clip.mp4"]  # no temporary file left beside it


def test_rendered_frames_encode_and_decode(tmp_path):
    rink = Rink.from_preset("paper")
    r = Renderer(rink, RenderOptions(width=320, heatmap=False), scene_name="t", p=2.0)
    out = tmp_path / "run.mp4"
    with Mp4Writer(out, 30, r.size) as w:
        for k in range(12):
            w.append(r.render(one_defender((10.0 + k, 15.0), k, 30.0)))
    frames, meta = decode(out)
    assert len(frames) == 12 and meta["size"] == r.size
    assert frames[0].shape == (r.size[1], r.size[0], 3)


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_an_interrupted_write_leaves_no_file(tmp_path, exc):
    out = tmp_path / "clip.mp4"
    with pytest.raises(exc), Mp4Writer(out, 10, (64, 48)) as w:
        for f in grey_frames(5):
            w.append(f)
        raise exc()
    assert leftovers(tmp_path) == []


def test_an_interrupted_write_keeps_the_previous_video(tmp_path):
    out = tmp_path / "clip.mp4"
    with Mp4Writer(out, 10, (64, 48)) as w:
        for f in grey_frames(3):
            w.append(f)
    before = out.read_bytes()
    with pytest.raises(KeyboardInterrupt), Mp4Writer(out, 10, (64, 48)) as w:
        for f in grey_frames(8):
            w.append(f)
        raise KeyboardInterrupt
    assert out.read_bytes() == before
    assert leftovers(tmp_path) == ["clip.mp4"]


def test_missing_folder_is_an_output_error_naming_it(tmp_path):
    missing = tmp_path / "no" / "such"
    with pytest.raises(OutputError, match="does not exist") as info:
        Mp4Writer(missing / "clip.mp4", 10, (64, 48))
    assert str(missing) in str(info.value) and "mkdir" in str(info.value)
    with pytest.raises(OutputError, match="does not exist"):
        write_png(missing / "snap.png", np.zeros((16, 16, 3), np.uint8))


def test_a_file_in_place_of_the_folder_is_an_output_error(tmp_path):
    not_a_folder = tmp_path / "renders"
    not_a_folder.write_text("a file, not a folder")
    with pytest.raises(OutputError, match="not a folder") as info:
        Mp4Writer(not_a_folder / "clip.mp4", 10, (64, 48))
    assert str(not_a_folder) in str(info.value)
    with pytest.raises(OutputError, match="is a folder"):
        Mp4Writer(tmp_path, 10, (64, 48))


@pytest.mark.parametrize("size", [(60, 48), (64, 40), (0, 16)])
def test_frame_size_must_be_a_multiple_of_16(tmp_path, size):
    with pytest.raises(ConfigError, match="multiples of 16"):
        Mp4Writer(tmp_path / "clip.mp4", 10, size)


def test_wrong_frames_and_fps_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="fps"):
        Mp4Writer(tmp_path / "a.mp4", 0, (64, 48))
    with pytest.raises(ConfigError, match=r"allowed \(48, 64, 3\) uint8"), \
            Mp4Writer(tmp_path / "b.mp4", 10, (64, 48)) as w:
        w.append(np.zeros((48, 64, 3), dtype=np.float32))
    assert leftovers(tmp_path) == []


def test_png_is_written_atomically_and_readable(tmp_path):
    img = np.zeros((32, 48, 3), dtype=np.uint8)
    img[5:9, 10:20] = (200, 30, 40)
    out = write_png(tmp_path / "snap.png", img)
    np.testing.assert_array_equal(np.asarray(Image.open(out).convert("RGB")), img)
    assert leftovers(tmp_path) == ["snap.png"]
    mask = os.umask(0)
    os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~mask  # shareable, like a plain open()


def test_stack_vertical_labels_each_run_and_stays_video_sized():
    a, b, c = (np.full((48, 64, 3), v, np.uint8) for v in (50, 120, 200))
    out = stack_vertical([a, b, c], ["p = 0.5", "p = 3", "p = 10"])
    assert out.shape[1] == 64 and out.shape[0] % 16 == 0 and out.shape[1] % 16 == 0
    strip = (out.shape[0] - 3 * 48) // 3
    assert strip > 0 and strip % 16 == 0
    for k, panel in enumerate((a, b, c)):  # panels in order, each under its own strip
        y0 = k * (strip + 48) + strip
        np.testing.assert_array_equal(out[y0 : y0 + 48], panel)
        label_rows = out[y0 - strip : y0]
        assert len(np.unique(label_rows.reshape(-1, 3), axis=0)) > 2  # text was drawn
    with pytest.raises(ConfigError, match="one label per image"):
        stack_vertical([a, b], ["only one"])
