"""Frames from the simulating process to the drawing process: a ring of shared memory.

The simulation must never wait for the drawing (it is 3-4x faster), nor may a second thread
compete for its GIL, so the frames do not go through a pipe that could fill up. The parent
pickles each frame into a ring buffer of shared memory (a ``memfd``, else an unlinked temporary
file, mapped by both processes) and writes its place, 16 bytes, into a control pipe; the child
reads the place, unpickles the frame (a copy) and answers one byte on an acknowledgement pipe,
which frees that part of the ring. The parent only waits when the ring is full, that is when
the drawing is :data:`RING_BYTES` (or :data:`MAX_IN_FLIGHT` frames) behind.

Neither pipe can fill: at most :data:`MAX_IN_FLIGHT` frames are in flight, so the control pipe
holds at most that many 16-byte places and the acknowledgement pipe that many bytes, far below
a pipe's 64 KiB. A child that dies closes its end of the acknowledgement pipe: the parent's next
read sees the end of the file and raises :class:`FeedClosed` instead of waiting for ever; a
parent that dies closes the control pipe, and the child's read ends.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import pickle
import select
import struct
import sys
import tempfile
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

RING_BYTES = 128 << 20
"""Size of the ring [bytes]: ~360 frames of finland (a 300x300 float32 density each)."""

MAX_IN_FLIGHT = 1024
"""Most frames sent and not yet taken by the child."""

_PLACE = struct.Struct("<QQ")  # offset, length; length 0 ends the stream


class FeedClosed(Exception):
    """The other process has gone (its end of a pipe is closed)."""


def _shared_fd(size: int) -> int:
    """A file descriptor of ``size`` bytes of memory both processes can map (no path left)."""
    create = getattr(os, "memfd_create", None)
    if create is not None:
        with contextlib.suppress(OSError):
            fd = int(create("rink_sim-frames", getattr(os, "MFD_CLOEXEC", 0)))
            os.ftruncate(fd, size)
            return fd
    with tempfile.TemporaryFile() as f:  # unlinked at once: nothing left behind
        fd = os.dup(f.fileno())
    os.ftruncate(fd, size)
    return fd


class FrameFeed:
    """The parent's end: :meth:`send` pickled frames, :meth:`end` the stream.

    :attr:`child_fds` are the child's ends (the ring, the control pipe's read end, the
    acknowledgement pipe's write end), to pass to it at spawn; :meth:`spawned` closes the
    parent's copies of them.
    """

    def __init__(self, capacity: int = RING_BYTES) -> None:
        self.capacity = capacity
        self._fds: list[int] = []
        try:
            self.ring_fd = self._keep(_shared_fd(capacity))
            self.ring = mmap.mmap(self.ring_fd, capacity)
            self.ctrl_r, self.ctrl_w = (self._keep(fd) for fd in os.pipe())
            self.ack_r, self.ack_w = (self._keep(fd) for fd in os.pipe())
        except BaseException:
            self.close()
            raise
        os.set_blocking(self.ack_r, False)
        self._flight: deque[tuple[int, int]] = deque()  # (offset, length), oldest first
        self._head = 0
        self.sent = 0
        self.taken = 0

    def _keep(self, fd: int) -> int:
        self._fds.append(fd)
        return fd

    @property
    def child_fds(self) -> tuple[int, int, int]:
        return (self.ring_fd, self.ctrl_r, self.ack_w)

    def spawned(self) -> None:
        """Close the parent's copies of the child's ends (so the child's death is seen)."""
        for fd in (self.ctrl_r, self.ack_w):
            self._close_fd(fd)

    def send(self, payload: bytes) -> None:
        """Copy ``payload`` into the ring and tell the child where it is; waits only while the
        ring is full. Raises :class:`FeedClosed` when the child has gone."""
        n = len(payload)
        if not 0 < n <= self.capacity // 2:
            raise ValueError(f"a frame of {n} bytes; the drawing process takes 1 to "
                             f"{self.capacity // 2} bytes per frame")
        self._collect(wait=False)
        while (offset := self._place(n)) is None:
            self._collect(wait=True)
        self.ring[offset:offset + n] = payload
        self._say(offset, n)
        self._flight.append((offset, n))
        self._head = offset + n
        self.sent += 1

    def send_object(self, obj: Any) -> None:
        """:meth:`send` ``obj`` pickled."""
        self.send(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))

    def end(self) -> None:
        """Tell the child there are no more frames."""
        self._say(0, 0)

    def _say(self, offset: int, n: int) -> None:
        try:
            os.write(self.ctrl_w, _PLACE.pack(offset, n))  # 16 bytes into a pipe with room
        except BrokenPipeError as e:
            raise FeedClosed("the drawing process has gone") from e

    def _place(self, n: int) -> int | None:
        """Where ``n`` bytes fit in the ring now, or None."""
        if not self._flight:
            return 0
        if len(self._flight) >= MAX_IN_FLIGHT:
            return None
        tail, head = self._flight[0][0], self._head
        if head > tail:  # in use: [tail, head); free: [head, capacity) and [0, tail)
            if head + n <= self.capacity:
                return head
            return 0 if n <= tail else None
        return head if head + n <= tail else None  # wrapped: free [head, tail)

    def backlog(self) -> int:
        """Messages sent that the child has not taken yet (its acknowledgements read now).
        Raises :class:`FeedClosed` when the child has gone."""
        self._collect(wait=False)
        return len(self._flight)

    def _collect(self, wait: bool) -> None:
        """Free what the child has taken; with ``wait``, wait until it takes something."""
        if wait:
            select.select([self.ack_r], [], [])  # a signal interrupts this (KeyboardInterrupt)
        try:
            got = os.read(self.ack_r, MAX_IN_FLIGHT + 1)
        except BlockingIOError:
            return
        if not got:
            raise FeedClosed("the drawing process has gone")
        for _ in range(min(len(got), len(self._flight))):
            self._flight.popleft()
        self.taken += len(got)

    def _close_fd(self, fd: int) -> None:
        if fd in self._fds:
            self._fds.remove(fd)
            with contextlib.suppress(OSError):
                os.close(fd)

    def close(self) -> None:
        ring = getattr(self, "ring", None)
        if ring is not None:
            with contextlib.suppress(BufferError, ValueError):
                ring.close()
        for fd in list(self._fds):
            self._close_fd(fd)


CHILD_ERROR = 1
"""A feed's child's exit status on an error (one line on its stderr)."""
CHILD_ORPHAN = 3
"""A feed's child's exit status when the parent went away without ending the stream."""


def child_status(body: Callable[[], int]) -> int:
    """A feed's child's exit status from its work ``body`` (its own status): :data:`CHILD_ORPHAN`
    when the feed closed under it, :data:`CHILD_ERROR` on any other error, which it writes as one
    line on stderr for the parent's message (:func:`child_ended`)."""
    try:
        return body()
    except FeedClosed:
        return CHILD_ORPHAN
    except Exception as e:
        detail = " ".join(str(e).split())[:300]
        sys.stderr.write(f"{type(e).__name__}: {detail}\n")
        return CHILD_ERROR


def child_ended(proc: Any, log: Any) -> tuple[int, str]:
    """A feed's child that has gone or failed: its exit status (waiting up to 10 s, then
    killing one gone quiet without exiting) and the last line it wrote to its stderr ``log`` (a
    temporary binary file; "" when there is none)."""
    import subprocess

    try:
        code = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    said = ""
    with contextlib.suppress(OSError, ValueError):
        log.seek(0)
        lines = log.read()[-2000:].decode("utf-8", "replace").strip().splitlines()
        said = lines[-1].strip() if lines else ""
    return code, said


def stop_child(proc: Any, feed: FrameFeed | None, log: Any) -> None:
    """Kill a feed's child process (a ``subprocess.Popen``, None when gone) if it still runs, reap
    it and close its stdout pipe, the feed and the child's log file; every step tolerates what
    is closed already (the drawing and the metrics processes stop their children with it)."""
    if proc is not None:
        with contextlib.suppress(OSError):
            proc.kill()
        with contextlib.suppress(OSError):
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
    if feed is not None:
        feed.close()
    if log is not None:
        with contextlib.suppress(OSError):
            log.close()


def read_feed(ring_fd: int, ctrl_r: int, ack_w: int) -> Iterator[Any]:
    """The child's end: each object the parent sent (:meth:`FrameFeed.send_object`), unpickled
    (a copy: its place in the ring is freed at once). Ends at the parent's end marker; raises
    :class:`FeedClosed` if the parent goes without one."""
    size = os.fstat(ring_fd).st_size
    ring = mmap.mmap(ring_fd, size)
    view = memoryview(ring)
    try:
        while True:
            place = _read_exact(ctrl_r, _PLACE.size)
            offset, n = _PLACE.unpack(place)
            if n == 0:
                return
            with view[offset:offset + n] as payload:
                obj = pickle.loads(payload)
            os.write(ack_w, b"\x01")
            yield obj
    finally:
        view.release()
        with contextlib.suppress(BufferError):
            ring.close()


def _read_exact(fd: int, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        got = os.read(fd, n - len(buf))
        if not got:
            raise FeedClosed("the simulating process has gone")
        buf += got
    return buf
