"""The metrics' outputs: JSON summary, per-frame CSV, matched-distance chart, printed table."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from rink_sim.analysis.charts import FORMATS, Panel, Series, chart_paths, save_chart
from rink_sim.analysis.measures import GOAL_SIDE_RADIUS, HOUSE_RADIUS, LANE_RADIUS
from rink_sim.analysis.metrics import PER_FRAME_COLUMNS, Metrics, evaluate
from rink_sim.atomic import atomic_open
from rink_sim.sim.scene import Scene
from rink_sim.sim.trace import Trace, read_trace


# ---------------------------------------------------------------- outputs
def metrics_stem(trace_path: str | Path) -> Path:
    """``renders/finland.trace.csv`` -> ``renders/finland`` (the metrics files' common stem)."""
    p = Path(trace_path)
    name = p.name
    for suffix in (".csv", ".trace"):
        name = name[: -len(suffix)] if name.endswith(suffix) else name
    return p.with_name(name)


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def metrics_csv_rows(per_frame: dict[str, np.ndarray]) -> str:
    """The rows of ``<stem>.metrics.csv`` (after its header) of the per-frame columns
    ``per_frame`` (:data:`PER_FRAME_COLUMNS`); a row depends on its own frame only, so the rows
    of consecutive blocks of frames joined are the rows of all of them."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = [per_frame[c] for c in PER_FRAME_COLUMNS]
    for row in zip(*cols, strict=True):
        w.writerow([_cell(c, v) for c, v in zip(PER_FRAME_COLUMNS, row, strict=True)])
    return buf.getvalue()


def write_metrics(metrics: Metrics, stem: str | Path,
                  chart: dict[str, bytes] | None = None, csv_rows: str | None = None
                  ) -> list[Path]:
    """Write ``<stem>.metrics.json`` (summary, per attacker, definitions), ``<stem>.metrics.csv``
    (per frame, :data:`PER_FRAME_COLUMNS`) and, when real defenders were matched,
    ``<stem>.matched.png`` and ``<stem>.matched.svg`` (:func:`plot_matched`; ``chart``: those
    files already drawn, format -> bytes, e.g. by the metrics process; ``csv_rows``: the
    CSV's rows already formatted, :func:`metrics_csv_rows`); each atomically.
    Returns the paths written."""
    stem = Path(stem)
    js, cs, png = (stem.with_name(stem.name + s) for s in (".metrics.json", ".metrics.csv",
                                                             ".matched.png"))
    doc: dict[str, Any] = {
        "format": "rink_sim.metrics/1",
        "trace": str(metrics.trace_path),
        "scene": metrics.scene_name,
        "defence": metrics.defence,
        "p": metrics.p,
        "radii_m": {"house_protection": HOUSE_RADIUS, "lane_blocking": LANE_RADIUS,
                    "goal_side": GOAL_SIDE_RADIUS},
        "summary": {k: _num(v) for k, v in metrics.summary.items()},
        "per_attacker": {a: {k: _num(v) for k, v in d.items()}
                         for a, d in metrics.per_attacker.items()},
    }
    with atomic_open(js, "w", what="metrics", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=2, sort_keys=True, allow_nan=False)
        fh.write("\n")
    with atomic_open(cs, "w", what="metrics", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerow(PER_FRAME_COLUMNS)
        fh.write(csv_rows if csv_rows is not None else metrics_csv_rows(metrics.per_frame))
    written = [js, cs]
    if chart is not None:
        for dest, fmt in zip(chart_paths(png, FORMATS), FORMATS, strict=True):
            with atomic_open(dest, "wb", what="chart") as fh:
                fh.write(chart[fmt])
            written.append(dest)
    elif np.any(np.isfinite(metrics.per_frame["matched_distance"])):
        written += plot_matched(metrics, png)
    return written


def plot_matched(metrics: Metrics, path: str | Path) -> list[Path]:
    """The matched distance between simulated and real defenders per frame, and its mean over the
    run as a dashed line, against time; PNG and SVG at ``path`` (see
    :func:`rink_sim.analysis.charts.save_chart`). Returns the paths written."""
    panel = matched_panel(metrics.per_frame["t"], metrics.per_frame["matched_distance"],
                          metrics.scene_name, metrics.p)
    return [] if panel is None else save_chart(panel, path)


def matched_panel(t: np.ndarray, matched: np.ndarray, scene_name: str, p: float) -> Panel | None:
    """:func:`plot_matched`'s panel of the per-frame times and matched distances; None when no
    frame has one."""
    t = np.asarray(t, float)
    md = np.asarray(matched, float)
    ok = np.isfinite(md)
    if not np.any(ok):
        return None
    mean = float(np.mean(md[ok]))
    span = t[np.isfinite(t)]
    return Panel(f"{scene_name}: simulated vs real defenders (p = {p:g})",
                 "time [s]", "matched distance [m]",
                 series=[Series("per frame (mean over matched pairs)", t, md),
                         Series(f"mean over the run: {mean:.2f} m",
                                [span.min(), span.max()], [mean, mean], linestyle="dashed")])


def _cell(column: str, v: float) -> str:
    if not math.isfinite(v):
        return ""
    if column in ("frame", "in_house_receivers", "lanes_blocked", "defenders_in_house"):
        return str(int(v))
    return repr(float(v))


SUMMARY_LABELS: tuple[tuple[str, str, str], ...] = (
    ("coverage_cost_mean", "coverage cost J, mean (eq. 3)", "m^2"),
    ("coverage_cost_final", "coverage cost J, last frame", "m^2"),
    ("house_protection", f"house phi-mass within {HOUSE_RADIUS:g} m of a defender", "share"),
    ("lane_block_rate", f"in-house lanes within {LANE_RADIUS:g} m of a defender", "share"),
    ("lane_block_all", "lane frames with every in-house lane blocked", "share"),
    ("lane_frames", "frames with a holder and an in-house receiver", "frames"),
    ("goal_side", f"attackers with a defender goal-side ({GOAL_SIDE_RADIUS:g} m)", "share"),
    ("marking_distance", "marking distance (nearest defender)", "m"),
    ("marking_distance_half", "marking distance, attackers in the defensive half", "m"),
    ("defenders_in_house", "defenders in the house, mean", "count"),
    ("matched_distance", "simulated vs real defenders, matched", "m"),
    ("centroid_check_m", "self-check: |centroid - trace cent|, max", "m"),
)
"""(summary key, label, unit) in the order :func:`format_table` prints them."""


def _fmt(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"


def format_table(metrics: Metrics) -> str:
    """The summary and the per-attacker figures as a plain aligned text table."""
    s = metrics.summary
    head = (f"metrics of {metrics.trace_path.name} (scene {metrics.scene_name}, defence "
            f"{metrics.defence}, p = {metrics.p:g}, {int(s['frames'])} frames, "
            f"{s['duration_s']:.1f} s)")
    rows = [(label, _fmt(s[key]), unit) for key, label, unit in SUMMARY_LABELS if key in s]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [head] + [f"  {a:<{w0}}  {b:>{w1}}  {c}" for a, b, c in rows]
    lines.append("")
    wa = max([8, *(len(a) for a in metrics.per_attacker)])
    lines.append(f"  {'attacker':<{wa}}  {'frames':>6}  {'marking [m]':>11}  {'goal-side':>9}"
                 f"  {'lane blocked':>12}")
    for a, d in metrics.per_attacker.items():
        lines.append(f"  {a:<{wa}}  {int(d['frames_present']):>6}  "
                     f"{_fmt(d['marking_distance']):>11}  {_fmt(d['goal_side']):>9}  "
                     f"{_fmt(d['lane_blocked']):>12}")
    return "\n".join(lines)


def evaluate_and_write(trace_path: str | Path, scene: Scene | None = None,
                       trace: Trace | None = None) -> tuple[Metrics, list[Path]]:
    """:func:`evaluate_trace`, then :func:`write_metrics` beside the trace; ``trace``: that
    trace already read (:func:`rink_sim.sim.trace.read_trace`), so it is not read again."""
    tr = trace if trace is not None else read_trace(trace_path)
    m = evaluate(tr, scene)
    return m, write_metrics(m, metrics_stem(trace_path))
