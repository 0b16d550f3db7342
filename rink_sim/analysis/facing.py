"""The "facing the play" share of the defenders (docs/metrics.md).

A defender-frame **faces the play** when the defender's heading is within 90° of the direction
from the defender to the play point: the puck when it is seen, else the puck holder, else the
nearest attacker present. The heading is the body heading with the skater model; for disc
defenders (no body) it is the direction of motion, and frames where such a defender moves slower
than 0.5 m/s are not counted. Frames with no play point (no puck, no attacker) are not counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.heading import velocity_heading

Kept = tuple[np.ndarray, np.ndarray, bool, np.ndarray, np.ndarray, int]
"""A frame's arrays for :func:`facing_counts`: defenders (n, 2), body headings (n,) or
velocities (n, 2), whether they are body headings, the puck (2,) NaN unseen, attackers (m, 2)
NaN absent, the holder's column or -1."""

_NO_PUCK = np.full(2, np.nan)


def frame_arrays(fr: TraceFrame) -> Kept:
    """``fr``'s arrays as :func:`facing_counts` takes them."""
    body = fr.def_heading is not None
    how = (np.asarray(fr.def_heading, float).reshape(-1) if body
           else np.asarray(fr.def_vel, float).reshape(-1, 2))
    puck = np.asarray(fr.puck, float).reshape(2) if fr.puck is not None else _NO_PUCK
    holder = fr.puck_holder
    hold = fr.attacker_ids.index(holder) if holder is not None \
        and holder in fr.attacker_ids else -1
    return (np.asarray(fr.def_pos, float).reshape(-1, 2), how, body, puck,
            np.asarray(fr.att_pos, float).reshape(-1, 2), hold)


def facing_flags(fr: TraceFrame) -> np.ndarray:
    """(n,) 1.0 facing the play, 0.0 not, NaN not counted, for one frame's defenders."""
    return flags([frame_arrays(fr)])[0]


CHUNK = 512
"""Frames :class:`FacingCounter` keeps before it counts them in one array pass."""


@dataclass
class FacingCounter:
    """Accumulates :func:`facing_flags` over a run's frames.

    The frames' arrays are kept and counted :data:`CHUNK` at a time in one array pass
    (:func:`facing_counts`, the rule of :func:`flags` that :func:`facing_flags` applies to one
    frame: a twentieth of the time a frame at a time); :attr:`facing` and :attr:`counted` count
    every frame added so far."""

    _facing: int = 0
    _counted: int = 0
    body: bool = False
    _kept: list[Kept] = field(default_factory=list)

    def add(self, fr: TraceFrame) -> None:
        kept = frame_arrays(fr)
        pos, body, att = kept[0], kept[2], kept[4]
        if self._kept and (self._kept[0][0].shape != pos.shape or self._kept[0][2] != body
                           or self._kept[0][4].shape != att.shape):
            self._count()  # frames of other shapes are counted apart
        self._kept.append(kept)
        self.body = self.body or body
        if len(self._kept) >= CHUNK:
            self._count()

    def _count(self) -> None:
        if self._kept:
            kept, self._kept = self._kept, []
            facing, counted = facing_counts(kept)
            self._facing += facing
            self._counted += counted

    @property
    def facing(self) -> int:
        """Defender-frames facing the play so far."""
        self._count()
        return self._facing

    @property
    def counted(self) -> int:
        """Defender-frames counted so far."""
        self._count()
        return self._counted

    @property
    def share(self) -> float:
        return self.facing / self.counted if self.counted else math.nan

    def as_dict(self) -> dict[str, object]:
        return {"share": None if not self.counted else round(self.share, 6),
                "defender_frames": self.counted,
                "heading": "body" if self.body else "velocity"}


def facing_counts(kept: list[Kept]) -> tuple[int, int]:
    """(defender-frames facing the play, defender-frames counted) of frames of one shape
    (:func:`frame_arrays` each)."""
    f = flags(kept)
    return int(np.count_nonzero(f == 1.0)), int(np.count_nonzero(~np.isnan(f)))


def flags(kept: list[Kept]) -> np.ndarray:
    """(F, n) 1.0 facing the play, 0.0 not, NaN not counted, of frames of one shape
    (:func:`frame_arrays` each), every frame at once: the play point is the puck when it is
    seen, else the holder when seen, else the nearest attacker seen (the first of equals)."""
    pos = np.stack([k[0] for k in kept])  # (F, n, 2)
    f, n = pos.shape[:2]
    if kept[0][2]:
        heading = np.stack([k[1] for k in kept])
    else:
        heading = velocity_heading(np.stack([k[1] for k in kept]).reshape(-1, 2)).reshape(f, n)
    puck = np.stack([k[3] for k in kept])
    att = np.stack([k[4] for k in kept])  # (F, m, 2)
    hold = np.array([k[5] for k in kept], dtype=np.intp)
    seen = np.isfinite(att).all(axis=2)
    puck_ok = np.isfinite(puck).all(axis=1)
    hold_ok = ~puck_ok & (hold >= 0)
    hold_ok[hold_ok] = seen[np.flatnonzero(hold_ok), hold[hold_ok]]
    near = ~puck_ok & ~hold_ok & seen.any(axis=1)
    targets = np.empty_like(pos)
    targets[puck_ok] = puck[puck_ok][:, None, :]
    targets[hold_ok] = att[hold_ok, hold[hold_ok]][:, None, :]
    if near.any():  # the nearest attacker seen (the first of equals)
        p, a = pos[near], att[near]
        dx = p[:, :, None, 0] - a[:, None, :, 0]
        dy = p[:, :, None, 1] - a[:, None, :, 1]
        with np.errstate(invalid="ignore"):
            d = np.hypot(dx, dy)
        d[~np.broadcast_to(seen[near][:, None, :], d.shape)] = np.inf
        which = np.argmin(d, axis=2)  # (F', n)
        targets[near] = np.take_along_axis(a, which[..., None], axis=1)
    any_target = puck_ok | hold_ok | near
    to = targets[any_target] - pos[any_target]
    h = heading[any_target]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(h) & (np.hypot(to[..., 0], to[..., 1]) > 1e-9)
        cos = np.cos(h) * to[..., 0] + np.sin(h) * to[..., 1]
    part = np.full(ok.shape, np.nan)
    part[ok] = (cos[ok] >= 0.0).astype(float)
    out = np.full((f, n), np.nan)
    out[any_target] = part
    return out
