"""A coach's view of the cross-validation: per power play and per real killer, where the real
killers deviated most from the calibrated defence (held-out rollouts only).

A killer's **deviation** at a frame is its distance to the simulated defender matched to it
(:func:`rink_sim.analysis.deviation.deviations`, the matching of the matched distance); the
frame's matched distance is the mean over the killers seen. :class:`Deviations` collects them
over the windows of each power play: :meth:`Deviations.pp_table` has one row per power play (its
mean, 90th percentile, the killer who deviated most on average and the worst moment),
:meth:`Deviations.rows` one row per power play and killer (written as ``MODEL.cv.deviation.csv``).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rink_sim.analysis.deviation import deviations
from rink_sim.atomic import atomic_open
from rink_sim.sim.scene import Scene

MIN_FRAMES = 30
"""The most deviating killer of a power play is taken among those seen for >= this many frames
(when any is): a killer glimpsed for a few frames says little."""


def window_origin(window: Scene) -> tuple[str, int]:
    """(power play, first frame) of an in-zone window (its name is ``<pp>-w<start>``)."""
    m = re.match(r"^(.*)-w(\d+)$", window.name)
    return (m.group(1), int(m.group(2))) if m else (window.name, 0)


@dataclass
class _Cell:
    values: list[np.ndarray] = field(default_factory=list)
    times: list[np.ndarray] = field(default_factory=list)


@dataclass
class Deviations:
    per: dict[str, dict[str, _Cell]] = field(default_factory=dict)
    """power play -> killer id -> deviations and scene times of the frames it was seen"""
    frames: dict[str, list[np.ndarray]] = field(default_factory=dict)
    """power play -> per-frame matched distances"""

    def add(self, window: Scene, sim: np.ndarray) -> np.ndarray:
        """Add one window's rollout ``sim`` (n_frames, n, 2); returns its per-frame matched
        distance (NaN: no killer seen)."""
        assert window.defenders_real is not None
        pp, start = window_origin(window)
        dev = deviations(sim, window.defenders_real)
        t = (start + np.arange(len(dev))) / window.fps
        seen = np.isfinite(dev)
        n = seen.sum(1)
        md = np.where(n > 0, np.where(seen, dev, 0.0).sum(1) / np.maximum(n, 1), np.nan)
        self.frames.setdefault(pp, []).append(md)
        cells = self.per.setdefault(pp, {})
        for j, pid in enumerate(window.defender_ids):
            ok = seen[:, j]
            if ok.any():
                c = cells.setdefault(pid, _Cell())
                c.values.append(dev[ok, j])
                c.times.append(t[ok])
        return md

    def rows(self) -> list[dict[str, str | int | float]]:
        out: list[dict[str, str | int | float]] = []
        for pp, cells in self.per.items():
            for pid, c in cells.items():
                v, t = np.concatenate(c.values), np.concatenate(c.times)
                w = int(np.argmax(v))
                out.append({"power_play": pp, "killer": pid, "frames": len(v),
                            "mean_m": float(v.mean()), "p90_m": float(np.percentile(v, 90)),
                            "worst_m": float(v[w]), "worst_t_s": float(t[w])})
        out.sort(key=lambda r: (str(r["power_play"]), -float(r["mean_m"])))
        return out

    def pp_table(self) -> str:
        lines = ["| power play | frames | mean m | p90 m | most deviating killer (mean m) | "
                 "worst moment |", "|---|---|---|---|---|---|"]
        rows = self.rows()
        for pp in sorted(self.per):
            md = np.concatenate(self.frames[pp])
            md = md[np.isfinite(md)]
            mine = [r for r in rows if r["power_play"] == pp]
            long = [r for r in mine if int(r["frames"]) >= MIN_FRAMES] or mine
            top = max(long, key=lambda r: float(r["mean_m"]), default=None)
            worst = max(mine, key=lambda r: float(r["worst_m"]), default=None)
            short = short_name(pp)
            tops = f"{_short(top['killer'])} ({float(top['mean_m']):.2f})" if top else "-"
            worsts = (f"{_short(worst['killer'])} {float(worst['worst_m']):.1f} m at "
                      f"{float(worst['worst_t_s']):.1f} s" if worst else "-")
            mean = f"{md.mean():.2f}" if len(md) else "-"
            p90 = f"{np.percentile(md, 90):.2f}" if len(md) else "-"
            lines.append(f"| {short} | {len(md)} | {mean} | {p90} | {tops} | {worsts} |")
        return "\n".join(lines)

    def write_csv(self, path: str | Path) -> Path:
        p = Path(path)
        cols = ["power_play", "killer", "frames", "mean_m", "p90_m", "worst_m", "worst_t_s"]
        with atomic_open(p, "w", what="deviation", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(cols)
            for r in self.rows():
                w.writerow([f"{r[c]:.3f}" if isinstance(r[c], float) else r[c] for c in cols])
        return p


def short_name(name: str) -> str:
    """An imported scene's or game's name without its ``bdc-YYYY-MM-DD-`` prefix (a table's or
    a chart's label)."""
    return re.sub(r"^bdc-\d{4}-\d\d-\d\d-", "", name)


def _short(pid: str | int | float) -> str:
    """A killer's id without the team prefix (``Finland-12`` -> ``12``)."""
    s = str(pid)
    return s.split("-", 1)[1] if "-" in s else s
