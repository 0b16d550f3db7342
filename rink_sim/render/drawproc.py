"""Drawing a run's video in a second process while this one simulates.

Drawing a frame costs 2-4x what simulating it does, and ffmpeg's encoding as much again, all of
it in series with the simulation in one process. :class:`DrawProcess` moves the drawing to a
child process (:mod:`rink_sim.render.drawworker`) that writes the frames straight into the
stdin of the ffmpeg this process started (:class:`~rink_sim.render.video.Mp4Writer`, which keeps
the temporary file, the rename and what ffmpeg said). The frames travel through shared memory
(:mod:`rink_sim.render.feed`), so the simulation does not wait for the drawing and can go on to
the metrics while the video is finished. The pixels are the very same: the same renderer draws
the same frames, only elsewhere.

The child is started with ``posix_spawn``/``vfork`` (no ``fork()``: the parent's BLAS threads
stay untouched) and in its own process group, so a Ctrl-C reaches only this process, which kills
the child. Failures never hang and never leave a file: a child that dies or fails closes its
pipes, the next :meth:`DrawProcess.send` (or :meth:`~DrawProcess.finish`) raises an
:class:`~rink_sim.errors.OutputError` saying so (with the child's one-line error, or ffmpeg's),
and the writer's block then removes the temporary MP4.
"""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any

from rink_sim.errors import OutputError
from rink_sim.render.drawspawn import DrawChild, spawn, supported
from rink_sim.render.drawworker import FFMPEG_STOPPED
from rink_sim.render.feed import CHILD_ERROR, FeedClosed, FrameFeed, child_ended, stop_child
from rink_sim.render.heat import heat_cells
from rink_sim.render.video import Mp4Writer
from rink_sim.sim.frames import TraceFrame

__all__ = ["DrawProcess", "supported"]

class DrawProcess:
    """Context manager: a child process drawing frames into ``writer``'s ffmpeg.

    ``renderer`` holds the keyword arguments of :class:`~rink_sim.render.renderer.Renderer`
    (picklable: the rink, the options, the density geometry...), ``size`` the frame size
    ``writer`` was opened with, ``fps`` the scene's frame rate (the trails' length), and
    ``snapshot`` an optional ``(frame index, temporary PNG path)`` the child writes that frame
    to; ``child`` a drawing process started early
    (:class:`~rink_sim.render.drawspawn.DrawChild`, ``writer`` reading its pipe), else one is
    started here. Enter it inside ``writer``'s block; :meth:`send` every frame, then :meth:`end` and
    :meth:`finish` (leaving the block without :meth:`finish` kills the child).
    """

    def __init__(self, writer: Mp4Writer, renderer: dict[str, Any], size: tuple[int, int],
                 fps: float, snapshot: tuple[int, Path] | None = None,
                 child: DrawChild | None = None) -> None:
        self.writer = writer
        self.setup = {"renderer": renderer, "size": tuple(size), "fps": float(fps),
                      "snapshot": None if snapshot is None
                      else (snapshot[0], str(Path(snapshot[1]).absolute()))}
        options = renderer.get("options")
        self._heatmap = bool(getattr(options, "heatmap", True))
        self._where = f"video {str(writer.path)!r}"
        self._feed: FrameFeed | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: Any = None
        self._ended = False
        self._child = child
        self.finished = False

    def __enter__(self) -> DrawProcess:
        try:
            if self._child is not None:  # started early, loading or waiting for its set-up
                self._feed, self._proc, self._log = self._child.adopt()
            else:
                self._feed = FrameFeed()
                self._log = tempfile.TemporaryFile()
                self._proc = spawn(self._feed, self.writer.input_fd(), self._log)
                self.writer.release_input()  # the child's end is ffmpeg's only writer now
            self.send(self.setup)
        except OSError as e:
            self._stop()
            raise OutputError(f"{self._where}: cannot start the drawing process: "
                              f"{e.strerror or e}") from e
        except BaseException:
            self._stop()
            raise
        return self

    @property
    def frames_sent(self) -> int:
        return max(0, self._feed.sent - 1) if self._feed is not None else 0

    def send(self, obj: Any) -> None:
        """Hand one frame (any picklable object for the set-up) to the child. A frame's φ goes
        as its :func:`~rink_sim.render.heat.heat_cells`, worked out here: the drawing (the run's
        critical path) is spared that step, and a frame of finland is ~90 kB instead of ~360 kB
        to copy."""
        assert self._feed is not None
        if isinstance(obj, TraceFrame) and obj.phi is not None:
            cells = heat_cells(obj.phi) if self._heatmap else None
            obj = (dataclasses.replace(obj, phi=None), cells)
        try:
            self._feed.send_object(obj)
        except FeedClosed:
            raise self._failure() from None

    def end(self) -> None:
        """No more frames: the child finishes drawing, closes ffmpeg's stdin and exits."""
        assert self._feed is not None
        if not self._ended:
            self._ended = True
            try:
                self._feed.end()
            except FeedClosed:
                raise self._failure() from None

    def finish(self) -> int:
        """Wait for the child to have written every frame; the number of frames. Raises
        :class:`OutputError` when it failed."""
        self.end()
        assert self._proc is not None
        if self._proc.wait() != 0:
            raise self._failure()
        self.finished = True
        self.writer.frames_written = self.frames_sent
        return self.frames_sent

    def _failure(self) -> OutputError:
        """The error to raise for a child that has gone or failed (waits for it to end)."""
        assert self._proc is not None and self._feed is not None
        code, said = child_ended(self._proc, self._log)
        done = f"after taking {max(0, self._feed.taken - 1)} of {self.frames_sent} frames"
        if code < 0:  # the first cause: ffmpeg may have stopped because of it
            name = signal.Signals(-code).name if -code in signal.valid_signals() else -code
            return OutputError(f"{self._where}: the drawing process died ({name}) {done}")
        ffmpeg = self.writer.ffmpeg_failed()
        # the child's own error comes first: ffmpeg then fails too, on the frame left unfinished
        own = code == CHILD_ERROR and FFMPEG_STOPPED not in said
        if ffmpeg and not own:
            return OutputError(f"{self._where}: ffmpeg failed {done}: {ffmpeg}")
        return OutputError(f"{self._where}: the drawing process failed {done} (exit status "
                           f"{code}){': ' + said if said else ''}")

    def _stop(self) -> None:
        """Kill the child (if it still runs) and close everything."""
        proc, feed, log = self._proc, self._feed, self._log
        self._proc = self._feed = self._log = None
        stop_child(proc, feed, log)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop()
        if exc_type is None and not self.finished:
            raise OutputError(f"{self._where}: the drawing process was not finished")
