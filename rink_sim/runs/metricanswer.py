"""The metrics process's answers (:mod:`rink_sim.runs.metricproc`) and their use.

The child (:mod:`rink_sim.runs.metricworker`) answers with :class:`TraceDone` when it wrote the
trace's rows, :class:`Precomputed` (every metric of the frames it was handed) and, for scenes
with real defenders, :class:`MatchedChart`. The
parent uses an answer only when it is for exactly the run's frames and parameters
(:func:`metrics_for`, :func:`chart_for`) and writes the files from it
(:func:`write_answer`); otherwise it evaluates the trace itself, to the same bytes.
"""

from __future__ import annotations

import contextlib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.params import Params
from rink_sim.sim.scene import Scene

logger = logging.getLogger("rink_sim.runs.metricproc")
"""The metrics process's logger: its warnings are the process's."""


@dataclass(frozen=True)
class TraceDone:
    """The child's first answer when it wrote the trace's rows (:mod:`rink_sim.runs.childtrace`):
    how many frames it appended to the trace's temporary file, and the file's size after them
    [bytes]."""

    frames: int
    size: int


@dataclass(frozen=True)
class Precomputed:
    """The child's first answer: the grid terms and the parameters it used (as the sidecar
    holds them), and every other metric of the frames it was handed
    (:mod:`rink_sim.analysis.frame_measures`): the per-frame columns, the summary (the
    sidecar's facing share still NaN) and the per-attacker figures, the metrics CSV's rows and,
    for scenes with real defenders, the deviation CSV's rows and table rows."""

    grid: Any  # rink_sim.analysis.grid_pass.GridSeries
    params: dict[str, Any]
    per_frame: dict[str, np.ndarray]
    summary: dict[str, float]
    per_attacker: dict[str, dict[str, float]]
    csv_rows: str
    deviation: tuple[str, list[dict[str, Any]]] | None


@dataclass(frozen=True)
class MatchedChart:
    """The child's second answer, for scenes with real defenders: the chart (format -> bytes)
    and the times and matched distances it was drawn from."""

    t: np.ndarray
    matched: np.ndarray
    chart: dict[str, bytes] | None


def metrics_for(pre: Precomputed | None, sent: np.ndarray, trace: Path, scene: Scene,
                meta: dict[str, Any] | None) -> Any:
    """The :class:`~rink_sim.analysis.metrics.Metrics` of trace ``trace`` (its sidecar
    ``meta``) from the child's answer ``pre``, when that is for exactly the frames handed to it
    (``sent``, in the trace's order: strictly increasing) and the sidecar's parameters, else
    None: what :func:`rink_sim.analysis.metrics.evaluate` computes from the file."""
    from rink_sim.analysis.metrics import Metrics, _facing_share

    if pre is None:
        return None
    frames = pre.grid.frames
    if (pre.params != (meta or {}).get("params") or len(sent) == 0
            or not np.array_equal(frames, sent) or np.any(np.diff(sent) <= 0)
            or not np.array_equal(pre.per_frame["frame"], frames.astype(float))):
        logger.warning("the metrics process evaluated other frames or parameters than the "
                       "trace's; computing the metrics in this process")
        return None
    summary = dict(pre.summary)
    summary["facing_play_share"] = _facing_share(meta)
    defence = str(((meta or {}).get("defence") or {}).get("name", "paper"))
    return Metrics(Path(trace), scene.name, Params.from_dict(pre.params).p, summary,
                   pre.per_frame, pre.per_attacker, defence)


def write_answer(metrics: Any, pre: Precomputed, proc: Any, trace: Path,
                 scene: Scene) -> tuple[list[Path], tuple[Path, list[dict[str, Any]]] | None]:
    """Write the metrics files of trace ``trace`` from the child's answer ``pre`` (``metrics``:
    :func:`metrics_for`'s): the deviation CSV while the child draws the matched chart, then the
    metrics JSON and CSV and the chart (:func:`rink_sim.analysis.metrics_io.write_metrics`;
    drawn here if the child's is not the one of ``metrics``). Returns the paths written in
    :func:`write_metrics`' order and the deviation CSV's, and the deviation's (path, table rows)
    (None without real defenders). A failure (a full disk, Ctrl-C) leaves none of them."""
    from rink_sim.analysis.deviation import write_deviation_text
    from rink_sim.analysis.metrics_io import metrics_stem, write_metrics

    stem = metrics_stem(trace)
    deviation = None
    if pre.deviation is not None:
        rows, table = pre.deviation
        path = write_deviation_text(stem.with_name(stem.name + ".deviation.csv"),
                                    scene.defender_ids, rows)
        deviation = (path, table)
    try:
        written = write_metrics(metrics, stem, chart_for(proc.chart(), metrics), pre.csv_rows)
    except BaseException:  # all of the metrics files or none
        if deviation is not None:
            with contextlib.suppress(OSError):
                deviation[0].unlink()
        raise
    return written + ([deviation[0]] if deviation is not None else []), deviation


def chart_for(drawn: MatchedChart | None, metrics: Any) -> dict[str, bytes] | None:
    """The chart ``drawn`` when it was drawn from exactly ``metrics``' times and matched
    distances (:class:`rink_sim.analysis.metrics.Metrics`), else None (the caller draws it)."""
    if drawn is None or drawn.chart is None:
        return None
    same = (np.array_equal(drawn.t, metrics.per_frame["t"])
            and np.array_equal(drawn.matched, metrics.per_frame["matched_distance"],
                               equal_nan=True))
    return drawn.chart if same else None


