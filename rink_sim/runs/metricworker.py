"""The metrics process: ``python -m rink_sim.runs.metricworker RING CTRL ACK``.

Started by :class:`rink_sim.runs.metricproc.MetricsProcess`, never by hand. It reads the set-up
(the scene, the parameters as the sidecar holds them, whether to draw the matched chart) and
then one frame after another from the feed (:func:`rink_sim.render.feed.read_feed`), adds each
to a :class:`~rink_sim.analysis.grid_pass.GridPass` (the compiled kernel when numba is there,
numpy's two passes otherwise). At the end of the stream it writes its answers, pickled, to its
standard output (the only thing written there: anything else printed goes to standard error):
the :class:`~rink_sim.runs.metricproc.Precomputed` grid terms at once, then, for scenes with
real defenders, the :class:`~rink_sim.runs.metricproc.MatchedChart` (drawn while the parent
evaluates the rest).

Exit status: 0 with the answer written; 1 on an error, with one line on stderr; 3 when the
parent went away without ending the stream. Ctrl-C is the parent's to handle (it kills this
process); SIGTERM ends it at once.
"""

from __future__ import annotations

import os
import pickle
import sys
from typing import Any, BinaryIO

EXIT_ERROR = 1
EXIT_ORPHAN = 3


def evaluate_feed(ring: int, ctrl: int, ack: int, out: BinaryIO) -> None:
    """The grid terms of every frame of the feed, then (with real defenders) the matched
    chart, each written to ``out`` as soon as it is ready."""
    import numpy as np

    from controllers.density import DensityGrid
    from controllers.params import Params
    from rink_sim.analysis.frame_terms import CoverageFrames, kernel
    from rink_sim.analysis.grid_pass import GridPass, coverage_inputs
    from rink_sim.render.feed import read_feed
    from rink_sim.runs.metricproc import MatchedChart, Precomputed, decode_values

    frames = read_feed(ring, ctrl, ack)
    setup: dict[str, Any] = next(frames)
    scene, prm = setup["scene"], Params.from_dict(setup["params"])
    chart = bool(setup["chart"])
    jit = kernel()  # numba and the cached kernel load now, while the parent simulates
    if chart:
        from rink_sim.analysis.charts import _matplotlib

        _matplotlib()
    geom = scene.rink.density_geometry(prm)
    gp = GridPass(CoverageFrames(DensityGrid(scene.rink.outline, prm, geom), geom), jit)
    vel = np.nan_to_num(scene.attacker_velocities(), nan=0.0)
    ts: list[float] = []
    defenders: list[np.ndarray] = []
    m = len(scene.attacker_ids)
    for frame, holder, n, raw in frames:
        t, att, d, puck, cent = decode_values(raw, m, n)
        gp.add(frame, coverage_inputs(att, holder, d, puck, vel[frame], prm.puck_in_flight),
               cent)
        if chart:
            ts.append(t)
            defenders.append(d)
    grid = gp.result()
    _send(out, Precomputed(grid, setup["params"]))
    if not chart:
        return
    from rink_sim.analysis.assignment import assign
    from rink_sim.analysis.charts import render_chart
    from rink_sim.analysis.metrics_io import matched_panel

    t_all = np.array(ts, float)
    matched = (assign(np.stack(defenders), scene.defenders_real[grid.frames]).matched_mean()
               if ts else np.zeros(0))
    panel = matched_panel(t_all, matched, scene.name, prm.p)
    _send(out, MatchedChart(t_all, matched, render_chart(panel) if panel is not None else None))


def _send(out: BinaryIO, answer: Any) -> None:
    pickle.dump(answer, out, protocol=pickle.HIGHEST_PROTOCOL)
    out.flush()


def main(argv: list[str]) -> int:
    from rink_sim.interrupts import worker_init

    worker_init()
    out = os.dup(1)  # the answer's channel; stray prints go to stderr
    os.dup2(2, 1)
    from rink_sim.render.feed import FeedClosed

    try:
        ring, ctrl, ack = (int(a) for a in argv)
        with os.fdopen(out, "wb") as fh:
            evaluate_feed(ring, ctrl, ack, fh)
        return 0
    except FeedClosed:
        return EXIT_ORPHAN
    except Exception as e:  # one line for the parent's message
        detail = " ".join(str(e).split())[:300]
        sys.stderr.write(f"{type(e).__name__}: {detail}\n")
        return EXIT_ERROR


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
