"""The metrics of a headless run computed in a second process while it simulates.

A frame's metrics need only that frame (the grid terms, :mod:`rink_sim.analysis.grid_pass`,
most of the cost; the grid-free measures, :mod:`rink_sim.analysis.frame_measures`).
:class:`MetricsProcess` starts a child (:mod:`rink_sim.runs.metricworker`) before the
simulation, which loads its grid kernel (compiled ahead of time, :mod:`rink_sim.aot`, when this
process has it: :func:`~rink_sim.analysis.frame_terms.ahead_of_time`, built on the first run
that needs it) and matplotlib while the defence is built, and hands it
each frame's trace numbers (:func:`~rink_sim.sim.trace_rows.frame_numbers`, read as the trace
file holds them by :func:`numbers_values`, so the child computes what
:func:`rink_sim.analysis.metrics.evaluate` would from the file), :data:`BATCH` to a message.
The frames go through the video's shared-memory feed (:mod:`rink_sim.render.feed`): the
simulation never waits unless the child falls 1024 messages behind. The child measures each
batch as it comes and, for the run's :meth:`MetricsProcess.trace_writer`, writes the trace's
rows too (:mod:`rink_sim.runs.childtrace`); after the run it answers with every metric and the
CSVs' rows
(:class:`~rink_sim.runs.metricanswer.Precomputed`) and, for scenes with real defenders, the
matched chart drawn (PNG and SVG bytes), so only the files are left to write
(:mod:`rink_sim.runs.metricanswer`).

Failures never hang and never change a number: a child that cannot start, dies or fails is
reported in one warning line and the trace's rows and the metrics are written in this process
instead (the same bytes, just later); the caller also discards the child's answer unless it is
for exactly the trace's frames and parameters. With ``measure`` False (a ``--no-metrics``
run) the child only writes the trace's rows. The child runs in its own process group (a
Ctrl-C reaches only this process, which kills it) and is started with
``posix_spawn``/``vfork`` (no ``fork()``).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from controllers.params import Params
from rink_sim.childenv import child_env
from rink_sim.runs.metricanswer import (  # noqa: F401  (the answers, re-exported)
    MatchedChart,
    Precomputed,
    TraceDone,
    chart_for,
    metrics_for,
    write_answer,
)
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.scene import Scene
from rink_sim.sim.trace import TraceWriter
from rink_sim.sim.trace_rows import FrameNumbers, frame_numbers, rows_text

logger = logging.getLogger(__name__)

MIN_FRAMES = 1200
"""Runs of fewer frames evaluate in this process: the child needs ~1 s to start (Python, numpy,
numba and its kernel), about what 1,200 frames take to simulate, so on a shorter run the
simulation would wait for it (finland, 721 frames: 2.45 s with it against 2.2 s without)."""


BATCH = 64
"""Frames handed to the child in one message: one pickle, one wake-up and one system call per
batch rather than per frame; the child is at most this many frames behind at the end."""

TAIL = 8
"""Frames a message once fewer than :data:`BATCH` frames of a run of known length
(``MetricsProcess(frames=...)``) are left to send: the child is then at most this many frames
behind when the simulation ends, not a whole batch (~25 ms less of the run's tail)."""

BEHIND = 2
"""Messages the child may have waiting before this process writes a batch's trace rows itself
(:meth:`MetricsProcess._flush`)."""


def supported() -> bool:
    """Can this platform run the metrics process (POSIX file descriptors passed at spawn)?"""
    return os.name == "posix" and hasattr(os, "set_blocking")


def worthwhile(frames: int) -> bool:
    """Is a metrics process worth starting for a headless run of ``frames`` frames: the
    platform supports it, this process may use two CPUs, and the run is long enough
    (:data:`MIN_FRAMES`)?"""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return supported() and (cpus or 1) >= 2 and frames >= MIN_FRAMES


@contextlib.contextmanager
def blas_threads(limit: int) -> Iterator[None]:
    """At most ``limit`` BLAS threads in this process inside the block, restored after
    (threadpoolctl, which finds every BLAS and OpenMP library the process has loaded).

    While the metrics process has the second core, the simulation's BLAS calls (the density's
    matrix products) must not wait on a second BLAS thread the child keeps from running: with
    two threads the simulation ran ~35 % slower beside the child, with one ~2 % slower than
    alone. The products are the same bits with any number of threads (OpenBLAS splits a matrix
    product by rows and columns of the result, never along the summed axis; the traces are
    compared in the tests and the benchmark). Without threadpoolctl the block runs unchanged."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a declared dependency; a bare install just runs
        yield
        return
    with threadpool_limits(limits=limit, user_api="blas"):
        yield


def trace_numbers(a: Any) -> np.ndarray:
    """``a`` as the trace writes and reads it back: finite floats unchanged (``repr`` round
    trips), -0.0 as 0.0, anything else NaN (an empty cell)."""
    v = np.asarray(a, dtype=float)
    return np.where(np.isfinite(v), v + 0.0, np.nan)


_NO_PUCK = np.full(2, np.nan)


def numbers_values(num: FrameNumbers, attacker_ids: tuple[str, ...], n: int
                   ) -> tuple[int, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What :func:`rink_sim.analysis.metrics._frames` reads back from the trace rows of a
    frame's numbers (:func:`~rink_sim.sim.trace_rows.frame_numbers`, ``n`` defenders):
    ``(holder, t, att, defenders, puck, cent)``, the holder's attacker column or -1, the
    attackers (m, 2; NaN where absent: not written), the defenders (n, 2), the puck row's
    position (NaN without one) and the centroids (n, 2), each as :func:`trace_numbers`."""
    v = np.frombuffer(num.values, dtype=float)
    p = len(num.present)
    if v.size != 1 + 4 * p + 11 * n + (4 if num.puck else 0):
        raise ValueError(f"frame {num.frame}: {v.size} numbers; {p} attackers present, {n} "
                         f"defenders and {'a' if num.puck else 'no'} puck row make "
                         f"{1 + 4 * p + 11 * n + (4 if num.puck else 0)}")
    v = trace_numbers(v)
    att = np.full((len(attacker_ids), 2), np.nan)
    att[list(num.present)] = v[1:1 + 4 * p].reshape(p, 4)[:, :2]
    d = v[1 + 4 * p:1 + 4 * p + 11 * n].reshape(n, 11)
    puck = v[1 + 4 * p + 11 * n:3 + 4 * p + 11 * n] if num.puck else _NO_PUCK
    holder = -1
    if num.holder is not None and num.holder in attacker_ids:
        j = attacker_ids.index(num.holder)
        holder = j if j in num.present else -1
    return holder, float(v[0]), att, d[:, 0:2].copy(), puck.copy(), d[:, 8:10].copy()


class MetricsProcess:
    """Context manager: a child computing the grid terms of the frames :meth:`send` hands it.

    Enter it before the run, :meth:`send` every frame, then :meth:`finish` for its
    :class:`Precomputed` (None when it failed: the caller evaluates in-process) and
    :meth:`chart`. Leaving the block kills the child if it still runs.
    """

    WORKER = "rink_sim.runs.metricworker"
    """The child's module (``python -m``)."""

    def __init__(self, scene: Scene, params: Params, measure: bool = True,
                 frames: int | None = None) -> None:
        self.scene = scene
        self.measure = measure
        """False: the child only writes the trace's rows (a ``--no-metrics`` run)"""
        self.frames = frames
        """The run's frames, when known: its last ones go :data:`TAIL` to a message"""
        # the parameters as the sidecar will hold them (JSON), which evaluate reads back
        self.params = json.loads(json.dumps(params.to_dict()))
        self.attacker_ids = tuple(scene.attacker_ids)
        self.failed: str | None = None
        self._feed: Any = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: Any = None
        self._batch: list[tuple[FrameNumbers, int]] = []
        self._sent: list[int] = []
        self._trace_ids: tuple[str, ...] | None = None
        """the trace's defenders once the child writes its rows (:meth:`write_trace`)"""
        self._ended = False  # the stream is ended (end)

    @property
    def sent(self) -> np.ndarray:
        """The frames handed to the child so far, in order."""
        return np.array(self._sent, dtype=int)

    @property
    def pid(self) -> int | None:
        """The child's process id while it runs."""
        return self._proc.pid if self._proc is not None else None

    def __enter__(self) -> MetricsProcess:
        from rink_sim.render.feed import FrameFeed

        try:
            chart = self.scene.defenders_real is not None
            setup = pickle.dumps({"scene": self.scene, "params": self.params, "chart": chart,
                                  "measure": self.measure}, protocol=pickle.HIGHEST_PROTOCOL)
            self._feed = feed = FrameFeed(capacity=max(16 << 20, 4 * len(setup)))
            self._log = tempfile.TemporaryFile()
            words = [w for w, on in (("measure", self.measure),
                                     ("chart", self.measure and chart)) if on]
            # what the child imports before its set-up comes (a --no-metrics run draws no chart)
            self._proc = subprocess.Popen(
                [sys.executable, "-P", "-m", self.WORKER,
                 *(str(fd) for fd in feed.child_fds), *words],
                pass_fds=feed.child_fds, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=self._log, close_fds=True, process_group=0,
                env=child_env())  # one BLAS thread: the simulation has the other core
            feed.spawned()
            feed.send(setup)
            if self.measure:  # while the child reads the scene: its grid kernel, compiled ahead
                from rink_sim.analysis.frame_terms import ahead_of_time  # of time

                feed.send_object(("kernel", ahead_of_time()))
        except Exception as e:  # no child: the metrics run here after the run
            self._fail(f"cannot start the metrics process: {e}")
        except BaseException:
            self._stop()
            raise
        return self

    def send(self, fr: TraceFrame) -> None:
        """Hand one frame to the child (nothing once it has failed)."""
        if self.failed is not None:
            return
        if fr.attacker_ids != self.attacker_ids:
            self._fail("a frame's attackers are not the scene's")
            return
        self.send_numbers(frame_numbers(fr), len(fr.defender_ids))

    def send_numbers(self, num: FrameNumbers, n: int) -> bool:
        """Hand the child one frame's trace numbers (``n`` defenders); False once it has
        failed."""
        if self.failed is not None:
            return False
        self._batch.append((num, n))
        self._sent.append(num.frame)
        size = BATCH
        if self.frames is not None and self.frames - len(self._sent) < BATCH:
            size = TAIL
        return len(self._batch) < size or self._flush()

    def trace_writer(self, path: Path) -> TraceWriter:
        """The run's trace writer: the child writes the rows while it measures them
        (:class:`~rink_sim.runs.childtrace.ChildTrace`), unless it has failed already."""
        if self.failed is not None:
            return TraceWriter(path)
        from rink_sim.runs.childtrace import ChildTrace

        return ChildTrace(path, self)

    def write_trace(self, tmp: Path, defender_ids: tuple[str, ...]) -> bool:
        """Ask the child to append the rows of every frame it is handed from now on to the
        trace's temporary file ``tmp`` (it never creates it); False once it has failed."""
        if self.failed is not None or not self._flush():
            return False
        from rink_sim.render.feed import FeedClosed

        try:
            self._feed.send_object(("trace", str(tmp), tuple(defender_ids)))
        except FeedClosed:
            self._fail(self._died())
            return False
        self._trace_ids = tuple(defender_ids)
        return True

    def _flush(self) -> bool:
        """Hand the frames gathered to the child in one message; False when it has gone.

        When the child writes the trace and is :data:`BEHIND` messages or more behind, this
        process writes the batch's rows itself (the same functions) and hands the text over
        with the numbers, for the child to append in its place: the two processes share the
        formatting so that neither waits for the other at the end."""
        from rink_sim.render.feed import FeedClosed

        batch, self._batch = self._batch, []
        if not batch:
            return True
        try:
            text = None
            if self._trace_ids is not None and self._feed.backlog() >= BEHIND:
                att, dfd = self.attacker_ids, self._trace_ids
                text = "".join([rows_text(num, att, dfd) for num, _ in batch])
            self._feed.send_object(("frames", batch, text))
        except FeedClosed:
            self._fail(self._died())
            return False
        return True

    def end(self) -> TraceDone | None:
        """End the stream (once): the child has every frame. Returns the child's
        :class:`TraceDone` when it writes the trace (None when it failed, or writes none)."""
        if self.failed is not None or self._ended:
            return None
        from rink_sim.render.feed import FeedClosed

        if not self._flush():
            return None
        try:
            self._feed.end()
        except FeedClosed:
            self._fail(self._died())
            return None
        self._ended = True
        if self._trace_ids is None:
            return None
        got = self._answer()
        if isinstance(got, TraceDone):
            return got
        if self.failed is None:
            self._fail("the metrics process did not say what it wrote of the trace")
        return None

    def finish(self) -> Precomputed | None:
        """End the stream (unless :meth:`end` did) and wait for the child's metrics; None (and
        :attr:`failed` says why, in a warning) when there are none."""
        if self.failed is not None:
            return None
        self.end()
        if self.failed is not None or not self.measure:
            return None
        got = self._answer()
        return got if isinstance(got, Precomputed) else None

    def chart(self) -> MatchedChart | None:
        """The matched chart the child draws after the grid terms (None without real
        defenders or when it failed); waits for the child to exit."""
        if self.failed is not None or self._proc is None:
            return None
        got = self._answer() if self.scene.defenders_real is not None else None
        if self._proc is not None and self._proc.wait() != 0:
            self._fail(self._died())
            return None
        return got if isinstance(got, MatchedChart) else None

    def _answer(self) -> Any:
        """The child's next pickled answer on its stdout (None, failed, at its end)."""
        assert self._proc is not None and self._proc.stdout is not None
        try:
            return pickle.load(self._proc.stdout)
        except EOFError:
            self._fail(self._died())
        except Exception as e:
            self._fail(f"the metrics process answered unreadably: {e}")
        return None

    def _died(self) -> str:
        from rink_sim.render.feed import child_ended

        assert self._proc is not None
        code, said = child_ended(self._proc, self._log)
        return f"the metrics process failed (exit status {code}){': ' + said if said else ''}"

    def abandon(self, why: str) -> None:
        """Stop the child, unless it has failed already, and leave everything to this process
        (one warning saying ``why``)."""
        if self.failed is None:
            self._fail(why)

    def _fail(self, why: str) -> None:
        self.failed = why
        logger.warning("%s; %s in this process", why,
                       "computing the metrics" if self.measure else "writing the trace")
        self._stop()

    def _stop(self) -> None:
        from rink_sim.render.feed import stop_child

        proc, feed, log = self._proc, self._feed, self._log
        self._proc = self._feed = self._log = None
        stop_child(proc, feed, log)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop()
