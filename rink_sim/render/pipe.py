"""Writing frames into ffmpeg's stdin from the drawing thread, without a thread.

A frame goes to ffmpeg as yuv420p (:mod:`rink_sim.render.yuv`): converted here from where Pillow
keeps the drawn image, by a compiled pass (~0.7 ms for 1280x720 against swscale's ~2.3 ms inside
ffmpeg), into one of a few reused buffers, 1.5 bytes a pixel instead of RGB's 4. x264 takes the
planes as they come, so ffmpeg only encodes.

On Linux a frame's buffer is handed to the pipe with ``vmsplice(2)``: the pipe takes references
to those pages instead of a copy, and ffmpeg's read copies them out, so the kernel's copy of
every frame into pipe pages is gone. A buffer is reused only once ffmpeg has read past it (the
bytes handed over less the pipe's fill level, ``FIONREAD``): pages the pipe still refers to are
never written, and :meth:`FramePipe.flush` waits for the pipe to be empty. Where ``vmsplice`` is
missing or refused, the buffer is written (``os.write``). Either way ffmpeg reads the very same
bytes, and the writes happen on the calling thread: where one process simulates and draws, no
second Python thread competes for the GIL -- a feeder thread did, and every hand-over of the GIL
stalled the simulation's next pymunk call by a scheduler time slice on a busy machine. The
drawing process, which simulates nothing, calls it from a thread of its own
(:class:`rink_sim.render.drawworker.FrameWriter`).

The writes never block: a frame goes in as far as the pipe has room (``SPLICE_F_NONBLOCK``, or a
write of at most the room the fill level leaves). What does not fit yet waits in a backlog of at
most :data:`BACKLOG` frames that the next frames' calls keep draining, so drawing and encoding
overlap as they did with a feeder thread's queue. Only a full backlog (ffmpeg behind by that
many frames) or the final flush waits, in short sleeps that a signal interrupts (and that end
with :class:`BrokenPipeError` once nothing reads the pipe). Python's ``os.write`` resumes itself
after a signal whose handler returns, so a Ctrl-C is delivered within one write however slow
ffmpeg is. Where the pipe's size or fill level cannot be read (not Linux), each frame is written
by Python's file object, which waits as long as ffmpeg does.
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

import numpy as np
from PIL import Image

from rink_sim.render import yuv

try:
    import fcntl
    import termios
except ImportError:  # not on POSIX
    fcntl = None  # type: ignore[assignment]
    termios = None  # type: ignore[assignment]

PIPE_BYTES = 1 << 20
"""The pipe to ffmpeg is grown to this where allowed (Linux's limit for a process without
privileges): a 1280x720 frame (1.4 MB) then goes through in two calls instead of 22."""

BACKLOG = 4
"""Frames that may wait for room in the pipe before drawing waits for ffmpeg."""

WAIT_S = 0.0005
"""How long the writer sleeps while the pipe has no room for the next band [s]."""

SPLICE_F_NONBLOCK = 2
"""``vmsplice`` flag (linux/splice.h): do not wait for room in the pipe."""

Splicer = Callable[[int, np.ndarray, int], int]
"""``(fd, payload, offset)`` -> bytes of ``payload[offset:]`` the pipe took (0: no room)."""


class FramePipe:
    """The write end of the pipe to ffmpeg (``stream``, a binary file object), taking RGB images
    and writing them as yuv420p (:data:`rink_sim.render.yuv.PIX_FMT`).

    ``splice``: hand frames over with ``vmsplice`` where the platform allows (None: where it
    does; False: never, each frame written). ``jit``: convert with the compiled pass where numba
    is there (False: numpy's, the same bytes).
    """

    def __init__(self, stream: IO[bytes], splice: bool | None = None, jit: bool = True) -> None:
        self.stream = stream
        self.fd = stream.fileno()
        self.capacity = _grow(self.fd)
        self._splicer = _vmsplice() if splice is not False and self.capacity is not None \
            else None
        self._jit = jit  # the compiled pass is loaded at the first frame (a drawing
        # process loads it while it sets up; the process that starts ffmpeg may never draw)
        # (a frame's buffer, the next byte of it to go in)
        self._backlog: deque[tuple[np.ndarray, int]] = deque()
        # (bytes handed over when its last byte went in, a spliced frame's buffer)
        self._spliced: deque[tuple[int, np.ndarray]] = deque()
        self._free: list[np.ndarray] = []  # buffers no frame in flight uses
        self._handed = 0  # bytes spliced so far

    @property
    def splicing(self) -> bool:
        """Do frames go in with ``vmsplice`` (until it is refused)?"""
        return self._splicer is not None

    def write_image(self, image: Image.Image) -> None:
        """Convert ``image`` (mode RGB, even size) to yuv420p and write what fits; wait for
        ffmpeg only when :data:`BACKLOG` frames are already waiting."""
        payload = yuv.i420(image, self._buffer(yuv.frame_bytes(image.size)),
                           yuv.kernel() if self._jit else None)
        if self.capacity is None:  # no fill level to wait on: Python's own write
            self.stream.write(payload.data)
            self._free.append(payload)
            return
        self._backlog.append((payload, 0))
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

    def _buffer(self, n: int) -> np.ndarray:
        """A buffer of ``n`` bytes no frame in flight uses (a released one, else a new one)."""
        while self._free:
            buf = self._free.pop()
            if buf.size == n:
                return buf
        return np.empty(n, dtype=np.uint8)

    def _drain(self, wait: bool) -> None:
        """Write the oldest frames while the pipe has room; with ``wait``, until the oldest
        frame is through."""
        while self._backlog:
            payload, at = self._backlog[0]
            spliced = self._splicer is not None
            done = self._splice(payload, at) if spliced else self._write(payload, at)
            if done is None:  # no room
                if not wait:
                    return
                self._wait()
                continue
            if done < payload.size:
                self._backlog[0] = (payload, done)
            else:
                self._backlog.popleft()
                if not spliced:  # written: the pipe holds a copy (a spliced one waits in
                    self._free.append(payload)  # _spliced until ffmpeg has read it)
                wait = wait and len(self._backlog) > BACKLOG

    def _splice(self, payload: np.ndarray, at: int) -> int | None:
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
            return at
        self._release()
        if n <= 0:
            return None
        self._handed += n
        if at + n == payload.size:
            self._spliced.append((self._handed, payload))
        return at + n

    def _write(self, payload: np.ndarray, at: int) -> int | None:
        """Write ``payload[at:]`` as far as the pipe has room: the new offset, or None while it
        has none."""
        assert self.capacity is not None
        room = self.capacity - _queued(self.fd)
        if room <= 0:
            return None
        return at + os.write(self.fd, payload.data[at:at + room])

    def _wait(self) -> None:
        """Sleep a moment for ffmpeg to read (interruptible: a signal is handled here); raise
        :class:`BrokenPipeError` once nothing reads the pipe any more, which would otherwise
        never drain."""
        time.sleep(WAIT_S)
        if _reader_gone(self.fd):
            raise BrokenPipeError(errno.EPIPE, "nothing reads the pipe any more")

    def _release(self) -> None:
        """Let go of the spliced frames ffmpeg has read to their end: their buffers are free."""
        if not self._spliced:
            return
        read = self._handed - _queued(self.fd)  # this process is the pipe's only writer
        while self._spliced and self._spliced[0][0] <= read:
            self._free.append(self._spliced.popleft()[1])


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

    def splice(fd: int, payload: np.ndarray, at: int) -> int:
        # the buffer's own memory; it lives while it is referred to
        iov = _IoVec(payload.ctypes.data + at, payload.size - at)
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
