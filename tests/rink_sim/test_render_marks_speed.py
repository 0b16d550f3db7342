"""The dynamic marks drawn for all players at once against the former one-player-at-a-time
code: the same pixels (the finland frames are compared end to end elsewhere)."""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from rink_sim.render import marks
from rink_sim.render import style as st


def arrow_polygon(tail: np.ndarray, head: np.ndarray, head_len: float, head_width: float
                  ) -> np.ndarray | None:
    """One arrowhead's triangle, as the renderer computed each (the reference); None for an
    arrow shorter than 1e-9."""
    d = np.asarray(head, dtype=float) - np.asarray(tail, dtype=float)
    length = float(np.hypot(d[0], d[1]))
    if length < 1e-9:
        return None
    u = d / length
    n = np.array([-u[1], u[0]])
    hl = min(head_len, length)
    base = head - u * hl
    return np.array([head, base + n * head_width / 2, base - n * head_width / 2])


def draw_arrow(d: ImageDraw.ImageDraw, a: np.ndarray, b: np.ndarray, radius: float, u: float,
               colour: st.RGB) -> None:
    """One arrow, as the renderer drew each (the reference)."""
    v = b - a
    length = float(np.hypot(v[0], v[1]))
    if length < radius * 1.3:
        return
    direction = v / length
    start = a + direction * radius * 0.9
    head = arrow_polygon(start, b, 9.0 * u, 8.0 * u)
    if head is None:
        return
    shaft_end = b - direction * 6.0 * u
    d.line([tuple(start), tuple(shaft_end)], fill=(*colour, 220), width=max(1, round(2.4 * u)))
    d.polygon([tuple(p) for p in head], fill=(*colour, 235))


def draw_trail(d: ImageDraw.ImageDraw, px: np.ndarray, colour: st.RGB, width: int) -> None:
    """One player's trail, as the renderer drew each (the reference)."""
    ok = np.all(np.isfinite(px), axis=1)
    if ok.sum() < 2 or not ok[-1]:
        return
    marks._draw_trail(d, px, colour, width, ok, bool(ok.all()))


def _canvas() -> tuple[Image.Image, ImageDraw.ImageDraw]:
    img = Image.new("RGB", (320, 200), st.ICE)
    return img, ImageDraw.Draw(img, "RGBA")


def test_arrows_at_once_are_the_arrows_one_by_one():
    """Long, short (no arrow), zero-length and barely-long arrows at several scales."""
    rng = np.random.default_rng(11)
    colours = [st.DEFENDER, st.ATTACKER, st.PUCK_HOLDER]
    for trial in range(200):
        k = int(rng.integers(0, 8))
        a = rng.uniform(0, 320, (k, 2))
        b = a + rng.normal(0, 30, (k, 2)) * rng.choice([0.0, 0.2, 1.0], (k, 1))
        u, radius = float(rng.choice([0.5, 1.0, 1.75])), float(rng.uniform(4, 20))
        if k and trial % 4 == 0:  # exactly at the 1.3-radii limit
            b[0] = a[0] + np.array([radius * 1.3, 0.0])
        cols = [colours[i % 3] for i in range(k)]
        ours, d1 = _canvas()
        marks.draw_arrows(d1, a, b, radius, u, cols)
        want, d2 = _canvas()
        for i in range(k):
            draw_arrow(d2, a[i], b[i], radius, u, cols[i])
        assert np.array_equal(np.asarray(ours), np.asarray(want)), trial


def test_trails_at_once_are_the_trails_one_by_one():
    """Players present throughout, absent now, present in runs with gaps, or once only."""
    rng = np.random.default_rng(12)
    for trial in range(100):
        t, n = int(rng.integers(1, 50)), int(rng.integers(1, 7))
        px = np.cumsum(rng.normal(0, 3, (t, n, 2)), axis=0) + 150
        px[rng.random((t, n)) < rng.choice([0.0, 0.1, 0.5])] = np.nan
        ours, d1 = _canvas()
        marks.draw_trails(d1, px, st.DEFENDER, 3)
        want, d2 = _canvas()
        for i in range(n):
            draw_trail(d2, px[:, i], st.DEFENDER, 3)
        assert np.array_equal(np.asarray(ours), np.asarray(want)), trial
