"""A coach's view: where each real penalty killer deviated from the simulated defence.

Per frame, the real killers seen are optimally matched (Hungarian, Euclidean) to the simulated
defenders; a killer's **deviation** is its distance to the defender it is matched to (NaN when
it is out of view). ``<stem>.deviation.csv`` holds one column per real killer (frame, t, then
the killers' ids); :func:`deviation_table` summarises it per killer (mean, 90th percentile,
worst frame and its time), the rows sorted by the mean, largest first.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from rink_sim.analysis.assignment import assign
from rink_sim.atomic import atomic_open
from rink_sim.sim.scene import Scene
from rink_sim.sim.trace import Trace


def deviations(sim: np.ndarray, real: np.ndarray) -> np.ndarray:
    """sim (K, n, 2), real (K, r, 2) NaN where unseen -> (K, r) matched distance per killer
    (the optimal pairing of each frame, :func:`rink_sim.analysis.assignment.assign`)."""
    return assign(sim, real, real_rows=True).dist


def deviation_csv_rows(frames: np.ndarray, t: np.ndarray, dev: np.ndarray) -> str:
    """The rows of ``<stem>.deviation.csv`` (after its header) of frames ``frames`` at times
    ``t`` with the killers' deviations ``dev`` (K, r); a row depends on its own frame only.

    The frame as an integer, ``t`` to 4 decimals, each deviation to 3 (``%`` formats a float as
    ``format`` does), an empty cell where it is NaN: the cells need no quoting, so a row is
    one ``%`` of a format with ``%.3f`` where a killer is seen and nothing where not. The
    killers seen change only at line changes, so the formats are made once per pattern of
    seen killers; a long power play has ~80 killers' columns and ~5 of them seen a frame."""
    seen = np.isfinite(dev)
    formats: dict[bytes, str] = {}
    lines = []
    for k, row in enumerate(dev.tolist()):
        key = seen[k].tobytes()
        fmt = formats.get(key)
        if fmt is None:
            fmt = formats[key] = "%d,%.4f" + "".join(",%.3f" if s else "," for s in seen[k]) \
                + "\n"
        lines.append(fmt % (int(frames[k]), t[k], *(v for v in row if math.isfinite(v))))
    return "".join(lines)


def write_deviation_csv(path: str | Path, frames: np.ndarray, t: np.ndarray,
                        ids: tuple[str, ...] | list[str], dev: np.ndarray) -> Path:
    """``<stem>.deviation.csv`` of frames ``frames`` at times ``t``, deviations ``dev`` (K, r)
    of the killers ``ids``, atomically."""
    return write_deviation_text(path, ids, deviation_csv_rows(frames, t, dev))


def write_deviation_text(path: str | Path, ids: tuple[str, ...] | list[str], rows: str) -> Path:
    """``<stem>.deviation.csv`` of the killers ``ids`` with its rows already formatted
    (:func:`deviation_csv_rows`), atomically."""
    p = Path(path)
    with atomic_open(p, "w", what="deviation", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerow(["frame", "t", *ids])
        fh.write(rows)
    return p


def deviation_rows(ids: tuple[str, ...] | list[str], t: np.ndarray,
                   dev: np.ndarray) -> list[dict[str, float | str | int]]:
    rows: list[dict[str, float | str | int]] = []
    for j, pid in enumerate(ids):
        d = dev[:, j]
        ok = np.isfinite(d)
        if not ok.any():
            continue
        worst = int(np.nanargmax(d))
        rows.append({"killer": pid, "frames": int(ok.sum()), "mean_m": float(d[ok].mean()),
                     "p90_m": float(np.percentile(d[ok], 90)), "worst_m": float(d[worst]),
                     "worst_t_s": float(t[worst])})
    rows.sort(key=lambda r: -float(r["mean_m"]))
    return rows


def deviation_table(rows: list[dict[str, float | str | int]]) -> str:
    lines = [f"{'killer':<24}{'frames':>7}{'mean m':>8}{'p90 m':>8}{'worst m':>9}{'at s':>8}"]
    for r in rows:
        lines.append(f"{str(r['killer'])[:23]:<24}{r['frames']:>7}{r['mean_m']:>8.2f}"
                     f"{r['p90_m']:>8.2f}{r['worst_m']:>9.2f}{r['worst_t_s']:>8.1f}")
    return "\n".join(lines)


def write_deviation(trace_path: str | Path, scene: Scene | None = None,
                    trace: Trace | None = None
                    ) -> tuple[Path, list[dict[str, float | str | int]]] | None:
    """``<stem>.deviation.csv`` of a run's trace (None when the scene has no real killers);
    ``trace``: that trace already read (:func:`rink_sim.sim.trace.read_trace`)."""
    from rink_sim.analysis.metrics import _frames, _scene_for
    from rink_sim.analysis.metrics_io import metrics_stem
    from rink_sim.sim.trace import read_trace

    tr = trace if trace is not None else read_trace(trace_path)
    scn = scene if scene is not None else _scene_for(tr)
    if scn.defenders_real is None:
        return None
    fr = _frames(tr, scn)
    dev = deviations(fr.defenders, scn.defenders_real[fr.frames])
    stem = metrics_stem(trace_path)
    path = write_deviation_csv(stem.with_name(stem.name + ".deviation.csv"), fr.frames, fr.t,
                               scn.defender_ids, dev)
    return path, deviation_rows(scn.defender_ids, fr.t, dev)
