"""Batches: every scene × defence × parameter setting, headless, one summary row per run.

``python -m rink_sim batch SCENES… [--defence D…] [--params FILE…] [--p …] --out DIR`` builds one
task per combination (the scene and the parameters travel inside the task,
:mod:`rink_sim.runs.tasks`), runs them through the task engine (:mod:`rink_sim.dist.engine`: this
process, a local Dask cluster or a remote one) and writes ``DIR/batch.csv`` (one row per run:
scene, defence, parameters file, p, every metric of
:attr:`rink_sim.analysis.metrics.Metrics.summary`) and ``DIR/batch.png``/``.svg`` (the key metrics
as grouped bars per scene). Rows come in the order of the combinations (scenes outermost),
whatever order the runs finish in; a run that fails is named and left out while the others
complete.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rink_sim.analysis.charts import Panel, Series, save_chart
from rink_sim.atomic import atomic_open
from rink_sim.defences import DefenceSpec, defence_names
from rink_sim.dist.engine import Engine, Task, TaskFailure, run_tasks
from rink_sim.errors import ConfigError
from rink_sim.runs.sweep import TABLE_COLUMNS
from rink_sim.runs.tasks import simulate_and_evaluate, write_files
from rink_sim.sim.scene import Scene
from rink_sim.sim.settings import Settings

KEY_COLUMNS: tuple[str, ...] = ("scene", "defence", "params", "p")
"""The columns that say which run a row is, before the metrics."""

PLOTTED_BATCH: tuple[tuple[str, str, str], ...] = (
    ("marking_distance", "distance to the nearest defender", "distance [m]"),
    ("house_protection", "house φ-mass within 2 m of a defender", "share [0-1]"),
    ("goal_side", "attackers with a defender goal-side", "share [0-1]"),
    ("lane_block_rate", "in-house lanes blocked", "share [0-1]"),
)
"""(summary key, panel title, y label) of :func:`plot_batch`."""


@dataclass(frozen=True)
class BatchRow:
    scene: str
    defence: str
    params: str
    p: float
    summary: dict[str, float]

    @property
    def label(self) -> str:
        extra = f" {self.params}" if self.params else ""
        return f"{self.scene} {self.defence}{extra} p={self.p:g}"


@dataclass(frozen=True)
class BatchResult:
    rows: list[BatchRow]
    failures: list[TaskFailure] = field(default_factory=list)
    wall_seconds: float = 0.0
    engine: str = ""


def batch(scenes: Sequence[Scene], defences: Sequence[str] = ("paper",),
          settings: Sequence[tuple[str, Settings]] = (("", Settings()),),
          ps: Sequence[float] | None = None, duration: float | None = None,
          engine: Engine | None = None, keep: Path | None = None, model: str | None = None,
          progress: bool = True) -> BatchResult:
    """Run every scene × defence × parameter set (× p, when ``ps`` is given; else each set's p).

    ``settings`` are ``(label, Settings)`` pairs (label: the parameters file's name, empty for
    the defaults). ``keep`` is a folder for every run's trace, sidecar and metrics files
    (``<scene>_<defence>[_<label>]_p<p>.*``).
    """
    if not scenes:
        raise ConfigError("batch: give at least one scene")
    for what, items in (("scene", [s.file_stem for s in scenes]), ("--defence", list(defences)),
                        ("--params file", [lab for lab, _ in settings])):
        dup = sorted({s for s in items if items.count(s) > 1})
        if dup:
            raise ConfigError(f"batch: {what} {dup[0]!r} is given twice; give each once")
    unknown = sorted(set(defences) - set(defence_names()))
    if unknown:
        raise ConfigError(f"batch: --defence {unknown[0]!r} is not a defence; allowed: "
                          f"{', '.join(defence_names())}")
    values = [float(p) for p in ps] if ps else None
    for p in values or []:
        if not (math.isfinite(p) and p > 0):
            raise ConfigError(f"batch: every --p must be a finite number > 0, got {p}")
    if values and len({f"{p:g}" for p in values}) != len(values):
        raise ConfigError("batch: a --p value is given twice (equal to 6 significant digits)")
    if keep is not None and not keep.is_dir():
        raise ConfigError(f"batch: {str(keep)!r} is not an existing folder")
    combos = [(scene, d, lab, st, p) for scene in scenes for d in defences
              for lab, st in settings for p in (values or [st.params.p])]
    tasks = []
    for scene, d, lab, st, p in combos:
        stem = "_".join(x for x in (scene.file_stem, d, lab, f"p{p:g}") if x)
        tasks.append(Task(f"{scene.file_stem} {d}{' ' + lab if lab else ''} p={p:g}",
                          simulate_and_evaluate,
                          (scene, replace(st.params, p=p), duration, stem, keep is not None,
                           DefenceSpec(d, {"model": model} if model and d == "calibrated" else {},
                                       world_fixed=st.physics_keys),
                           st.world)))
    eng = engine if engine is not None else Engine()
    start = time.perf_counter()
    done = run_tasks(tasks, eng, label="batch", progress=progress)
    wall = time.perf_counter() - start
    rows = []
    for (scene, d, lab, _, p), rec in zip(combos, done.results, strict=True):
        if rec is None:
            continue
        rows.append(BatchRow(scene.file_stem, d, lab, p, rec.summary))
        if keep is not None:
            write_files(rec, keep)
    return BatchResult(rows, done.failures, wall, eng.describe())


def metric_keys(rows: Sequence[BatchRow]) -> list[str]:
    return list(dict.fromkeys(k for r in rows for k in r.summary))


def write_batch_csv(rows: Sequence[BatchRow], path: str | os.PathLike[str]) -> Path:
    """One row per run: :data:`KEY_COLUMNS`, then every metric (empty = undefined)."""
    keys = metric_keys(rows)
    with atomic_open(path, "w", what="batch table", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow([*KEY_COLUMNS, *keys])
        for r in rows:
            w.writerow([r.scene, r.defence, r.params, repr(r.p)]
                       + [repr(float(r.summary[k])) if math.isfinite(r.summary.get(k, math.nan))
                          else "" for k in keys])
    return Path(path)


def _fmt(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.4g}"


def format_batch_table(rows: Sequence[BatchRow], title: str = "") -> str:
    """The runs against the key metrics as an aligned text table."""
    cols = [c for c in TABLE_COLUMNS if any(math.isfinite(r.summary.get(c[0], math.nan))
                                            for r in rows)]
    names = [f"{r.scene}" for r in rows]
    wn = max([len(n) for n in names] + [5])
    widths = [max(len(h), 8) for _, h in cols]
    lines = [title] if title else []
    wp = max([len(r.params) for r in rows] + [6])
    lines.append(f"{'#':>3}  {'scene':<{wn}}  {'defence':<8}{'params':<{wp}}{'p':>6}"
                 + "".join(f"  {h:>{w}}" for (_, h), w in zip(cols, widths, strict=True)))
    for i, (r, n) in enumerate(zip(rows, names, strict=True), start=1):
        lines.append(f"{i:>3}  {n:<{wn}}  {r.defence:<8}{r.params:<{wp}}{r.p:>6g}"
                     + "".join(f"  {_fmt(r.summary.get(k, math.nan)):>{w}}"
                               for (k, _), w in zip(cols, widths, strict=True)))
    return "\n".join(lines)


def plot_batch(rows: Sequence[BatchRow], path: str | os.PathLike[str], title: str = ""
               ) -> list[Path]:
    """Grouped bars: one panel per metric of :data:`PLOTTED_BATCH`, one group per scene, one bar
    per defence / parameters / p; PNG and SVG at ``path``. Returns the paths."""
    scenes = list(dict.fromkeys(r.scene for r in rows))
    runs = list(dict.fromkeys(_run_label(r) for r in rows))
    value = {(r.scene, _run_label(r)): r.summary for r in rows}
    shown = short_names(scenes)
    panels = [Panel(head, "scene", unit, kind="bar",
                    series=[Series(run, shown,
                                   np.asarray([value.get((sc, run), {}).get(key, math.nan)
                                               for sc in scenes], float)) for run in runs])
              for key, head, unit in PLOTTED_BATCH]
    return save_chart(panels, path, columns=2, title=title or None, legend="figure")


def short_names(names: Sequence[str]) -> list[str]:
    """``names`` without the words all of them start with (``bdc-2022-02-08-roc-...`` and
    ``bdc-2022-02-12-...`` lose ``bdc-2022-02-``), so that bar labels stay readable; names that
    would become equal, or empty, are kept whole."""
    if len(names) < 2:
        return list(names)
    cut = len(os.path.commonprefix(list(names)))
    cut = max((names[0].rfind(sep, 0, cut) + 1 for sep in "-_ ."), default=0)
    out = [n[cut:] for n in names]
    return out if all(out) and len(set(out)) == len(out) else list(names)


def _run_label(r: BatchRow) -> str:
    return " ".join(x for x in (r.defence, r.params, f"p={r.p:g}") if x)
