"""Off-screen renderer: one :class:`~rink_sim.sim.frames.TraceFrame` in, one RGB video frame out.

The renderer reads frames; it never touches the physics (no pymunk here). It draws, back to front:

1. the static layers (:mod:`rink_sim.render.rink`, pre-rendered once): ice, house area Y, markings;
2. the density φ of the frame (paper eqs. 21-29) as a translucent heatmap over the ice where φ
   lives (x <= the half line), under the markings (:mod:`rink_sim.render.heat`: a bilinear
   resize and one table lookup per pixel);
3. the Voronoi cell edges of the defenders (eq. 2), the pass-cut lanes puck holder -> receiver with
   the CBF ellipse of each paired defender (eqs. 30-35, Alg. 2), short trails, the recorded
   defenders as hollow dashed "ghosts" with their jerseys, each linked to its matched simulated
   defender (:mod:`rink_sim.render.links`), velocity arrows, the puck (under the players: hidden
   while carried), the recorded goalie, the players (defenders blue, puck holder orange, other
   attackers red: the paper's colours, §6) with short labels (jersey, ``t<k>`` or ``D<i>``), and
   the distance labels of the links where they overlap nothing;
4. the clock in the title bar (scene name, p and the legend are static).

The static layers, discs and text are antialiased; the dynamic lines only with ``antialias``
(drawn at twice the frame size and box-filtered down), which costs about as much as all the rest
of the drawing.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageChops, ImageDraw

from rink_sim.render import links as lk
from rink_sim.render import marks
from rink_sim.render import style as st
from rink_sim.render.geometry import (
    Layout,
    PixelTransform,
    density_layout,
    view_layout,
    voronoi_cells,
    voronoi_edges,
)
from rink_sim.render.heat import HeatCells, HeatLayer
from rink_sim.render.options import RenderOptions
from rink_sim.render.overlay import draw_bars, draw_clock
from rink_sim.render.rink import StaticLayers, build_static_layers
from rink_sim.sim.heading import velocity_heading
from rink_sim.sim.rink import Rink

if TYPE_CHECKING:
    from controllers.geometry import DensityGeometry, GridLayout
    from rink_sim.sim.frames import TraceFrame


class Renderer:
    """Renders frames of one run. Construction pre-renders the static layers; ``render`` is cheap.

    Args:
        rink: the rink (size, outline, markings).
        options: what to draw.
        scene_name: shown in the title bar.
        p: the house-area gain of the run (paper eq. 27), shown in the title bar.
        geometry: the paper's density constants mapped onto ``rink`` (its ``in_house`` outlines Y);
            None skips the house area.
        phi_layout: the grid ``TraceFrame.phi`` lies on (default: the one
            ``controllers.density.DensityGrid`` builds for this rink with spacing ``grid``).
        grid: the controller's density grid spacing [m] (``Params.grid``).
        cbf_d: the CBF ellipse's minor axis d [m] (``Params.d``).
        real_ids: ids of the recorded defenders (``Scene.defender_ids``), for their jerseys.
    """

    def __init__(self, rink: Rink, options: RenderOptions | None = None, scene_name: str = "",
                 p: float | None = None, geometry: DensityGeometry | None = None, *,
                 phi_layout: GridLayout | None = None, grid: float = 0.1,
                 cbf_d: float = 0.01, real_ids: Sequence[str] = ()) -> None:
        self.rink = rink
        self.options = options if options is not None else RenderOptions()
        self.scene_name = scene_name
        self.p = p
        self.cbf_d = cbf_d
        opts = self.options
        self.layout: Layout = view_layout(rink, opts.view, opts.width)
        self._real_labels = lk.short_labels(tuple(real_ids))
        self._real_ids = tuple(real_ids)
        self._att_labels: dict[tuple[str, ...], dict[str, str]] = {}
        if phi_layout is None:  # the grid the controller builds for this rink
            geom = geometry if geometry is not None else rink.density_geometry()
            phi_layout = density_layout(rink, geom, grid)
        self.phi_layout = phi_layout
        in_house = geometry.in_house if geometry is not None else None
        self._in_house = in_house
        self._house_bounds = None
        if geometry is not None:  # Y lies in its circle (eq. 26)
            (hx, hy), hr = geometry.house_centre, geometry.house_radius
            self._house_bounds = (hx - hr, hx + hr, hy - hr, hy + hr)
        self._static: StaticLayers = build_static_layers(rink, self.layout, in_house,
                                                         house_visible=opts.house,
                                                         house_bounds=self._house_bounds)
        self._ss = 2 if opts.antialias else 1
        u = self.layout.unit * self._ss * self.layout.zoom  # marks zoom with the view
        r = 12.0 * u
        self._sprites = {
            "def": st.disc_sprite(r, st.DEFENDER, (255, 255, 255), 2.0 * u, st.BOARDS, 1.0 * u),
            "puck_holder": st.disc_sprite(r, st.PUCK_HOLDER, (255, 255, 255), 2.0 * u, st.BOARDS,
                                          1.0 * u),
            "att": st.disc_sprite(r, st.ATTACKER, (255, 255, 255), 2.0 * u, st.BOARDS, 1.0 * u),
            "ghost": st.disc_sprite(r * 0.95, None, st.GHOST, 2.2 * u, dashed=True),
            "halo": st.disc_sprite(r + 4.5 * u, None, st.LANE, 3.0 * u),
            "puck": st.disc_sprite(4.0 * u, st.PUCK, (255, 255, 255), 1.2 * u, st.BOARDS,
                                   0.6 * u),
            "goalie": st.disc_sprite(r, st.GOALIE, (255, 255, 255), 2.0 * u, st.BOARDS, 1.0 * u),
        }
        self._radius = r
        self._id_size = max(6, int(round(11.5 * u)))
        self._labelled: dict[tuple[str, str], st.Sprite] = {}
        self._tags: dict[tuple[str, bool], st.Sprite] = {}
        self._backgrounds: dict[tuple[bool, bool], Image.Image] = {}
        keep = self._static.ice_mask
        if opts.markings:
            keep = ImageChops.multiply(keep, ImageChops.invert(self._static.marks_alpha))
        self._heat = HeatLayer(phi_layout, self.transform, self.layout.width, keep)

    # ------------------------------------------------------------------ public
    @property
    def size(self) -> tuple[int, int]:
        """Frame size ``(width, height)`` in pixels, both multiples of 16."""
        return (self.layout.width, self.layout.height)

    @property
    def transform(self) -> PixelTransform:
        """The rink -> frame pixel transform (y up on screen)."""
        return self.layout.transform

    def trail_history(self, fps: float) -> deque[TraceFrame]:
        """An empty frame history that keeps just the frames the trails draw (``trail_seconds``
        at ``fps``): append every rendered frame to it and pass it back as ``history``."""
        return deque(maxlen=max(1, int(round(self.options.trail_seconds * fps))))

    def render(self, frame: TraceFrame, history: Sequence[TraceFrame] = ()) -> np.ndarray:
        """Draw ``frame``; ``history`` holds earlier frames (oldest first) for the trails.

        Returns an (H, W, 3) uint8 array.
        """
        return np.asarray(self.render_image(frame, history))

    def render_image(self, frame: TraceFrame, history: Sequence[TraceFrame] = (),
                     heat: HeatCells | None = None) -> Image.Image:
        """:meth:`render` as a new RGB image of :attr:`size`, which
        :meth:`~rink_sim.render.video.Mp4Writer.append` takes without the copy into an array.
        ``heat``: the heatmap's cells of the frame's φ (:func:`~rink_sim.render.heat.heat_cells`)
        when the frame comes without φ (the drawing process)."""
        opts = self.options
        background = self._background(frame.real_def_pos is not None and opts.ghosts,
                                      frame.goalie is not None and opts.goalie)
        img = background.copy()
        if opts.heatmap and heat is not None:
            self._heat.paste_cells(img, heat, background)
        elif opts.heatmap and frame.phi is not None:
            self._heat.paste(img, np.asarray(frame.phi), background)
        ss = self._ss
        canvas = img.resize((img.width * ss, img.height * ss), Image.Resampling.NEAREST) \
            if ss > 1 else img
        self._draw_dynamic(canvas, frame, history)
        if ss > 1:
            canvas = canvas.reduce(ss)
        draw_clock(canvas, self.layout, frame.t, frame.frame)
        return canvas

    # ------------------------------------------------------------------ static
    def _background(self, with_ghosts: bool, with_goalie: bool = False) -> Image.Image:
        key = (with_ghosts, with_goalie)
        if key not in self._backgrounds:
            base = (self._static.full if self.options.markings else self._static.plain).copy()
            draw_bars(base, self.layout, self.options, self.scene_name, self.p, with_ghosts,
                      with_goalie)
            self._backgrounds[key] = base
        return self._backgrounds[key]

    # ------------------------------------------------------------------ dynamic
    def _draw_dynamic(self, canvas: Image.Image, fr: TraceFrame,
                      history: Sequence[TraceFrame]) -> None:
        opts, ss = self.options, self._ss
        tf = self.transform.scaled(ss)
        u = self.layout.unit * ss * self.layout.zoom
        d = ImageDraw.Draw(canvas, "RGBA")
        def_pos = np.asarray(fr.def_pos, dtype=float).reshape(-1, 2)
        att_pos = np.asarray(fr.att_pos, dtype=float).reshape(-1, 2)
        att_ok = np.all(np.isfinite(att_pos), axis=1)
        def_ok = np.all(np.isfinite(def_pos), axis=1)
        def_px, att_px = tf.to_px(def_pos), tf.to_px(att_pos)  # every player at once
        holder = fr.attacker_ids.index(fr.puck_holder) \
            if fr.puck_holder in fr.attacker_ids else None
        if holder is not None and not att_ok[holder]:
            holder = None

        if opts.voronoi and len(def_pos):
            edges = voronoi_edges(voronoi_cells(def_pos, self.rink.outline))
            if edges:  # every edge's ends mapped at once: the same floats as one at a time
                fill, width = (*st.VORONOI, 150), max(1, round(1.6 * u))
                for seg in tf.to_px(np.array(edges)).reshape(len(edges), 4).tolist():
                    d.line(seg, fill=fill, width=width)

        if opts.passcut and holder is not None:
            semi_minor = max(self.cbf_d, opts.lane_min_width) / 2.0
            marks.draw_passcut(d, tf, u, fr, def_pos, att_pos, att_ok, holder, semi_minor)

        if opts.trail_seconds > 0 and history:
            width = max(1, round(3.0 * u))
            for track, colour in marks.tracks(fr, history, opts.trail_seconds):
                marks.draw_trails(d, tf.to_px(track), colour, width)

        pairs: list[lk.Link] = []
        ghosts = np.zeros((0, 2))
        if opts.ghosts and fr.real_def_pos is not None:
            ghosts = np.asarray(fr.real_def_pos, dtype=float).reshape(-1, 2)
            if opts.links:
                pairs = lk.match_pairs(def_pos, ghosts)
                if pairs:
                    self._draw_links(d, tf, u, def_pos, ghosts, pairs)
            ghost_px = tf.to_px(ghosts)
            for k in np.flatnonzero(np.all(np.isfinite(ghosts), axis=1)).tolist():
                label = self._real_labels.get(self._real_ids[k], "") \
                    if k < len(self._real_ids) else ""
                self._player(canvas, ghost_px[k], "ghost", label)

        if opts.arrows:
            vel_d = np.asarray(fr.def_vel, dtype=float).reshape(-1, 2)
            vel_a = np.asarray(fr.att_vel, dtype=float).reshape(-1, 2)
            for pos, px, vel, team in ((def_pos, def_px, vel_d, "def"),
                                       (att_pos, att_px, vel_a, "att")):
                if len(pos) != len(vel):
                    raise ValueError(f"frame {fr.frame}: {len(pos)} positions, {len(vel)} "
                                     "velocities")
                ends = tf.to_px(pos + vel * opts.arrow_seconds)
                ok = np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(vel), axis=1)
                which = np.flatnonzero(ok)
                colours = [st.DEFENDER if team == "def" else
                           st.PUCK_HOLDER if i == holder else st.ATTACKER
                           for i in which.tolist()]
                marks.draw_arrows(d, px[which], ends[which], self._radius, u, colours)

        # the puck under the players: hidden while carried (the holder is orange), seen in flight
        if fr.puck is not None and np.all(np.isfinite(fr.puck)):
            self._sprites["puck"].paste(canvas, tuple(tf.to_px(np.asarray(fr.puck, dtype=float))))

        if opts.goalie and fr.goalie is not None and np.all(np.isfinite(fr.goalie)):
            self._player(canvas, tf.to_px(np.asarray(fr.goalie, dtype=float)), "goalie", "G")
        labels = self._att_labels.get(fr.attacker_ids)
        if labels is None:
            labels = self._att_labels[fr.attacker_ids] = lk.short_labels(fr.attacker_ids)
        for i in np.flatnonzero(att_ok).tolist():
            key = "puck_holder" if i == holder else "att"
            self._player(canvas, att_px[i], key, labels[fr.attacker_ids[i]])
        for i in np.flatnonzero(def_ok).tolist():
            if opts.passcut and holder is not None and fr.passcut_target[i] is not None:
                self._sprites["halo"].paste(canvas, tuple(def_px[i]))  # cutting a lane
            self._player(canvas, def_px[i], "def", fr.defender_ids[i])
        if opts.headings:
            self._draw_headings(d, tf, fr, def_pos, att_pos, ghosts, holder)
        if pairs:
            self._draw_link_labels(canvas, tf, u, def_pos, att_pos, ghosts, pairs)

    def _draw_headings(self, d: ImageDraw.ImageDraw, tf: PixelTransform, fr: TraceFrame,
                       def_pos: np.ndarray, att_pos: np.ndarray, ghosts: np.ndarray,
                       holder: int | None) -> None:
        """Each player's heading wedge: defenders' body heading (else their motion), the
        attackers' and the recorded killers' direction of motion."""
        r = self._radius
        dh = (np.asarray(fr.def_heading, float) if fr.def_heading is not None
              else velocity_heading(fr.def_vel))
        marks.draw_headings(d, tf, def_pos, dh, r, [st.DEFENDER] * len(def_pos))
        marks.draw_headings(d, tf, att_pos, velocity_heading(fr.att_vel), r,
                            [st.PUCK_HOLDER if i == holder else st.ATTACKER
                             for i in range(len(att_pos))])
        if len(ghosts) and fr.real_def_heading is not None:
            marks.draw_headings(d, tf, ghosts, np.asarray(fr.real_def_heading, float), r,
                                [st.GHOST] * len(ghosts))

    def _draw_links(self, d: ImageDraw.ImageDraw, tf: PixelTransform, u: float,
                    def_pos: np.ndarray, ghosts: np.ndarray, pairs: list[lk.Link]) -> None:
        """A thin line from each recorded killer to its matched defender; the worst one thick."""
        worst = max(range(len(pairs)), key=lambda k: pairs[k].distance)
        for k, pr in enumerate(pairs):
            a, b = tf.to_px(np.array([def_pos[pr.sim], ghosts[pr.real]]))
            if k == worst:
                d.line([tuple(a), tuple(b)], fill=(*st.WORST, 235), width=max(2, round(3.0 * u)))
            else:
                marks.dashed(d, a, b, (*st.LINK, 200), max(1, round(1.4 * u)), 5.0 * u)

    def _draw_link_labels(self, canvas: Image.Image, tf: PixelTransform, u: float,
                          def_pos: np.ndarray, att_pos: np.ndarray, ghosts: np.ndarray,
                          pairs: list[lk.Link]) -> None:
        """Each link's distance (``2.4 m``) where it overlaps no player and no other label."""
        order = sorted(range(len(pairs)), key=lambda k: -pairs[k].distance)
        r = self._radius
        pts = np.concatenate([def_pos, att_pos, ghosts]).reshape(-1, 2)
        pts = tf.to_px(pts[np.all(np.isfinite(pts), axis=1)])
        obstacles = [(x - r, y - r, x + r, y + r) for x, y in pts]
        sprites, segments = [], []
        for rank, k in enumerate(order):
            text = f"{pairs[k].distance:.1f} m"
            key = (text, rank == 0)
            sprite = self._tags.get(key)
            if sprite is None:
                fg = st.WORST if rank == 0 else st.LINK
                sprite = st.tag_sprite(text, max(6, int(round(11 * u))), fg, (255, 255, 255),
                                       bold=rank == 0)
                self._tags[key] = sprite
            sprites.append(sprite)
            segments.append(tuple(tf.to_px(np.array([def_pos[pairs[k].sim],
                                                     ghosts[pairs[k].real]]))))
        top = self.layout.top * self._ss
        area = (0.0, float(top), float(canvas.width),
                float(canvas.height - self.layout.bottom * self._ss))
        boxes = lk.place_labels(segments, [s.image.size for s in sprites], obstacles, area)
        for sprite, box in zip(sprites, boxes, strict=True):
            if box is not None:
                sprite.paste(canvas, ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2))

    def _player(self, canvas: Image.Image, c: np.ndarray, key: str, label: str) -> None:
        """Paste the player's disc (with its id, pre-rendered once per player) centred on the
        pixel ``c``."""
        if not self.options.ids or not label:
            self._sprites[key].paste(canvas, (c[0], c[1]))
            return
        sprite = self._labelled.get((key, label))
        if sprite is None:
            colour = st.GHOST if key == "ghost" else (255, 255, 255)
            sprite = st.labelled_sprite(self._sprites[key], str(label), self._radius,
                                        self._id_size, colour)
            self._labelled[(key, label)] = sprite
        sprite.paste(canvas, (c[0], c[1]))
