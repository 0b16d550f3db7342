"""Starting the drawing process (:mod:`rink_sim.render.drawworker`), early if wanted.

A drawing process spends ~0.8 s of CPU loading numpy, Pillow, numba and its kernels before it
can draw a frame, and until then the run's video waits: the simulation runs ahead only as far
as the feed holds frames. ``run`` therefore starts it first thing (:func:`start_early`),
before loading the scene and building the defence, and hands it to
:class:`~rink_sim.render.drawproc.DrawProcess` once the video's size is known; the child loads
meanwhile and waits for its set-up. ffmpeg starts later, with the video's size, reading the pipe
whose write end the child was given at its start.

This module imports only the standard library (and :mod:`rink_sim.render.feed`, which does
too), so starting the child costs the run next to nothing.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from typing import Any

from rink_sim.childenv import child_env
from rink_sim.render.feed import FrameFeed, stop_child


def supported() -> bool:
    """Can this platform run the drawing process (POSIX file descriptors passed at spawn)?"""
    return os.name == "posix" and hasattr(os, "set_blocking")


def spawn(feed: FrameFeed, video_fd: int, log: Any) -> subprocess.Popen[bytes]:
    """Start the drawing process on ``feed``'s child ends and ``video_fd`` (the write end of
    ffmpeg's stdin), its stderr into ``log``; closes this process's copies of the feed's child
    ends. Raises OSError when it cannot start."""
    fds = (*feed.child_fds, video_fd)
    proc = subprocess.Popen(
        # -P and child_env: this very rink_sim, whatever folder the run started in
        # (rink_sim.childenv); one BLAS thread, as the drawing calls none
        [sys.executable, "-P", "-m", "rink_sim.render.drawworker", *(str(fd) for fd in fds)],
        pass_fds=fds, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log,
        close_fds=True, process_group=0, env=child_env())
    feed.spawned()
    return proc


class DrawChild:
    """A drawing process started before its video (:func:`start_early`), waiting for its
    set-up: its feed, its process, its stderr log and the read end of the pipe it writes the
    frames into (for ffmpeg's stdin). Until a :class:`~rink_sim.render.drawproc.DrawProcess`
    adopts it, :meth:`close` kills it and closes everything."""

    def __init__(self) -> None:
        self.feed: FrameFeed | None = None
        self.proc: subprocess.Popen[bytes] | None = None
        self.log: Any = None
        self._video_r: int | None = None
        try:
            self.feed = FrameFeed()
            self.log = tempfile.TemporaryFile()
            self._video_r, video_w = os.pipe()
            try:
                self.proc = spawn(self.feed, video_w, self.log)
            finally:
                os.close(video_w)  # the child's end only: ffmpeg sees the end when it closes
        except BaseException:
            self.close()
            raise

    def take_video_input(self) -> int:
        """The read end of the frames' pipe, for ffmpeg's stdin; the caller owns it now."""
        if self._video_r is None:
            raise RuntimeError("the drawing process's video pipe was taken already")
        fd, self._video_r = self._video_r, None
        return fd

    def adopt(self) -> tuple[FrameFeed, subprocess.Popen[bytes], Any]:
        """The feed, the process and the log, whose owner the caller becomes."""
        if self.feed is None or self.proc is None:
            raise RuntimeError("the drawing process was adopted or closed already")
        taken = (self.feed, self.proc, self.log)
        self.feed = self.proc = self.log = None
        return taken

    def close(self) -> None:
        """Kill the child if nobody adopted it, and close what is still held."""
        proc, feed, log = self.proc, self.feed, self.log
        self.proc = self.feed = self.log = None
        stop_child(proc, feed, log)
        if self._video_r is not None:
            with contextlib.suppress(OSError):
                os.close(self._video_r)
            self._video_r = None


@contextlib.contextmanager
def start_early(wanted: bool) -> Iterator[DrawChild | None]:
    """A :class:`DrawChild` started now when ``wanted`` and the platform allows (None
    otherwise, or when it cannot start: the run then starts its drawing process itself, and
    says why if that fails too); killed on leaving unless adopted."""
    child = None
    if wanted and supported():
        with contextlib.suppress(OSError):
            child = DrawChild()
    try:
        yield child
    finally:
        if child is not None:
            child.close()
