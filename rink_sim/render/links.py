"""Coaching marks of the review video: short player labels, the real-to-simulated links, placement.

* :func:`short_label` turns a scene id into what fits on a player's disc: the jersey number of
  ``"FIN-23"``, ``"t4"`` for the 4th id without a jersey (``"USA-track306"``), the id itself when
  it is already short (``"D1"``).
* :func:`match_pairs` pairs each recorded penalty killer with a simulated defender by the optimal
  assignment (Hungarian method, as ``rink_sim.analysis.measures.matched_distance`` does), so the
  video links exactly the pairs whose mean distance the metrics report.
* :func:`place_labels` puts the distance labels of those links where they overlap neither a player
  nor another label (greedy, worst pair first), or drops a label that has no free spot.

Pure numpy / scipy, no drawing.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_JERSEY = re.compile(r"^[A-Za-z]{2,4}-(\d{1,3})$")
SHORT = 3
"""Ids of at most this many characters are drawn as they are."""


def short_labels(ids: Sequence[str]) -> dict[str, str]:
    """Disc labels of ``ids`` (one team's ids in scene order): jersey, short id or ``t<k>``.

    ``t<k>`` numbers the ids without a jersey in the order given, from 1, so the same id gets
    the same label in every frame of a run.
    """
    out: dict[str, str] = {}
    k = 0
    for pid in ids:
        out[pid] = short_label(pid)
        if out[pid] == "":
            k += 1
            out[pid] = f"t{k}"
    return out


def short_label(pid: str) -> str:
    """The jersey of ``"FIN-23"`` (``"23"``), a short id unchanged, else ``""`` (no short form)."""
    m = _JERSEY.match(pid)
    if m:
        return m.group(1)
    return pid if len(pid) <= SHORT else ""


@dataclass(frozen=True)
class Link:
    """Simulated defender ``sim`` matched to recorded killer ``real``, ``distance`` [m] apart."""

    sim: int
    real: int
    distance: float


def match_pairs(simulated: np.ndarray, real: np.ndarray) -> list[Link]:
    """The optimal assignment between the finite rows of ``simulated`` (n, 2) and ``real``
    (n_r, 2), minimising the summed distance; indices refer to the input rows.

    With unequal counts the larger side keeps unmatched rows. The mean of the distances equals
    ``matched_distance(simulated, real)`` of the metrics when every simulated row is finite.
    """
    s = np.asarray(simulated, float).reshape(-1, 2)
    r = np.asarray(real, float).reshape(-1, 2)
    si = np.flatnonzero(np.all(np.isfinite(s), axis=1))
    ri = np.flatnonzero(np.all(np.isfinite(r), axis=1))
    if len(si) == 0 or len(ri) == 0:
        return []
    from scipy.optimize import linear_sum_assignment  # scipy.optimize takes ~0.3 s to import

    diff = s[si][:, None, :] - r[ri][None, :, :]
    cost = np.hypot(diff[..., 0], diff[..., 1])
    rows, cols = linear_sum_assignment(cost)
    return [Link(int(si[a]), int(ri[b]), float(cost[a, b])) for a, b in zip(rows, cols,
                                                                         strict=True)]


Box = tuple[float, float, float, float]
"""An axis-aligned pixel box ``(x0, y0, x1, y1)``."""


def overlaps(a: Box, b: Box) -> bool:
    """Do the open boxes ``a`` and ``b`` intersect?"""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


FRACTIONS = (0.5, 0.35, 0.65, 0.22, 0.78)
"""Where along a link its label may sit (0 = the simulated defender, 1 = the killer)."""


def place_labels(segments: Sequence[tuple[np.ndarray, np.ndarray]],
                 sizes: Sequence[tuple[float, float]], obstacles: Sequence[Box],
                 area: Box) -> list[Box | None]:
    """A box of ``sizes[k]`` (w, h) for each segment's label, or None where none fits.

    Candidates lie on the segment (at :data:`FRACTIONS` of its length) and beside it (shifted by
    the label's height along the normal); a box is taken when it lies in ``area`` and overlaps no
    obstacle (the players' discs) and no label placed before it. Segments are served in the order
    given (put the most important first).
    """
    placed: list[Box] = []
    out: list[Box | None] = []
    for (a, b), (w, h) in zip(segments, sizes, strict=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        v = b - a
        n = np.array([-v[1], v[0]])
        norm = float(np.hypot(*n))
        n = n / norm if norm > 1e-9 else np.array([0.0, 1.0])
        choice: Box | None = None
        for f in FRACTIONS:
            for off in (0.0, 0.9 * h + 0.5 * w * abs(n[0]), -(0.9 * h + 0.5 * w * abs(n[0]))):
                cx, cy = a + f * v + off * n
                box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                if not (area[0] <= box[0] and box[2] <= area[2] and area[1] <= box[1]
                        and box[3] <= area[3]):
                    continue
                if any(overlaps(box, o) for o in obstacles) or \
                        any(overlaps(box, p) for p in placed):
                    continue
                choice = box
                break
            if choice is not None:
                break
        if choice is not None:
            placed.append(choice)
        out.append(choice)
    return out
