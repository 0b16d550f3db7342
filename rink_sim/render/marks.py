"""Telestrator marks of the dynamic layer: trails, velocity arrows, pass-cut lanes.

Free functions over an ``ImageDraw`` in pixel coordinates (the renderer's transform does the
metres -> pixels step); the renderer decides what to draw.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from PIL import ImageDraw

from rink_sim.render import style as st
from rink_sim.render.geometry import PixelTransform, arrow_heads, ellipse_polygon

if TYPE_CHECKING:
    from rink_sim.sim.frames import TraceFrame


def tracks(fr: TraceFrame, history: Sequence[TraceFrame], seconds: float
           ) -> list[tuple[np.ndarray, st.RGB]]:
    """Positions over the last ``seconds`` (oldest first, ``fr`` last): per team (T, n, 2) [m].

    Players are matched by id; NaN where a player is absent from an earlier frame.
    """
    recent = [h for h in history if fr.t - seconds <= h.t < fr.t]
    if not recent:
        return []
    out = []
    for attr, ids_attr, colour in (("def_pos", "defender_ids", st.DEFENDER),
                                   ("att_pos", "attacker_ids", st.ATTACKER)):
        ids = getattr(fr, ids_attr)
        if all(getattr(h, ids_attr) == ids for h in recent):  # the usual case: stack at once
            # one array of the same floats np.stack of each frame's gives, built in one call
            track = np.array([getattr(h, attr) for h in recent] + [getattr(fr, attr)],
                             dtype=float)
        else:  # players came or went
            track = np.full((len(recent) + 1, len(ids), 2), np.nan)
            track[-1] = getattr(fr, attr)
            for k, h in enumerate(recent):
                h_ids = getattr(h, ids_attr)
                for i, pid in enumerate(ids):
                    if pid in h_ids:
                        track[k, i] = getattr(h, attr)[h_ids.index(pid)]
        out.append((track.reshape(len(recent) + 1, len(ids), 2), colour))
    return out


def draw_trails(d: ImageDraw.ImageDraw, px: np.ndarray, colour: st.RGB, width: int) -> None:
    """Each player's trail of a team, ``px`` (T, n, 2) pixel points (oldest first), in three
    parts, older parts fainter; none for a player absent now. Which samples are present is
    found for every player at once."""
    ok = np.all(np.isfinite(px), axis=2)
    drawn = ((ok.sum(axis=0) >= 2) & ok[-1]).tolist()
    every = ok.all(axis=0).tolist()
    for i in range(px.shape[1]):
        if drawn[i]:
            _draw_trail(d, px[:, i], colour, width, ok[:, i], every[i])


def _draw_trail(d: ImageDraw.ImageDraw, px: np.ndarray, colour: st.RGB, width: int,
                ok: np.ndarray, every: bool) -> None:
    """One player's trail, two samples or more (``ok``: present), the last one present."""
    n, chunks = len(px), 3
    for k in range(chunks):
        lo, hi = (k * (n - 1)) // chunks, ((k + 1) * (n - 1)) // chunks + 1
        tint = _trail_tint(colour, k, chunks)
        if every:  # the usual case: one polyline per part, the same as the loop below draws
            if hi - lo >= 2:
                d.line(px[lo:hi].ravel().tolist(), fill=tint, width=width)
            continue
        run: list[float] = []
        for j in range(lo, hi):  # one polyline per run of present samples: never across a gap
            if ok[j]:
                run.extend(px[j].tolist())
            if (not ok[j] or j == hi - 1) and len(run) >= 4:
                d.line(run, fill=tint, width=width)
            if not ok[j]:
                run = []


@functools.lru_cache(maxsize=64)
def _trail_tint(colour: st.RGB, k: int, chunks: int) -> st.RGB:
    """Part ``k`` of ``chunks`` of a trail: opaque, pre-mixed with the ice (translucent segments
    would double up at the joints), older parts fainter."""
    a = 0.25 + 0.5 * (k + 1) / chunks
    r, g, b = (int(round(a * c + (1 - a) * i)) for c, i in zip(colour, st.ICE, strict=True))
    return (r, g, b)


def draw_arrows(d: ImageDraw.ImageDraw, a: np.ndarray, b: np.ndarray, radius: float, u: float,
                colours: Sequence[st.RGB]) -> None:
    """Arrows from the edge of each player's disc (centre ``a[i]``, ``radius`` px) to ``b[i]``
    ((k, 2) pixels) in ``colours[i]``, in that order; none where ``b`` lies within 1.3 radii
    of ``a`` (a slow player: a stub of an arrow would only clutter the disc).

    The shafts and heads of all of them are computed at once, with the operations of one
    arrow's (and :func:`~rink_sim.render.geometry.arrow_heads`) in their order: the same
    floats."""
    a, b = np.asarray(a, dtype=float).reshape(-1, 2), np.asarray(b, dtype=float).reshape(-1, 2)
    v = b - a
    length = np.hypot(v[:, 0], v[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):  # the rows not drawn
        direction = v / length[:, None]
        start = a + direction * radius * 0.9
        shaft_end = b - direction * 6.0 * u
    heads, pointed = arrow_heads(start, b, 9.0 * u, 8.0 * u)
    # no stub of an arrow (it would only clutter the disc), no head of no length
    ok = (length >= radius * 1.3) & pointed
    width = max(1, round(2.4 * u))
    for i in np.flatnonzero(ok).tolist():
        colour = colours[i]
        d.line([tuple(start[i].tolist()), tuple(shaft_end[i].tolist())], fill=(*colour, 220),
               width=width)
        d.polygon([tuple(p) for p in heads[i].tolist()], fill=(*colour, 235))


def draw_passcut(d: ImageDraw.ImageDraw, tf: PixelTransform, u: float, fr: TraceFrame,
                 def_pos: np.ndarray, att_pos: np.ndarray, att_ok: np.ndarray, holder: int,
                 semi_minor: float) -> None:
    """Each pass-cut pair (Alg. 2): the lane puck holder -> receiver, its CBF ellipse (eqs.
    31-36) drawn ``semi_minor`` [m] wide, and a dashed link from the defender to the lane."""
    x2 = att_pos[holder]
    for i, target in enumerate(fr.passcut_target):
        if target is None or target not in fr.attacker_ids:
            continue
        j = fr.attacker_ids.index(target)
        if not att_ok[j] or not np.all(np.isfinite(def_pos[i])):
            continue
        x1 = att_pos[j]
        poly = [tuple(p) for p in tf.to_px(ellipse_polygon(x1, x2, semi_minor))]
        # fill, then the outline as a polyline: ImageDraw.polygon with a wide outline would
        # allocate a frame-size mask per call
        d.polygon(poly, fill=(*st.LANE, 60))
        d.line([*poly, poly[0]], fill=(*st.LANE, 200), width=max(1, round(1.5 * u)))
        a, b = tf.to_px(np.array([x2, x1]))
        d.line([tuple(a), tuple(b)], fill=(*st.LANE, 230), width=max(1, round(2.0 * u)))
        seg = x1 - x2
        ll = float(seg @ seg)
        s = 0.5 if ll < 1e-12 else float(np.clip((def_pos[i] - x2) @ seg / ll, 0.0, 1.0))
        dashed(d, tf.to_px(def_pos[i]), tf.to_px(x2 + s * seg), (*st.LANE, 220),
               max(1, round(1.6 * u)), 7.0 * u)


def dashed(d: ImageDraw.ImageDraw, a: np.ndarray, b: np.ndarray, fill: tuple[int, ...],
            width: int, dash: float) -> None:
    """A dashed line from ``a`` to ``b`` (pixel coordinates), dashes and gaps ``dash`` long."""
    v = b - a
    length = float(np.hypot(v[0], v[1]))
    if length < 1e-9:
        return
    n = max(1, int(length // (2 * dash)))
    step = v / length
    for k in range(n + 1):
        s0, s1 = 2 * k * dash, min(length, (2 * k + 1) * dash)
        if s0 >= length:
            break
        d.line([tuple(a + step * s0), tuple(a + step * s1)], fill=fill, width=width)


def draw_headings(d: ImageDraw.ImageDraw, tf: PixelTransform, pos: np.ndarray,
                  headings: np.ndarray, radius: float, colours: Sequence[st.RGB]) -> None:
    """For each player a wedge on the rim of its disc (radius ``radius`` px) at ``pos[i]``
    (world), pointing along ``headings[i]`` (world radians), in ``colours[i]``; nothing for a NaN
    heading or position. Extra positions or headings (unequal lengths) are ignored."""
    q = np.asarray(pos, float).reshape(-1, 2)
    h = np.asarray(headings, float).ravel()
    n = min(len(q), len(h), len(colours))
    q, h = q[:n], h[:n]
    ok = np.isfinite(h) & np.all(np.isfinite(q), axis=1)
    if not ok.any():
        return
    q, h = q[ok], h[ok]
    c = tf.to_px(q)
    ahead = tf.to_px(q + np.column_stack([np.cos(h), np.sin(h)]))
    e = ahead - c
    e /= np.maximum(np.hypot(e[:, 0], e[:, 1]), 1e-9)[:, None]
    side = np.column_stack([-e[:, 1], e[:, 0]])
    tip = c + e * radius * 1.75
    cos, sin = np.cos(0.5), np.sin(0.5)
    left, right = (c + radius * (e * cos + s * side * sin) for s in (1.0, -1.0))
    for k, i in enumerate(np.flatnonzero(ok).tolist()):
        pts = [tuple(tip[k].tolist()), tuple(left[k].tolist()), tuple(right[k].tolist())]
        d.polygon(pts, fill=(*colours[i], 255), outline=(255, 255, 255, 255))
