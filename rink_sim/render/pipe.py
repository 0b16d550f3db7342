"""Writing frames into ffmpeg's stdin from the drawing thread, without a copy and without a thread.

A frame (a Pillow image) goes into the pipe straight from Pillow's memory (its ``raw`` encoder
writes packed RGB rows to the file descriptor with the GIL released): no bytes object, no array.
The writes happen on the thread that draws, so no second Python thread competes for the GIL — a
feeder thread did, and every hand-over of the GIL stalled the simulation's next pymunk call by a
scheduler time slice on a busy machine.

The writes never block: a frame is written in bands of rows, each only once the pipe has room for
all of it (the pipe's fill level, ``FIONREAD``, against its size), and what does not fit yet
waits in a backlog of at most :data:`BACKLOG` frames that the next frames' calls keep draining,
so drawing and encoding overlap as they did with a feeder thread's queue. Only a full backlog
(ffmpeg behind by that many frames) or the final flush waits, in short sleeps that a signal
interrupts. Pillow's direct write does not resume a write cut short by a signal, so each band is
written with SIGINT/SIGTERM/SIGHUP held back (:func:`rink_sim.interrupts.masked`); as the write
cannot block, a Ctrl-C is delivered within one band however slow ffmpeg is. Where the pipe's size
or fill level cannot be read (not Linux), each frame is packed into bytes and written by Python's
file object, which retries after signals itself.
"""

from __future__ import annotations

import array
import contextlib
import time
from collections import deque
from typing import IO

from PIL import Image

from rink_sim.interrupts import masked

try:
    import fcntl
    import termios
except ImportError:  # not on POSIX
    fcntl = None  # type: ignore[assignment]
    termios = None  # type: ignore[assignment]

PIPE_BYTES = 1 << 20
"""The pipe to ffmpeg is grown to this where allowed (Linux's limit for a process without
privileges): a 1280x720 frame then goes through in three writes instead of 43."""

BACKLOG = 4
"""Frames that may wait for room in the pipe before drawing waits for ffmpeg."""

WAIT_S = 0.0005
"""How long the writer sleeps while the pipe has no room for the next band [s]."""


class FramePipe:
    """The write end of the pipe to ffmpeg (``stream``, a binary file object).

    Images handed to :meth:`write_image` must not change until :meth:`flush` returns (the
    renderer draws every frame on a new image).
    """

    def __init__(self, stream: IO[bytes]) -> None:
        self.stream = stream
        self.fd = stream.fileno()
        self.capacity = _grow(self.fd)
        self._backlog: deque[tuple[Image.Image, int]] = deque()  # (frame, next row to write)

    def write_image(self, image: Image.Image) -> None:
        """Queue ``image`` (mode RGB) as packed RGB rows (ffmpeg's ``rawvideo rgb24``) and write
        what fits; wait for ffmpeg only when :data:`BACKLOG` frames are already waiting."""
        if self.capacity is None:  # no fill level to wait on: Python's own write
            self.stream.write(image.tobytes())
            return
        self._backlog.append((image, 0))
        self._drain(wait=len(self._backlog) > BACKLOG)

    def flush(self) -> None:
        """Write every queued frame (waiting for ffmpeg as needed)."""
        while self._backlog:
            self._drain(wait=True)

    def _drain(self, wait: bool) -> None:
        """Write bands of the oldest frames while the pipe has room; with ``wait``, until the
        oldest frame is through."""
        assert self.capacity is not None
        while self._backlog:
            image, y0 = self._backlog[0]
            w, h = image.size
            row = 3 * w
            band = max(1, min(h - y0, self.capacity // row))  # rows: always fit an empty pipe
            if self.capacity - _queued(self.fd) < band * row:
                if not wait:
                    return
                time.sleep(WAIT_S)  # interruptible: a signal is handled here
                continue
            with masked():
                _write_rows(image, self.fd, y0, y0 + band)
            if y0 + band < h:
                self._backlog[0] = (image, y0 + band)
            else:
                self._backlog.popleft()
                wait = wait and len(self._backlog) > BACKLOG


def _write_rows(image: Image.Image, fd: int, y0: int, y1: int) -> None:
    """Rows ``y0 <= y < y1`` of ``image`` as packed RGB to ``fd`` (Pillow's raw encoder, as
    ``ImageFile._save`` drives it for a real file)."""
    image.load()
    encoder = Image._getencoder(image.mode, "raw", ("RGB", 0, 1))
    try:
        encoder.setimage(image.im, (0, y0, image.size[0], y1))
        code = encoder.encode_to_file(fd, PIPE_BYTES)  # an OSError if write() fails
    finally:
        encoder.cleanup()
    if code < 0:
        raise OSError(f"packing frame rows {y0}-{y1} failed (Pillow encoder status {code})")


def _grow(fd: int) -> int | None:
    """Grow the pipe to :data:`PIPE_BYTES` if allowed; its size, or None where the size or the
    fill level cannot be read."""
    set_size = getattr(fcntl, "F_SETPIPE_SZ", None) if fcntl is not None else None
    get_size = getattr(fcntl, "F_GETPIPE_SZ", None) if fcntl is not None else None
    if set_size is None or get_size is None or termios is None:
        return None
    with contextlib.suppress(OSError):
        fcntl.fcntl(fd, set_size, PIPE_BYTES)
    try:
        size = int(fcntl.fcntl(fd, get_size))
        _queued(fd)
    except OSError:
        return None
    return size if size > 0 else None


def _queued(fd: int) -> int:
    """Bytes written to the pipe that ffmpeg has not read yet."""
    buf = array.array("i", [0])
    fcntl.ioctl(fd, termios.FIONREAD, buf, True)
    return int(buf[0])
