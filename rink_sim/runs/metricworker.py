"""The metrics process: ``python -m rink_sim.runs.metricworker RING CTRL ACK [measure] [chart]``.

Started by :class:`rink_sim.runs.metricproc.MetricsProcess`, never by hand. It reads the set-up
(the scene, the parameters as the sidecar holds them, whether to draw the matched chart), when it
measures a ``("kernel", path)`` message (the grid kernel compiled ahead of time, None when the
parent has none), and then one batch of frames after another from the feed
(:func:`rink_sim.render.feed.read_feed`): it adds each frame to a
:class:`~rink_sim.analysis.grid_pass.GridPass` (the kernel: the module compiled ahead of time,
loaded without numba (:mod:`rink_sim.aot`); without it numba's, loaded without scipy
(:mod:`rink_sim.numbastart`); numpy's two passes without numba), measures the batch's grid-free
metrics (:func:`rink_sim.analysis.frame_measures.measure`, the matched distance and the deviations
included) and formats its rows of the metrics and deviation CSVs, so that at the end of the stream
only the summary is left. Told to (a ``("trace", path, defender ids)`` message), it also appends
each frame's trace rows to the parent's temporary trace file (:mod:`rink_sim.runs.childtrace`). It
then writes its answers, pickled, to its standard output (the only thing written there: anything
else printed goes to standard error): the :class:`~rink_sim.runs.metricanswer.TraceDone` of the
trace's rows first, when it wrote them, then the :class:`~rink_sim.runs.metricproc.Precomputed`
metrics, then, for scenes with real defenders, the :class:`~rink_sim.runs.metricproc.MatchedChart`
(drawn while the parent writes the files).

Exit status: 0 with the answer written; 1 on an error, with one line on stderr; 3 when the
parent went away without ending the stream. Ctrl-C is the parent's to handle (it kills this
process); SIGTERM ends it at once.
"""

from __future__ import annotations

import os
import pickle
import sys
from collections.abc import Collection
from typing import Any, BinaryIO

PRELOAD = ("measure", "chart")
"""The words the parent may put after the file descriptors: what the set-up will ask for, so that
this process imports it before the set-up comes (:func:`preload`)."""


def preload(words: Collection[str]) -> None:
    """Import what the set-up will need (``"measure"``: the metrics' modules; ``"chart"``:
    matplotlib) before reading it: the parent meanwhile finds the grid kernel's path (numba,
    :func:`rink_sim.analysis.frame_terms.ahead_of_time`) and builds the defence, which this
    process would otherwise wait for, idle, before its own ~0.5 s of imports."""
    if "measure" in words:
        import controllers.density  # noqa: F401
        import rink_sim.analysis.deviation  # noqa: F401
        import rink_sim.analysis.frame_measures  # noqa: F401
        import rink_sim.analysis.grid_pass  # noqa: F401
        import rink_sim.analysis.metrics_io  # noqa: F401
    if "chart" in words:
        from rink_sim.analysis.charts import import_lean

        import_lean()


def evaluate_feed(ring: int, ctrl: int, ack: int, out: BinaryIO,
                  words: Collection[str] = ()) -> None:
    """Every metric of the frames of the feed, batch after batch as they come, then (with real
    defenders) the matched chart, each written to ``out`` as soon as it is ready; with the
    set-up's ``measure`` False only the trace's rows. ``words``: :func:`preload`'s."""
    from rink_sim import gcstart
    from rink_sim.render.feed import read_feed
    from rink_sim.runs.metricproc import TraceDone

    preload(words)
    batches = read_feed(ring, ctrl, ack)
    setup: dict[str, Any] = next(batches)
    meter = None
    if setup.get("measure", True):
        _, setup["kernel"] = next(batches)  # ("kernel", its path compiled ahead of time or None)
        meter = Meter(setup)
    gcstart.resume()  # set up: collect what the frames allocate (rink_sim.gcstart)
    trace: TraceRows | None = None
    ids = tuple(setup["scene"].attacker_ids)
    for msg in batches:
        if msg[0] == "trace":  # ("trace", temporary file, defender ids)
            trace = TraceRows(msg[1], ids, msg[2])
            continue
        _, batch, text = msg  # ("frames", [(numbers, defenders)...], their rows or None)
        if trace is not None:
            trace.add(batch, text)
        if meter is not None:
            meter.add(batch)
    if trace is not None:  # first: the parent publishes the trace while the rest is computed
        _send(out, TraceDone(*trace.close()))
    if meter is not None:
        meter.answer(out)


class Meter:
    """The metrics of the batches :meth:`add` is handed (the set-up's scene and parameters)."""

    def __init__(self, setup: dict[str, Any]) -> None:
        import numpy as np

        from controllers.density import DensityGrid
        from controllers.params import Params
        from rink_sim.analysis.frame_terms import CoverageFrames, kernel
        from rink_sim.analysis.grid_pass import GridPass
        from rink_sim.numbastart import no_scipy

        self.setup = setup
        self.scene, self.prm = setup["scene"], Params.from_dict(setup["params"])
        self.chart = bool(setup["chart"])
        jit = _ahead(setup.get("kernel"))
        if jit is None:
            with no_scipy():  # numba and the cached kernel load now, while the parent simulates
                jit = kernel()
                if jit is not None:
                    jit.load()
        if self.chart:
            from rink_sim.analysis.charts import import_lean

            import_lean()
        self.geom = geom = self.scene.rink.density_geometry(self.prm)
        self.gp = GridPass(CoverageFrames(DensityGrid(self.scene.rink.outline, self.prm, geom),
                                          geom), jit)
        self.vel = np.nan_to_num(self.scene.attacker_velocities(), nan=0.0)
        self.ids = tuple(self.scene.attacker_ids)
        self.blocks: list[Any] = []
        self.csv_parts: list[str] = []
        self.dev_parts: list[str] = []
        self.devs: list[Any] = []

    def add(self, batch: list[Any]) -> None:
        import numpy as np

        from rink_sim.analysis.deviation import deviation_csv_rows, deviations
        from rink_sim.analysis.frame_measures import measure
        from rink_sim.analysis.grid_pass import coverage_inputs
        from rink_sim.analysis.metrics_io import metrics_csv_rows
        from rink_sim.runs.metricproc import numbers_values

        gp, prm, real = self.gp, self.prm, self.scene.defenders_real
        values = [numbers_values(num, self.ids, n) for num, n in batch]
        frames = np.array([num.frame for num, _ in batch], dtype=int)
        holder = np.array([v[0] for v in values], dtype=np.intp)
        for frame, (h, _, att, d, puck, cent) in zip(frames.tolist(), values, strict=True):
            gp.add(frame, coverage_inputs(att, h, d, puck, self.vel[frame], prm.puck_in_flight),
                   cent)
        t = np.array([v[1] for v in values], float)
        defenders = np.stack([v[3] for v in values])
        block = measure(frames, t, np.stack([v[2] for v in values]), holder, defenders,
                        self.geom, real[frames] if real is not None else None)
        block.out["coverage_cost"][:] = gp.cost[-len(batch):]
        block.out["house_protection"][:] = gp.prot[-len(batch):]
        self.blocks.append(block)
        self.csv_parts.append(metrics_csv_rows(block.out))
        if real is not None:
            dev = deviations(defenders, real[frames])
            self.devs.append(dev)
            self.dev_parts.append(deviation_csv_rows(frames, t, dev))

    def answer(self, out: BinaryIO) -> None:
        """:class:`~rink_sim.runs.metricproc.Precomputed`, then (with real defenders) the
        :class:`~rink_sim.runs.metricproc.MatchedChart`, each sent as soon as it is ready."""
        import math

        import numpy as np

        from rink_sim.analysis.deviation import deviation_rows
        from rink_sim.analysis.frame_measures import join, summarise
        from rink_sim.runs.metricproc import MatchedChart, Precomputed

        if not self.blocks:
            raise ValueError("the stream ended without a frame")
        scene = self.scene
        grid = self.gp.result()
        per_frame, summary, per_attacker = summarise(join(self.blocks), grid, math.nan, self.ids)
        deviation = None
        if scene.defenders_real is not None:
            deviation = ("".join(self.dev_parts),
                         deviation_rows(scene.defender_ids, per_frame["t"],
                                        np.concatenate(self.devs)))
        _send(out, Precomputed(grid, self.setup["params"], per_frame, summary, per_attacker,
                               "".join(self.csv_parts), deviation))
        if not self.chart:
            return
        from rink_sim.analysis.charts import render_chart
        from rink_sim.analysis.metrics_io import matched_panel

        t_all, matched = per_frame["t"], per_frame["matched_distance"]
        panel = matched_panel(t_all, matched, scene.name, self.prm.p)
        _send(out, MatchedChart(t_all, matched,
                                render_chart(panel) if panel is not None else None))


def _ahead(path: str | None) -> Any:
    """The grid kernel compiled ahead of time at ``path`` (:mod:`rink_sim.aot`, no numba), or
    None (none given, or it does not load: numba's kernel then, the same numbers)."""
    if path is None:
        return None
    from rink_sim.analysis import frame_aot

    try:
        return frame_aot.load(path)
    except (ImportError, OSError) as e:
        print(f"the grid kernel compiled ahead of time does not load ({e}); numba's instead",
              file=sys.stderr)
        return None


class TraceRows:
    """The trace's rows appended to the parent's temporary file ``path`` (opened, never
    created: :mod:`rink_sim.runs.childtrace`), batch after batch."""

    def __init__(self, path: str, attacker_ids: tuple[str, ...],
                 defender_ids: tuple[str, ...]) -> None:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
        self.fh = open(fd, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self.ids = (attacker_ids, defender_ids)
        self.frames = 0

    def add(self, batch: list[Any], text: str | None = None) -> None:
        """Append the rows of ``batch``; ``text``: those rows as the parent wrote them."""
        from rink_sim.sim.trace_rows import rows_text

        self.frames += len(batch)
        att, dfd = self.ids
        self.fh.write(text if text is not None
                      else "".join([rows_text(num, att, dfd) for num, _ in batch]))

    def close(self) -> tuple[int, int]:
        """(frames written, the file's size) once every row is on the file."""
        self.fh.flush()
        size = os.fstat(self.fh.fileno()).st_size
        self.fh.close()
        return self.frames, size


def _send(out: BinaryIO, answer: Any) -> None:
    pickle.dump(answer, out, protocol=pickle.HIGHEST_PROTOCOL)
    out.flush()


def main(argv: list[str]) -> int:
    from rink_sim import gcstart
    from rink_sim.interrupts import worker_init

    gcstart.pause()  # until the set-up is done (evaluate_feed)
    worker_init()
    out = os.dup(1)  # the answer's channel; stray prints go to stderr
    os.dup2(2, 1)
    from rink_sim.render.feed import child_status

    def body() -> int:
        ring, ctrl, ack = (int(a) for a in argv[:3])
        words = set(argv[3:])
        if not words <= set(PRELOAD):
            raise ValueError(f"unknown words {sorted(words - set(PRELOAD))}; allowed {PRELOAD}")
        with os.fdopen(out, "wb") as fh:
            evaluate_feed(ring, ctrl, ack, fh, words)
        return 0
    return child_status(body)


if __name__ == "__main__":
    code = main(sys.argv[1:])
    if code == 0:  # every answer is written and flushed: skip the interpreter's teardown
        sys.stderr.flush()  # (numba's and matplotlib's, ~0.1 s the parent would wait for)
        os._exit(0)
    raise SystemExit(code)
