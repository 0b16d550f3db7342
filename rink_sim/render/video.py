"""Encoding only: the MP4 writer, atomic PNG snapshots and the vertical stack used by ``compare``.

:class:`Mp4Writer` pipes frames to ffmpeg as yuv420p (imageio's ffmpeg binary; H.264, so any
browser or QuickTime plays the file). ffmpeg runs in its own process, so encoding overlaps with the
drawing of the next frame; the frames are written on the drawing thread
(:mod:`rink_sim.render.pipe` says why there is no feeder thread any more). The video goes to a
temporary file beside the destination and is renamed onto it only when the writer closes without
error; an exception or Ctrl-C deletes the temporary file, so no broken MP4 is ever left behind.

ffmpeg is started in ``__enter__``, on the caller's (main) thread and without ``fork()``: no
``preexec_fn``, so CPython spawns it with ``vfork``/``posix_spawn``, which do not run
``pthread_atfork`` handlers. (imageio starts ffmpeg lazily, on the first frame -- then in a
feeder thread -- with ``preexec_fn=os.setpgrp``, which forces ``fork()``; OpenBLAS's atfork
handler then tore down its thread pool while the main thread was inside a BLAS call of the
density, and the run spun forever.) ffmpeg gets its own process group (``process_group=0``), so
a Ctrl-C reaches only rink_sim, which stops the encoder itself.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from rink_sim.atomic import (
    atomic_path,
    check_output_path,
    describe_os_error,
    forget_temp,
    make_temp,
    publish,
)
from rink_sim.errors import ConfigError, OutputError
from rink_sim.render import style as st
from rink_sim.render.pipe import FramePipe
from rink_sim.render.yuv import PIX_FMT

MACRO_BLOCK = 16
"""Frame width and height must be multiples of this (H.264 macroblocks, yuv420p chroma)."""


class Mp4Writer:
    """Context manager writing an H.264 MP4 of ``size = (width, height)`` frames at ``fps``.

    ``append`` writes each frame into ffmpeg's stdin on the calling thread
    (:class:`~rink_sim.render.pipe.FramePipe`: a Pillow image converted to yuv420p from its
    memory and spliced into the pipe, or written); ffmpeg
    reads and encodes in its own process, so encoding overlaps with the drawing of the next
    frame.

    Args:
        path: the destination ``.mp4``; its folder must exist and be writable.
        fps: frames per second (the scene's), > 0.
        size: ``(width, height)`` in pixels, both positive multiples of 16.
        crf: x264 constant rate factor (0-51, lower is better); 20 keeps thin lines and small text
            clean.
        preset: x264 speed preset. ``ultrafast`` (the default) costs the encoder least CPU, at
            about 7 MB per 24 s of 720p; ``veryfast`` gives the same picture at a third of the
            size for ~1.7x the encoder's CPU.
        stdin: the read end of a pipe a drawing process started earlier writes the frames into
            (:class:`~rink_sim.render.drawspawn.DrawChild`): ffmpeg reads it, and this writer
            owns it (closes it) and takes no frames itself.

    Raises:
        OutputError: the folder is missing or unwritable (on construction), or ffmpeg fails.
        ConfigError: a bad ``fps``, ``size`` or ``crf``, or a frame of the wrong shape / dtype.
    """

    def __init__(self, path: str | os.PathLike[str], fps: float, size: tuple[int, int],
                 crf: int = 20, preset: str = "ultrafast", stdin: int | None = None) -> None:
        self._stdin = stdin
        try:
            self._configure(path, fps, size, crf, preset)
        except BaseException:
            self._close_stdin()  # a pipe handed over is this writer's, even when it refuses
            raise

    def _configure(self, path: str | os.PathLike[str], fps: float, size: tuple[int, int],
                   crf: int, preset: str) -> None:
        self.path = check_output_path(path, "video")
        where = f"video {str(self.path)!r}"
        if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
            raise ConfigError(f"{where}: fps must be a number > 0, got {fps!r}")
        w, h = (int(v) for v in size)
        if w <= 0 or h <= 0 or w % MACRO_BLOCK or h % MACRO_BLOCK:
            raise ConfigError(f"{where}: frame size {w}x{h}; allowed positive multiples of "
                              f"{MACRO_BLOCK}")
        if not (isinstance(crf, int) and 0 <= crf <= 51):
            raise ConfigError(f"{where}: crf must be an int in [0, 51], got {crf!r}")
        self.fps = float(fps)
        self.size = (w, h)
        self.crf = crf
        self.preset = preset
        self.frames_written = 0
        self._where = where
        self._tmp: Path | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._pipe: FramePipe | None = None
        self._log: Any = None

    def ffmpeg_command(self, out: Path) -> list[str]:
        """The ffmpeg command line: raw yuv420p frames on stdin
        (:data:`~rink_sim.render.yuv.PIX_FMT`, converted by :class:`FramePipe`), H.264 MP4 at
        ``out``."""
        import imageio_ffmpeg

        w, h = self.size
        # +faststart: the index goes first, so a browser starts playing before the end.
        # -threads 1: one x264 thread decodes to the very frames its default of 1.5 threads a
        # core does, with less CPU, and does not crowd the drawing process off the cores it
        # shares with it (finland with video ~8 % faster in 8 interleaved pairs of runs); at
        # `ultrafast` one thread encodes 720p faster than a frame is drawn
        return [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-f", "rawvideo", "-vcodec", "rawvideo",
                "-s", f"{w}x{h}", "-pix_fmt", PIX_FMT, "-r", _rate(self.fps), "-i", "-", "-an",
                "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-v", "error",
                "-preset", self.preset, "-crf", str(self.crf), "-threads", "1",
                "-movflags", "+faststart", str(out)]

    def __enter__(self) -> Mp4Writer:
        self._tmp = make_temp(self.path, suffix=".tmp.mp4")
        try:
            self._log = tempfile.TemporaryFile()  # closed by _close_log
            source: int = subprocess.PIPE if self._stdin is None else self._stdin
            self._proc = subprocess.Popen(
                self.ffmpeg_command(self._tmp), stdin=source,
                stdout=subprocess.DEVNULL, stderr=self._log, close_fds=True, process_group=0)
            if self._stdin is None:
                assert self._proc.stdin is not None
                self._pipe = FramePipe(self._proc.stdin)
            self._close_stdin()  # ffmpeg's copy is the one that reads
        except OSError as e:
            self._discard()
            raise OutputError(f"{self._where}: cannot start ffmpeg: {e.strerror or e}") from e
        except BaseException:
            self._discard()
            raise
        return self

    def _close_stdin(self) -> None:
        """Close the pipe end given as ``stdin`` (once ffmpeg has its copy, or on failure)."""
        if self._stdin is not None:
            with contextlib.suppress(OSError):
                os.close(self._stdin)
            self._stdin = None

    def _ffmpeg_said(self) -> str:
        if self._log is None:
            return ""
        with contextlib.suppress(OSError, ValueError):
            self._log.seek(0)
            lines = self._log.read()[-2000:].decode("utf-8", "replace").strip().splitlines()
            return lines[-1].strip() if lines else ""
        return ""

    def _close_process(self, kill: bool) -> int | None:
        """Wait for ffmpeg to finish (its stdin closed) or kill it; return its exit status."""
        proc, self._proc = self._proc, None
        self._pipe = None
        if proc is None:
            return None
        if kill:
            with contextlib.suppress(OSError):
                proc.kill()
        with contextlib.suppress(OSError, ValueError):
            if proc.stdin is not None:
                proc.stdin.close()
        return proc.wait()

    def append(self, image: np.ndarray | Image.Image) -> None:
        """Encode one frame: a (height, width, 3) uint8 array or an RGB image of :attr:`size`
        (``Renderer.render_image``: converted to yuv420p straight from the image's memory; an
        array is copied into an image first)."""
        if self._pipe is None:
            raise OutputError(f"{self._where}: append() outside the 'with' block")
        w, h = self.size
        if isinstance(image, Image.Image):
            if image.mode != "RGB" or image.size != (w, h):
                raise ConfigError(f"{self._where}: frame {self.frames_written} is a "
                                  f"{image.size[0]}x{image.size[1]} {image.mode} image; "
                                  f"allowed {w}x{h} RGB")
        elif image.shape != (h, w, 3) or image.dtype != np.uint8:
            raise ConfigError(f"{self._where}: frame {self.frames_written} has shape "
                              f"{image.shape} {image.dtype}; allowed ({h}, {w}, 3) uint8")
        pipe = self._pipe
        frame = image if isinstance(image, Image.Image) else Image.fromarray(image, "RGB")
        self._write(lambda: pipe.write_image(frame))
        self.frames_written += 1

    def input_fd(self) -> int:
        """The write end of ffmpeg's stdin, for a drawing process to write the frames into
        (:mod:`rink_sim.render.drawproc`); :meth:`release_input` once that process has it."""
        if self._proc is None or self._proc.stdin is None or self._pipe is None:
            raise OutputError(f"{self._where}: input_fd() outside the 'with' block")
        return self._proc.stdin.fileno()

    def release_input(self) -> None:
        """Close this process's end of ffmpeg's stdin: another process writes the frames, and
        ffmpeg sees the end of the video when that process closes its end (or dies). Set
        :attr:`frames_written` to what it wrote before the block ends."""
        if self._proc is not None and self._proc.stdin is not None:
            with contextlib.suppress(OSError):
                self._proc.stdin.close()
        self._pipe = None

    def ffmpeg_failed(self) -> str | None:
        """What ffmpeg said if it has already stopped with an error, else None."""
        if self._proc is None:
            return None
        code = self._proc.poll()
        if not code:
            return None
        return self._ffmpeg_said() or f"exit status {code}"

    def _write(self, write: Callable[[], object]) -> None:
        """Run ``write``; a failed pipe write (EPIPE: ffmpeg has stopped) is an OutputError with
        what ffmpeg said."""
        try:
            write()
        except (OSError, ValueError) as e:
            code = self._close_process(kill=True)
            said = self._ffmpeg_said()
            raise OutputError(f"{self._where}: ffmpeg stopped after {self.frames_written} "
                              f"frames: {said or e or f'exit status {code}'}") from e

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is not None:
            self._discard()
            return
        if self._tmp is None:
            return
        try:
            if self.frames_written == 0:
                raise OutputError(f"{self._where}: no frames were written; the run produced "
                                  "nothing to encode")
            if self._pipe is not None:
                self._write(self._pipe.flush)  # the frames still waiting for room
            code = self._close_process(kill=False)
            if code:
                said = self._ffmpeg_said()
                raise OutputError(f"{self._where}: ffmpeg failed (exit status {code})"
                                  + (f": {said}" if said else ""))
            self._close_log()
            publish(self._tmp, self.path)
            self._tmp = None
        except OSError as e:
            self._discard()
            raise OutputError(describe_os_error(self.path, e)) from e
        except BaseException:
            self._discard()
            raise

    def _discard(self) -> None:
        """Kill ffmpeg (errors ignored) and delete the temporary file."""
        try:
            with contextlib.suppress(Exception):
                self._close_process(kill=True)
        finally:
            self._proc = None
            self._pipe = None
            self._close_stdin()
            self._close_log()
            if self._tmp is not None:
                forget_temp(self._tmp)
                with contextlib.suppress(OSError):
                    self._tmp.unlink()
                self._tmp = None

    def _close_log(self) -> None:
        if self._log is not None:
            with contextlib.suppress(OSError):
                self._log.close()
            self._log = None


def _rate(fps: float) -> str:
    """The frame rate as ffmpeg's rational (30000/1001 stays exact)."""
    from fractions import Fraction

    return str(Fraction(fps).limit_denominator())


def write_png(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG atomically (temporary file, then rename).

    Raises:
        OutputError: the folder is missing or unwritable.
    """
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise ConfigError(f"snapshot {str(path)!r}: image has shape {arr.shape} {arr.dtype}; "
                          "allowed (H, W, 3) uint8")
    with atomic_path(path, "snapshot") as tmp:
        Image.fromarray(arr, "RGB").save(tmp, format="PNG", optimize=True)
    return Path(path)


def stack_vertical(images: Sequence[np.ndarray], labels: Sequence[str]) -> np.ndarray:
    """Stack frames top to bottom, each under a label strip (e.g. ``"p = 0.5"``), for ``compare``.

    Frames of different widths are centred on the widest. Every strip is a multiple of 16 pixels
    high and the panels are padded to multiples of 16, so the result is a valid video frame.
    Returns an (H, W, 3) uint8 array.
    """
    if len(images) == 0 or len(images) != len(labels):
        raise ConfigError(f"stack_vertical: got {len(images)} images and {len(labels)} labels; "
                          "allowed one label per image, at least one image")
    width = _round16(max(int(im.shape[1]) for im in images))
    rows: list[np.ndarray] = []
    for im, label in zip(images, labels, strict=True):
        rows.append(_label_strip(str(label), width))
        h = _round16(int(im.shape[0]))
        panel = np.zeros((h, width, 3), dtype=np.uint8)
        panel[...] = st.OUTSIDE
        x = (width - im.shape[1]) // 2
        panel[: im.shape[0], x : x + im.shape[1]] = im[..., :3]
        rows.append(panel)
    return np.ascontiguousarray(np.concatenate(rows, axis=0))


def _round16(n: int) -> int:
    return -(-n // MACRO_BLOCK) * MACRO_BLOCK


@functools.lru_cache(maxsize=32)
def _label_strip(label: str, width: int) -> np.ndarray:
    """A dark strip ``width`` wide with ``label`` in large type on the left (cached, read-only)."""
    unit = width / 1280.0
    h = _round16(int(round(40 * unit)))
    img = Image.new("RGB", (width, h), (8, 12, 20))
    d = ImageDraw.Draw(img)
    d.rectangle([0, 0, int(round(8 * unit)), h], fill=st.PUCK_HOLDER)
    d.text((22 * unit, h / 2), label, fill=st.BAR_TEXT, font=st.font(max(8, int(26 * unit)), True),
           anchor="lm")
    arr = np.asarray(img).copy()
    arr.setflags(write=False)
    return arr

