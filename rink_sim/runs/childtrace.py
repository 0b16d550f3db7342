"""The trace of a headless run, its rows written by the metrics process.

Writing a frame's rows is about an eighth of a long headless run (``repr`` of ~60 floats a
frame, the rows joined), and the metrics process (:mod:`rink_sim.runs.metricproc`) is handed
every frame anyway. :class:`ChildTrace` is the :class:`~rink_sim.sim.trace.TraceWriter` of a
run that has one: this process writes the header into the trace's temporary file and hands
each frame's numbers (:func:`~rink_sim.sim.trace_rows.frame_numbers`) to the child, which appends
the frame's rows to that file as it measures them, with the same functions and so the very
bytes (:func:`~rink_sim.sim.trace_rows.numbers_text`). The file is published (renamed into
place, as every trace is) only once the child has said how many frames it wrote and the file
holds exactly the size it reported.

Nothing is lost when the child fails, whenever that is: the numbers of every frame are kept
here (an ``array`` of float64 each, ~0.6 kB a frame), and this process then drops the child's
rows and writes them all itself; the same bytes, after the one warning the metrics process
gives. The child opens the file without creating it, so a run that fails and removes its
temporary file never finds it written again.
"""

from __future__ import annotations

import os
from typing import Any

from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.trace import TraceWriter
from rink_sim.sim.trace_rows import FrameNumbers, frame_numbers


class ChildTrace(TraceWriter):
    """A :class:`TraceWriter` whose rows the metrics process ``proc`` writes (see the module
    doc); it writes them itself as soon as the child has failed."""

    def __init__(self, path: str | os.PathLike[str], proc: Any) -> None:
        super().__init__(path)
        self._proc = proc
        self._guard(self._fh.flush)  # the header is on disk before the child appends
        self._head = self._fh.tell()
        self._kept: list[FrameNumbers] | None = []  # None: this process writes the rows
        self._ids: tuple[tuple[str, ...], tuple[str, ...]] | None = None

    @property
    def delegated(self) -> bool:
        """Whether the child still writes the rows."""
        return self._kept is not None

    def write(self, fr: TraceFrame) -> None:
        if self._kept is None:
            super().write(fr)
            return
        ids = (tuple(fr.attacker_ids), tuple(fr.defender_ids))
        if self._ids is None:
            self._ids = ids
            if ids[0] != tuple(self._proc.attacker_ids):  # the child writes the scene's
                self._take_over("the trace's attackers are not the scene's")
                super().write(fr)
                return
            if not self._proc.write_trace(self.tmp, ids[1]):
                self._take_over("the metrics process cannot write the trace")
                super().write(fr)
                return
        elif ids != self._ids:  # not a frame of this run's players: no rows for the child
            self._take_over("the trace's frames changed players")
            super().write(fr)
            return
        num = frame_numbers(fr)
        self._kept.append(num)
        self.n_frames += 1
        if not self._proc.send_numbers(num, len(ids[1])):
            self._take_over("the metrics process stopped taking frames")

    def close(self) -> None:
        if self._kept is not None and self._ids is None:  # no frame: nothing was handed over
            self._kept = None
        if self._kept is not None:
            try:
                done = self._proc.end()
                if done is None or not self._complete(done.frames, done.size):
                    self._take_over("the metrics process did not finish the trace")
            except BaseException as e:  # e.g. a full disk writing the rows here: no file left
                self.abort(e)
                raise
        super().close()

    def _complete(self, frames: int, size: int) -> bool:
        """Does the file hold exactly what the child says it wrote, for every frame?"""
        assert self._kept is not None
        try:
            on_disk = os.fstat(self._fh.fileno()).st_size
        except OSError:
            return False
        if frames == len(self._kept) and size == on_disk and size > self._head:
            return True
        self._proc.abandon(f"the metrics process wrote {frames} of the trace's "
                           f"{len(self._kept)} frames ({size} of {on_disk} bytes)")
        return False

    def _take_over(self, why: str) -> None:
        """Write every row here from now on: the child has failed (and is stopped), or
        answered for other frames (``why``, warned unless the child's failure was). Its rows
        are dropped and the kept frames written again."""
        kept, self._kept = self._kept, None
        if kept is None:
            return
        self._proc.abandon(why)
        self.n_frames = 0
        self._guard(lambda: self._fh.seek(self._head))
        self._guard(self._fh.truncate)
        if kept:
            assert self._ids is not None
            att, dfd = self._ids
            for num in kept:
                self.write_numbers(num, att, dfd)
