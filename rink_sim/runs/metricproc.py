"""The metrics of a headless run computed in a second process while it simulates.

A frame's metrics need only that frame (the grid terms, :mod:`rink_sim.analysis.grid_pass`,
most of the cost; the grid-free measures, :mod:`rink_sim.analysis.frame_measures`).
:class:`MetricsProcess` starts a child (:mod:`rink_sim.runs.metricworker`) before the
simulation, which loads numba's kernel and matplotlib while the defence is built, and hands it
the frames as the trace will hold them (:func:`frame_values`: the trace's numbers, so the child
computes what :func:`rink_sim.analysis.metrics.evaluate` would from the file), :data:`BATCH` to
a message. The frames go through the video's shared-memory feed (:mod:`rink_sim.render.feed`):
the simulation never waits unless the child falls 1024 messages behind. The child measures each
batch as it comes; after the run it answers with every metric and the CSVs' rows
(:class:`~rink_sim.runs.metricanswer.Precomputed`) and, for scenes with real defenders, the
matched chart drawn (PNG and SVG bytes), so only the files are left to write
(:mod:`rink_sim.runs.metricanswer`).

Failures never hang and never change a number: a child that cannot start, dies or fails is
reported in one warning line and the metrics are computed in this process instead (the same
numbers, just later); the caller also discards the child's answer unless it is for exactly the
trace's frames and parameters. The child runs in its own process group (a Ctrl-C reaches only
this process, which kills it) and is started with ``posix_spawn``/``vfork`` (no ``fork()``).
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
from rink_sim.runs.metricanswer import (  # noqa: F401  (the answers, re-exported)
    MatchedChart,
    Precomputed,
    chart_for,
    metrics_for,
    write_answer,
)
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.scene import Scene

logger = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[2]
"""The folder holding ``rink_sim`` and ``controllers``: first on the child's import path."""


MIN_FRAMES = 1200
"""Runs of fewer frames evaluate in this process: the child needs ~1 s to start (Python, numpy,
numba and its kernel), about what 1,200 frames take to simulate, so on a shorter run the
simulation would wait for it (finland, 721 frames: 2.45 s with it against 2.2 s without)."""


BATCH = 64
"""Frames handed to the child in one message: one pickle, one wake-up and one system call per
batch rather than per frame; the child is at most this many frames behind at the end."""


def supported() -> bool:
    """Can this platform run the metrics process (POSIX file descriptors passed at spawn)?"""
    return os.name == "posix" and hasattr(os, "set_blocking")


def worthwhile(frames: int) -> bool:
    """Is a metrics process worth starting for a headless run of ``frames`` frames: the
    platform supports it, this process may use two CPUs, and the run is long enough
    (:data:`MIN_FRAMES`)?"""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return supported() and (cpus or 1) >= 2 and frames >= MIN_FRAMES


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")  # one core for the child: the simulation has the other
    return env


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


def frame_values(fr: TraceFrame, attacker_ids: tuple[str, ...]
                 ) -> tuple[int, int, int, bytes]:
    """What :func:`rink_sim.analysis.metrics._frames` reads back from ``fr``'s trace rows, as
    ``(frame, holder, n, values)``: the holder's attacker column or -1, the number of defenders
    and the float64 bytes of
    ``t``, the attackers (m, 2; NaN where absent: not written), the defenders (n, 2), the puck
    row's position (NaN without one) and the centroids (n, 2) (:func:`decode_values`)."""
    att = np.asarray(fr.att_pos, dtype=float).reshape(-1, 2)
    d = np.asarray(fr.def_pos, dtype=float).ravel()
    cent = np.asarray(fr.command.cent, dtype=float).ravel()
    present = np.isfinite(att).all(axis=1)
    holder = -1
    if fr.puck_holder is not None and fr.puck_holder in attacker_ids:
        j = attacker_ids.index(fr.puck_holder)
        holder = j if present[j] else -1
    a, b = 1 + att.size, 1 + att.size + d.size
    v = np.empty(b + 2 + cent.size)
    v[0] = fr.t
    v[1:a] = att.ravel()
    v[a:b] = d
    v[b:b + 2] = fr.puck if fr.puck_vel is not None and fr.puck is not None else _NO_PUCK
    v[b + 2:] = cent
    v += 0.0  # as trace_numbers: -0.0 as 0.0, anything not finite NaN
    v[~np.isfinite(v)] = np.nan
    if not present.all():
        v[1:a][~np.repeat(present, 2)] = np.nan
    return int(fr.frame), holder, len(fr.defender_ids), v.tobytes()


def decode_values(raw: bytes, m: int, n: int
                  ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`frame_values`' bytes as ``(t, att, defenders, puck, cent)`` for m attackers and n
    defenders."""
    v = np.frombuffer(raw, dtype=float)
    if v.size != 1 + 2 * m + 4 * n + 2:
        raise ValueError(f"a frame of {v.size} numbers; {m} attackers and {n} defenders make "
                         f"{1 + 2 * m + 4 * n + 2}")
    a, d = 1 + 2 * m, 1 + 2 * m + 2 * n
    return (float(v[0]), v[1:a].reshape(m, 2), v[a:d].reshape(n, 2), v[d:d + 2],
            v[d + 2:].reshape(n, 2))


class MetricsProcess:
    """Context manager: a child computing the grid terms of the frames :meth:`send` hands it.

    Enter it before the run, :meth:`send` every frame, then :meth:`finish` for its
    :class:`Precomputed` (None when it failed: the caller evaluates in-process) and
    :meth:`chart`. Leaving the block kills the child if it still runs.
    """

    WORKER = "rink_sim.runs.metricworker"
    """The child's module (``python -m``)."""

    def __init__(self, scene: Scene, params: Params) -> None:
        self.scene = scene
        # the parameters as the sidecar will hold them (JSON), which evaluate reads back
        self.params = json.loads(json.dumps(params.to_dict()))
        self.attacker_ids = tuple(scene.attacker_ids)
        self.failed: str | None = None
        self._feed: Any = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: Any = None
        self._batch: list[tuple[int, int, int, bytes]] = []
        self._sent: list[int] = []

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
            setup = pickle.dumps({"scene": self.scene, "params": self.params,
                                  "chart": self.scene.defenders_real is not None},
                                 protocol=pickle.HIGHEST_PROTOCOL)
            self._feed = feed = FrameFeed(capacity=max(16 << 20, 4 * len(setup)))
            self._log = tempfile.TemporaryFile()
            self._proc = subprocess.Popen(
                [sys.executable, "-P", "-m", self.WORKER,
                 *(str(fd) for fd in feed.child_fds)],
                pass_fds=feed.child_fds, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=self._log, close_fds=True, process_group=0, env=_child_env())
            feed.spawned()
            feed.send(setup)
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
        self._batch.append(frame_values(fr, self.attacker_ids))
        self._sent.append(int(fr.frame))
        if len(self._batch) >= BATCH:
            self._flush()

    def _flush(self) -> bool:
        """Hand the frames gathered to the child in one message; False when it has gone."""
        from rink_sim.render.feed import FeedClosed

        batch, self._batch = self._batch, []
        if not batch:
            return True
        try:
            self._feed.send_object(batch)
        except FeedClosed:
            self._fail(self._died())
            return False
        return True

    def finish(self) -> Precomputed | None:
        """End the stream and wait for the child's grid terms; None (and :attr:`failed` says
        why, in a warning) when there are none."""
        if self.failed is not None:
            return None
        from rink_sim.render.feed import FeedClosed

        if not self._flush():
            return None
        try:
            self._feed.end()
        except FeedClosed:
            self._fail(self._died())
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

    def _fail(self, why: str) -> None:
        self.failed = why
        logger.warning("%s; computing the metrics in this process", why)
        self._stop()

    def _stop(self) -> None:
        from rink_sim.render.feed import stop_child

        proc, feed, log = self._proc, self._feed, self._log
        self._proc = self._feed = self._log = None
        stop_child(proc, feed, log)

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop()
