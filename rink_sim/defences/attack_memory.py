"""What the calibrated defence remembers of the attack: absent attackers and a soft mirror.

**Attacker memory** (:class:`AttackerMemory`): the camera does not show every attacker in every
frame, but a real defence knows where they are. An attacker that leaves the view is kept at its
last seen position (moved on with its last seen velocity for at most ``extrap`` seconds) for
``hold`` seconds after it was last seen, then dropped. The model's attack features are built
from the attackers seen plus the remembered ones, so they do not jump each time an attacker
enters or leaves the view. Training (:func:`rink_sim.calibrate.fit.design`) runs the same memory
over the recorded frames of each power play; the defence runs it over the frames it is shown
(reset per run).

**Soft mirror** (:func:`blend_weight`): the formation is predicted in a frame mirrored so that the
attackers' centroid lies on the upper half. A hard flip moves every slot across the rink when the
centroid crosses the middle; instead the slots are predicted in both frames and blended with the
weight ``w = 1 / (1 + exp(−Δy / soft))`` of the frame in which the centroid is up (Δy: the
centroid's offset from the middle, in that frame's sense), after matching the two slot sets.
``soft`` = 0 is the hard flip.
"""

from __future__ import annotations

import numpy as np

DEFAULT_INPUTS = {"hold": 0.0, "extrap": 0.0, "soft": 0.0, "fade": 0.0, "puck_tau": 0.0}
"""hold [s] (0: no memory), extrap [s], soft [m] (0: hard mirror), fade [s] (0: weights 1);
puck_tau [s] (0: the puck as seen); see the module doc."""


class PuckFilter:
    """The puck point the features read, low-passed with time constant ``tau`` (0: as seen);
    an unknown puck passes as None and the next known one restarts the filter."""

    def __init__(self, tau: float, dt: float) -> None:
        self.a = 1.0 - float(np.exp(-dt / tau)) if tau > 0 else 1.0
        self.p: np.ndarray | None = None

    def update(self, puck: np.ndarray | None) -> np.ndarray | None:
        if puck is None:
            self.p = None
            return None
        q = np.asarray(puck, float)
        self.p = q.copy() if self.p is None or self.a >= 1.0 else self.p + self.a * (q - self.p)
        return self.p.copy()


class AttackerMemory:
    """Positions of the attackers seen, plus the absent ones remembered (one instance per run)."""

    def __init__(self, hold: float, extrap: float, dt: float, fade: float = 0.0) -> None:
        self.fade = float(fade)
        self.w: np.ndarray | None = None
        """(m,) each attacker's weight in the features (ramps over ``fade`` s)"""
        self.hold = float(hold)
        self.extrap = float(extrap)
        self.dt = float(dt)
        self.last: np.ndarray | None = None
        """(m, 2) last seen positions (NaN: never seen)"""
        self.vel: np.ndarray | None = None
        self.age: np.ndarray | None = None
        """(m,) seconds since each attacker was last seen (inf: never)"""

    def update_weighted(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``pos`` as :meth:`update` -> (points (n, 2), weights (n,) in (0, 1]): each
        attacker's weight rises by dt / ``fade`` per frame seen and falls as much per frame
        absent (held at its last seen position); those seen in the first frame start at 1."""
        p = np.asarray(pos, float).reshape(-1, 2)
        seen = np.all(np.isfinite(p), axis=1)
        if self.w is None or len(self.w) != len(p):
            self.w = seen.astype(float)
            self.last = np.full_like(p, np.nan)
        assert self.last is not None
        step = self.dt / self.fade if self.fade > 0 else 1.0
        self.w = np.clip(self.w + np.where(seen, step, -step), 0.0, 1.0)
        self.last[seen] = p[seen]
        keep = self.w > 0
        return self.last[keep].copy(), self.w[keep].copy()

    def update(self, pos: np.ndarray) -> np.ndarray:
        """``pos`` (m, 2), NaN rows for the attackers not seen this frame (fixed identities) ->
        the (n, 2) points the features read: the attackers seen, then the remembered ones in
        identity order."""
        p = np.asarray(pos, float).reshape(-1, 2)
        seen = np.all(np.isfinite(p), axis=1)
        if self.last is None or len(self.last) != len(p):
            self.last = np.full_like(p, np.nan)
            self.vel = np.zeros_like(p)
            self.age = np.full(len(p), np.inf)
        assert self.vel is not None and self.age is not None
        fresh = seen & (self.age <= self.dt * 1.5)  # seen in the previous frame too
        self.vel[fresh] = (p[fresh] - self.last[fresh]) / self.dt
        self.vel[seen & ~fresh] = 0.0
        self.last[seen] = p[seen]
        self.age[seen] = 0.0
        self.age[~seen] += self.dt
        keep = ~seen & (self.age <= self.hold) & np.all(np.isfinite(self.last), axis=1)
        lead = np.minimum(self.age[keep], self.extrap)[:, None]
        return np.vstack([p[seen], self.last[keep] + self.vel[keep] * lead])


def blend_weight(dy: float, soft: float) -> float:
    """The weight of the frame in which the centroid's offset is ``dy`` (> 0: up); hard (1 at
    dy >= 0, else 0) when ``soft`` is 0."""
    if soft <= 0:
        return 1.0 if dy >= 0 else 0.0
    return float(0.5 * (1.0 + np.tanh(dy / (2.0 * soft))))  # = 1 / (1 + exp(−dy / soft))
