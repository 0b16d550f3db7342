"""What a render draws and how big: :class:`RenderOptions`, shared by the renderer and overlays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rink_sim.errors import ConfigError


@dataclass(frozen=True)
class RenderOptions:
    """What to draw and how big. Every layer can be switched off.

    Attributes:
        width: frame width in pixels, a multiple of 16 (the height follows from the rink).
        heatmap: draw the density φ (needs ``TraceFrame.phi``; frames without it show none).
        voronoi: draw the defenders' Voronoi cell edges.
        house: tint and outline the house area Y.
        markings: draw the ice markings (off gives plain ice, e.g. for tests).
        passcut: draw the pass-cut lanes and CBF ellipses.
        trail_seconds: length of the players' trails [s]; 0 switches them off.
        arrows: draw velocity arrows.
        arrow_seconds: an arrow shows where the player would be after this many seconds [s].
        ghosts: draw the recorded defenders (when the scene has them).
        ids: write the player ids.
        legend: draw the legend bar.
        antialias: draw the dynamic layer (lines, arrows, players) at 2× and shrink it: smoother
            diagonal lines, but about 2× the drawing time; the
            static layers, discs and text are antialiased either way.
        lane_min_width: the drawn CBF ellipse is at least this wide [m]; the paper's d = 0.01 m
            would be invisible.
        view: ``"full"`` (the whole rink) or ``"zone"`` (the defensive zone and
            :data:`~rink_sim.render.geometry.ZONE_MARGIN` beyond its blue line, same frame width,
            everything about 2.4x larger on an NHL rink).
        links: link each recorded killer to its matched simulated defender (a thin line labelled
            with the distance, the worst pair highlighted); needs ``ghosts``.
        goalie: draw the defending goalie (recorded, never simulated) when the frame has one.
        speed: the playback speed the video is written at (0.5 = slow motion), shown in the title
            bar when not 1; the writer's frame rate is the scene's times this.
        headings: a small wedge on each player's rim pointing where the player faces: the body
            heading of skater-model defenders, else the direction of motion (not drawn below
            0.5 m/s, where motion says nothing about facing).
    """

    width: int = 1280
    heatmap: bool = True
    voronoi: bool = True
    house: bool = True
    markings: bool = True
    passcut: bool = True
    trail_seconds: float = 1.5
    arrows: bool = True
    arrow_seconds: float = 1.0
    ghosts: bool = True
    ids: bool = True
    legend: bool = True
    antialias: bool = False
    lane_min_width: float = 0.7
    view: str = "full"
    links: bool = True
    goalie: bool = True
    speed: float = 1.0
    headings: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.width, int) or self.width % 16 or not 320 <= self.width <= 7680:
            raise ConfigError(
                f"render width: got {self.width!r}; allowed: a multiple of 16 in [320, 7680]"
            )
        for name in ("trail_seconds", "arrow_seconds", "lane_min_width"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"render option {name}: got {v!r}; allowed: a number >= 0")
        if self.view not in VIEWS:
            raise ConfigError(f"render option view: got {self.view!r}; allowed: {VIEWS}")
        if not (isinstance(self.speed, int | float) and np.isfinite(self.speed)
                and 0.05 <= self.speed <= 20):
            raise ConfigError(f"render option speed: got {self.speed!r}; allowed: a number in "
                              "[0.05, 20] (0.5 = half speed)")


VIEWS = ("full", "zone")
"""The framings of the video: the whole rink, or the defensive zone plus a margin."""
