"""Writing frames into ffmpeg's stdin from the drawing thread, without a thread.

A frame goes to ffmpeg as Pillow keeps an RGB pixel in memory: four bytes, R, G, B and one
unused (ffmpeg's ``rgb0``, :data:`RAWMODE`), so taking a frame's bytes is a copy of its rows
rather than packing every pixel into three (~0.1 ms instead of ~0.45 ms for 1280x720), and
ffmpeg converts ``rgb0`` to yuv420p with fewer instructions than ``rgb24``; the pictures, and so
the MP4, are the same.

On Linux a frame is taken once into bytes (Pillow's ``raw`` encoder, as for a file) and handed
to the pipe with ``vmsplice(2)``: the pipe takes references to those pages instead of a copy,
and ffmpeg's read copies them out, so the kernel's copy of every frame into pipe pages (~0.4 ms
of system time for a 1280x720 frame, of the ~1 ms that writing it cost) is gone. The bytes of a
frame are kept until ffmpeg has read past them (the bytes handed over less the pipe's fill
level, ``FIONREAD``): pages the pipe still refers to are never freed, let alone reused, and
:meth:`FramePipe.flush` waits for the pipe to be empty. Where ``vmsplice`` is missing or
refused, each frame goes into the pipe straight from Pillow's memory (its ``raw`` encoder writes
the rows to the file descriptor with the GIL released). Either way ffmpeg reads the very
same bytes, and the writes happen on the thread that draws, so no second Python thread competes
for the GIL -- a feeder thread did, and every hand-over of the GIL stalled the simulation's next
pymunk call by a scheduler time slice on a busy machine.

The writes never block: a spliced frame goes in as far as the pipe has room
(``SPLICE_F_NONBLOCK``); a written frame in bands of rows, each only once the pipe has room for
all of it (the pipe's fill level against its size). What does not fit yet waits in a backlog of
at most :data:`BACKLOG` frames that the next frames' calls keep draining, so drawing and
encoding overlap as they did with a feeder thread's queue. Only a full backlog (ffmpeg behind by
that many frames) or the final flush waits, in short sleeps that a signal interrupts (and that
end with :class:`BrokenPipeError` once nothing reads the pipe). Pillow's direct write does not
resume a write cut short by a signal, so each band is written with SIGINT/SIGTERM/SIGHUP held
back (:func:`rink_sim.interrupts.masked`); as the write cannot block, a Ctrl-C is delivered
within one band however slow ffmpeg is. Where the pipe's size or fill level cannot be read (not
Linux), each frame is packed into bytes and written by Python's file object, which retries after
signals itself.
"""

from __future__ import annotations

import array
import contextlib
import ctypes
import errno
import os
import select
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import IO

from PIL import Image

from rink_sim.interrupts import masked

try:
    import fcntl
    import termios
except ImportError:  # not on POSIX
    fcntl = None  # type: ignore[assignment]
    termios = None  # type: ignore[assignment]

RAWMODE = "RGBX"
"""Pillow's raw mode of the bytes of a frame: its own layout of an RGB pixel (ffmpeg's ``rgb0``,
:data:`rink_sim.render.video.PIX_FMT`)."""
BYTES_PER_PIXEL = 4

PIPE_BYTES = 1 << 20
"""The pipe to ffmpeg is grown to this where allowed (Linux's limit for a process without
privileges): a 1280x720 frame then goes through in four writes instead of 57."""

BACKLOG = 4
"""Frames that may wait for room in the pipe before drawing waits for ffmpeg."""

WAIT_S = 0.0005
"""How long the writer sleeps while the pipe has no room for the next band [s]."""

SPLICE_F_NONBLOCK = 2
"""``vmsplice`` flag (linux/splice.h): do not wait for room in the pipe."""

Splicer = Callable[[int, bytes, int], int]
"""``(fd, payload, offset)`` -> bytes of ``payload[offset:]`` the pipe took (0: no room)."""


class FramePipe:
    """The write end of the pipe to ffmpeg (``stream``, a binary file object).

    ``splice``: hand frames over with ``vmsplice`` where the platform allows (None: where it
    does; False: never, each frame written). Images handed to :meth:`write_image` must not
    change until :meth:`flush` returns (the renderer draws every frame on a new image).
    """

    def __init__(self, stream: IO[bytes], splice: bool | None = None) -> None:
        self.stream = stream
        self.fd = stream.fileno()
        self.capacity = _grow(self.fd)
        self._splicer = _vmsplice() if splice is not False and self.capacity is not None \
            else None
        # (frame, its packed bytes when spliced, the next row or byte to write)
        self._backlog: deque[tuple[Image.Image, bytes | None, int]] = deque()
        self._spliced: deque[tuple[int, bytes]] = deque()  # (bytes handed over with it, frame)
        self._handed = 0  # bytes spliced so far

    @property
    def splicing(self) -> bool:
        """Do frames go in with ``vmsplice`` (until it is refused)?"""
        return self._splicer is not None

    def write_image(self, image: Image.Image) -> None:
        """Queue ``image`` (mode RGB) as :data:`RAWMODE` rows (ffmpeg's ``rawvideo rgb0``) and write
        what fits; wait for ffmpeg only when :data:`BACKLOG` frames are already waiting."""
        if self.capacity is None:  # no fill level to wait on: Python's own write
            self.stream.write(image.tobytes("raw", RAWMODE))
            return
        self._backlog.append((image, _pack(image) if self._splicer is not None else None, 0))
        self._drain(wait=len(self._backlog) > BACKLOG)

    def flush(self) -> None:
        """Write every queued frame (waiting for ffmpeg as needed); with spliced frames, wait
        until ffmpeg has read them all, so that their memory may be reused."""
        while self._backlog:
            self._drain(wait=True)
        while self._spliced:
            self._release()
            if self._spliced:
                self._wait()

    def _drain(self, wait: bool) -> None:
        """Write the oldest frames while the pipe has room; with ``wait``, until the oldest
        frame is through."""
        while self._backlog:
            image, payload, at = self._backlog[0]
            if payload is not None and self._splicer is not None:
                done = self._splice(payload, at)
                end = len(payload)
            else:  # written (also a frame packed before vmsplice was refused)
                payload = None
                done, end = self._write_band(image, at), image.size[1]
            if done is None:  # no room
                if not wait:
                    return
                self._wait()
                continue
            if done < end:
                self._backlog[0] = (image, payload, done)
            else:
                self._backlog.popleft()
                wait = wait and len(self._backlog) > BACKLOG

    def _splice(self, payload: bytes, at: int) -> int | None:
        """Hand ``payload[at:]`` to the pipe as far as it has room: the new offset, or None for
        no room. ``vmsplice`` refused (no such call, not a pipe, not allowed) before any byte
        went in switches the stream to writing, this frame included."""
        assert self._splicer is not None
        try:
            n = self._splicer(self.fd, payload, at)
        except OSError as e:
            if self._handed or e.errno not in REFUSED:
                raise
            self._splicer = None
            return 0
        self._release()
        if n <= 0:
            return None
        self._handed += n
        if at + n == len(payload):
            self._spliced.append((self._handed, payload))
        return at + n

    def _wait(self) -> None:
        """Sleep a moment for ffmpeg to read (interruptible: a signal is handled here); raise
        :class:`BrokenPipeError` once nothing reads the pipe any more, which would otherwise
        never drain."""
        time.sleep(WAIT_S)
        if _reader_gone(self.fd):
            raise BrokenPipeError(errno.EPIPE, "nothing reads the pipe any more")

    def _release(self) -> None:
        """Let go of the spliced frames ffmpeg has read to their end."""
        if not self._spliced:
            return
        read = self._handed - _queued(self.fd)  # this process is the pipe's only writer
        while self._spliced and self._spliced[0][0] <= read:
            self._spliced.popleft()

    def _write_band(self, image: Image.Image, y0: int) -> int | None:
        """Write the next band of rows of ``image`` from row ``y0``: the row after it, or None
        while the pipe has no room for the band."""
        assert self.capacity is not None
        w, h = image.size
        row = BYTES_PER_PIXEL * w
        band = max(1, min(h - y0, self.capacity // row))  # rows: always fit an empty pipe
        if self.capacity - _queued(self.fd) < band * row:
            return None
        with masked():
            _write_rows(image, self.fd, y0, y0 + band)
        return y0 + band


REFUSED = frozenset(getattr(errno, name) for name in
                    ("ENOSYS", "EINVAL", "EBADF", "EPERM", "EOPNOTSUPP", "EACCES")
                    if hasattr(errno, name))
"""``vmsplice`` errors that mean "not here" (rather than "ffmpeg has gone"): write instead."""


class _IoVec(ctypes.Structure):
    _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]


def _vmsplice() -> Splicer | None:
    """``vmsplice`` into a pipe without waiting, or None where there is none (not Linux)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).vmsplice
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.POINTER(_IoVec), ctypes.c_size_t, ctypes.c_uint]
    fn.restype = ctypes.c_ssize_t

    def splice(fd: int, payload: bytes, at: int) -> int:
        # the bytes object's own buffer (c_char_p shares it); it lives while it is referred to
        base = ctypes.cast(ctypes.c_char_p(payload), ctypes.c_void_p).value
        assert base is not None
        iov = _IoVec(base + at, len(payload) - at)
        while True:
            n = int(fn(fd, ctypes.byref(iov), 1, SPLICE_F_NONBLOCK))
            if n >= 0:
                return n
            err = ctypes.get_errno()
            if err == errno.EAGAIN:
                return 0
            if err != errno.EINTR:
                raise OSError(err, os.strerror(err))
    return splice


def _pack(image: Image.Image) -> bytes:
    """``image`` (mode RGB) as :data:`RAWMODE` rows, in one piece (``tobytes`` without its
    join)."""
    image.load()
    w, h = image.size
    encoder = Image._getencoder(image.mode, "raw", (RAWMODE, 0, 1))
    try:
        encoder.setimage(image.im, (0, 0, w, h))
        chunks = []
        while True:
            _, code, data = encoder.encode(max(1, BYTES_PER_PIXEL * w * h))
            chunks.append(data)
            if code:
                break
    finally:
        encoder.cleanup()
    if code < 0:
        raise OSError(f"packing a frame failed (Pillow encoder status {code})")
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def _write_rows(image: Image.Image, fd: int, y0: int, y1: int) -> None:
    """Rows ``y0 <= y < y1`` of ``image`` as :data:`RAWMODE` to ``fd`` (Pillow's raw encoder, as
    ``ImageFile._save`` drives it for a real file)."""
    image.load()
    encoder = Image._getencoder(image.mode, "raw", (RAWMODE, 0, 1))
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


def _reader_gone(fd: int) -> bool:
    """Has the read end of the pipe ``fd`` been closed (``poll`` says POLLERR)?"""
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))


def _queued(fd: int) -> int:
    """Bytes written to the pipe that ffmpeg has not read yet."""
    buf = array.array("i", [0])
    fcntl.ioctl(fd, termios.FIONREAD, buf, True)
    return int(buf[0])
