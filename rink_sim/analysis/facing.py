"""The "facing the play" share of the defenders (docs/metrics.md).

A defender-frame **faces the play** when the defender's heading is within 90° of the direction
from the defender to the play point: the puck when it is seen, else the puck holder, else the
nearest attacker present. The heading is the body heading with the skater model; for disc
defenders (no body) it is the direction of motion, and frames where such a defender moves slower
than 0.5 m/s are not counted. Frames with no play point (no puck, no attacker) are not counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.heading import velocity_heading


def facing_flags(fr: TraceFrame) -> np.ndarray:
    """(n,) 1.0 facing the play, 0.0 not, NaN not counted, for one frame's defenders."""
    pos = np.asarray(fr.def_pos, float).reshape(-1, 2)
    heading = (np.asarray(fr.def_heading, float) if fr.def_heading is not None
               else velocity_heading(fr.def_vel))
    if fr.puck is not None and np.isfinite(fr.puck).all():
        targets = np.broadcast_to(np.asarray(fr.puck, float), pos.shape)
    else:  # the attackers are looked at only without a puck
        att = np.asarray(fr.att_pos, float).reshape(-1, 2)
        seen = np.isfinite(att).all(axis=1)
        holder = fr.puck_holder
        if holder is not None and holder in fr.attacker_ids \
                and seen[fr.attacker_ids.index(holder)]:
            targets = np.broadcast_to(att[fr.attacker_ids.index(holder)], pos.shape)
        elif seen.any():
            a = att[seen]
            d = np.hypot(*(pos[:, None, :] - a[None, :, :]).transpose(2, 0, 1))
            targets = a[np.argmin(d, axis=1)]
        else:
            return np.full(len(pos), np.nan)
    to = targets - pos
    ok = np.isfinite(heading) & (np.hypot(to[:, 0], to[:, 1]) > 1e-9)
    cos = np.cos(heading) * to[:, 0] + np.sin(heading) * to[:, 1]
    out = np.full(len(pos), np.nan)
    out[ok] = (cos[ok] >= 0.0).astype(float)
    return out


@dataclass
class FacingCounter:
    """Accumulates :func:`facing_flags` over a run's frames."""

    facing: int = 0
    counted: int = 0
    body: bool = False

    def add(self, fr: TraceFrame) -> None:
        f = facing_flags(fr).tolist()  # 1.0, 0.0 or NaN each
        self.counted += sum(1 for x in f if x == x)
        self.facing += f.count(1.0)
        self.body = self.body or fr.def_heading is not None

    @property
    def share(self) -> float:
        return self.facing / self.counted if self.counted else math.nan

    def as_dict(self) -> dict[str, object]:
        return {"share": None if not self.counted else round(self.share, 6),
                "defender_frames": self.counted,
                "heading": "body" if self.body else "velocity"}
