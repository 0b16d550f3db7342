"""The grid terms of a run frame by frame: what :func:`rink_sim.analysis.metrics.evaluate` and
the metrics process (:mod:`rink_sim.runs.metricproc`) feed :class:`CoverageFrames` with.

:func:`coverage_inputs` turns one frame of a trace into :meth:`CoverageFrames.frame`'s
arguments; :class:`GridPass` takes frame after frame and gives a :class:`GridSeries` (J and the
house protection per frame, the self-check's largest centroid error), with the compiled kernel
or numpy's two passes: the same numbers either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from rink_sim.analysis.frame_terms import MOMENT_TOL, CoverageFrames, centroid_error


def coverage_inputs(att: np.ndarray, holder: int, defenders: np.ndarray, puck: np.ndarray,
                    vel: np.ndarray, puck_in_flight: bool) -> tuple[Any, ...]:
    """The arguments of :meth:`CoverageFrames.frame` for one frame of a trace: ``att`` (m, 2)
    NaN where absent, ``holder`` its column or -1, ``puck`` (2,) the puck the controller was
    given (NaN: none), ``vel`` (m, 2) the scene's smoothed velocities of the frame (NaN -> 0)."""
    present = np.flatnonzero(np.all(np.isfinite(att), axis=1))
    h_idx = int(np.searchsorted(present, holder)) if holder >= 0 else None
    flight = puck if h_idx is None and np.isfinite(puck[0]) else None
    return (att[present], vel[present], h_idx, defenders, flight if puck_in_flight else None)


@dataclass(frozen=True, eq=False)
class GridSeries:
    """The grid terms of a run's frames: J and house protection per frame and the self-check's
    largest centroid error over the run (0 when no frame has one)."""

    frames: np.ndarray  # (K,) scene frame indices
    cost: np.ndarray  # (K,)
    prot: np.ndarray  # (K,) NaN where the house holds no mass
    cent_err: float


class GridPass:
    """The grid terms of frame after frame (:meth:`add`), then :meth:`result`.

    With the compiled kernel (``jit``, :func:`kernel`) each frame is done when added. Without
    it, numpy's :meth:`CoverageFrames.frame_quick` gives J, the house protection and moments
    within :data:`MOMENT_TOL` of the exact ones; :meth:`result` then takes the exact moments
    (:meth:`CoverageFrames.frame`) of the frames that can hold the largest centroid error, so
    either way the error is exactly the per-frame maximum of :meth:`CoverageFrames.frame`'s.
    """

    def __init__(self, cover: CoverageFrames, jit: ModuleType | None) -> None:
        self.cover, self.jit = cover, jit
        self.frames: list[int] = []
        self.cost: list[float] = []
        self.prot: list[float] = []
        self.err: list[float] = []
        self.exact: list[tuple[tuple[Any, ...], np.ndarray] | None] = []

    def add(self, frame: int, inputs: tuple[Any, ...], cent: np.ndarray) -> None:
        """One frame: :func:`coverage_inputs` and the trace's (n, 2) centroids."""
        self.frames.append(frame)
        if self.jit is not None:
            att, vel, holder, d, puck = inputs
            cost, prot, err = self.cover.grid_terms(att, vel, holder, d, puck, cent, jit=self.jit)
            self.exact.append(None)
        else:
            cost, prot, cell_mass, mx, my = self.cover.frame_quick(*inputs)
            if cell_mass is None:
                err = math.inf  # only the exact moments know it
            else:
                err = centroid_error(cell_mass, mx, my, cent)
            self.exact.append((inputs, cent))
        self.cost.append(cost)
        self.prot.append(prot)
        self.err.append(err)

    def result(self) -> GridSeries:
        err = np.array(self.err, float)
        cent_err = 0.0
        if self.jit is not None:
            cent_err = max(cent_err, float(err.max(initial=-math.inf)))
        else:
            finite = err[np.isfinite(err)]
            top = finite.max(initial=-math.inf)
            redo = ~np.isfinite(err) & (err > 0)  # refused by frame_quick
            if np.isfinite(top):
                redo |= err >= top - 2 * MOMENT_TOL
            for k in np.flatnonzero(redo).tolist():
                inputs, cent = self.exact[k]  # type: ignore[misc]
                _, _, cell_mass, mx, my = self.cover.frame(*inputs)
                cent_err = max(cent_err, centroid_error(cell_mass, mx, my, cent))
        return GridSeries(np.array(self.frames, dtype=int), np.array(self.cost, float),
                          np.array(self.prot, float), cent_err)


def grid_series(cover: CoverageFrames, frames: np.ndarray, cents: np.ndarray,
                inputs: list[tuple[Any, ...]], jit: ModuleType | None) -> GridSeries:
    """:class:`GridPass` over every frame (``frames``, their :func:`coverage_inputs` and
    (K, n, 2) centroids)."""
    gp = GridPass(cover, jit)
    for k, args in enumerate(inputs):
        gp.add(int(frames[k]), args, cents[k])
    return gp.result()
