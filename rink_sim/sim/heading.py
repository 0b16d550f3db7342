"""Headings of players that have no body heading: from their velocity.

The skater model gives the simulated defenders a body heading
(:attr:`~rink_sim.sim.frames.TraceFrame.def_heading`). Recorded players (attackers, the real
killers) and disc defenders have none; for them the heading is estimated as the direction of
motion while they move faster than :data:`MIN_SPEED` and is unknown (NaN) when slower.
"""

from __future__ import annotations

import numpy as np

MIN_SPEED = 0.5
"""Below this speed [m/s] the direction of motion says nothing about the body's heading."""


def velocity_heading(vel: np.ndarray, min_speed: float = MIN_SPEED) -> np.ndarray:
    """(n,) heading [rad] of each velocity row (n, 2); NaN where slower than ``min_speed`` or
    not finite."""
    v = np.asarray(vel, float).reshape(-1, 2)
    if np.isfinite(v).all():  # nothing to be invalid (the context manager costs more)
        fast = np.hypot(v[:, 0], v[:, 1]) >= min_speed
    else:
        with np.errstate(invalid="ignore"):
            fast = np.hypot(v[:, 0], v[:, 1]) >= min_speed
    return np.where(fast, np.arctan2(v[:, 1], v[:, 0]), np.nan)


def track_velocities(p: np.ndarray, fps: float, smoothing: int = 2) -> np.ndarray:
    """(F, n, 2) velocities of recorded tracks ``p`` (F, n, 2) by centred differences over
    ``±smoothing`` frames within each run of frames where a player is seen (one-sided at a
    run's ends, NaN for runs of one frame and where unseen); the one estimate behind
    :meth:`Scene.attacker_velocities`."""
    p = np.asarray(p, float)
    f, n = p.shape[:2]
    v = np.full((f, n, 2), np.nan)
    seen = np.all(np.isfinite(p), axis=2)
    for j in range(n):
        col = np.concatenate([[False], seen[:, j], [False]]).astype(np.int8)
        edges = np.flatnonzero(np.diff(col))
        for s, e in zip(edges[::2], edges[1::2], strict=True):
            m = e - s
            if m < 2:
                continue
            i = np.arange(m)
            h = np.minimum(smoothing, np.minimum(i, m - 1 - i))
            lo, hi = i - h, i + h
            lo[0], hi[0] = 0, 1
            lo[-1], hi[-1] = m - 2, m - 1
            seg = p[s:e, j]
            v[s:e, j] = (seg[hi] - seg[lo]) * (fps / (hi - lo))[:, None]
    return v
