"""Adversarial scenes for the stress test, generated in memory, deterministic per seed.

Every generator draws from ``numpy.random.default_rng(seed)`` only, so a seed always gives the same
:class:`~rink_sim.sim.scene.Scene` (and the same controller :class:`~controllers.params.Params`).
The seed also picks the kind: ``ScenarioKind.for_seed(seed)`` cycles through the kinds, so any run
of consecutive seeds covers them evenly.

The scenes are valid scene files: every recorded position lies on the ice by at least one player
radius (:meth:`Rink.clamp_inside`), the puck holder is present in its frame, ids are unique, and
``scene_from_dict(scene_to_dict(scene))`` accepts them. What makes them adversarial is the motion:

``through``        attackers skate straight through the defenders at 4-10 m/s.
``corner_pileup``  everyone converges on one corner and jostles there.
``net_pileup``     everyone converges on the front of the net (and the goal frame).
``pinned``         defenders start against the boards; attackers skate in and pin them there.
``fast_reversal``  attackers at 10 m/s reversing direction every 0.2-0.8 s.
``crowd``          M v M (up to 10 v 10) milling around the defensive zone.
``gaps``           attackers leave and re-enter, often right on top of a defender.
``no_holder``      nobody holds the puck (and some seeds have no attackers at all).
``holder_on_goal`` the puck holder stands on the density's goal point, a receiver on top of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from controllers.params import CbfSolver, ClampMode, Params
from rink_sim.errors import ConfigError
from rink_sim.sim.rink import Rink, RinkPreset
from rink_sim.sim.scene import Scene
from rink_sim.stress.defaults import MAX_PER_TEAM

FPS_CHOICES = (25.0, 30.0)
"""Frame rates the generated scenes use (25 and 30 Hz are the common tracking rates)."""


PIN_SQUEEZE = 0.15
"""How far a pinning attacker's recorded position presses past body contact [m]."""

FAST = 10.0
"""Attacker speed of the ``fast_reversal`` scenes [m/s]."""


class ScenarioKind(StrEnum):
    """The kinds of adversarial scene (see the module docstring)."""

    THROUGH = "through"
    CORNER_PILEUP = "corner_pileup"
    NET_PILEUP = "net_pileup"
    PINNED = "pinned"
    FAST_REVERSAL = "fast_reversal"
    CROWD = "crowd"
    GAPS = "gaps"
    NO_HOLDER = "no_holder"
    HOLDER_ON_GOAL = "holder_on_goal"

    @classmethod
    def for_seed(cls, seed: int) -> ScenarioKind:
        """The kind seed ``seed`` generates: the kinds in declaration order, cyclically."""
        kinds = list(cls)
        return kinds[seed % len(kinds)]


@dataclass(frozen=True)
class StressCase:
    """One generated case: the seed, its kind, the scene and the controller parameters."""

    seed: int
    kind: ScenarioKind
    scene: Scene
    params: Params


class _Gen:
    """Shared helpers of the generators: the rink, the rng, the frame clock, on-ice clamping."""

    def __init__(self, rng: np.random.Generator, rink: Rink, fps: float, n_frames: int,
                 radius: float) -> None:
        self.rng, self.rink, self.fps, self.n_frames = rng, rink, fps, n_frames
        self.margin = radius + 1e-3  # recorded positions lie on the ice by one radius
        self.radius = radius
        self.t = np.arange(n_frames) / fps

    def ice(self, xy: np.ndarray) -> np.ndarray:
        """Clamp positions (…, 2) onto the ice by at least the margin."""
        xy = np.asarray(xy, dtype=float)
        return self.rink.clamp_inside(xy.reshape(-1, 2), self.margin).reshape(xy.shape)

    def zone_point(self, n: int, x_hi: float | None = None) -> np.ndarray:
        """``n`` uniform points in the defensive half (x up to ``x_hi``), on the ice."""
        hi = self.rink.half_x if x_hi is None else x_hi
        pts = np.column_stack([self.rng.uniform(0.0, hi, n),
                               self.rng.uniform(0.0, self.rink.width, n)])
        return self.ice(pts)

    def spread(self, centre: np.ndarray, n: int, scale: float) -> np.ndarray:
        """``n`` non-overlapping points near ``centre`` (rejection sampling, growing the spread)."""
        out: list[np.ndarray] = []
        gap = 2 * self.radius + 0.05
        s = scale
        while len(out) < n:
            for _ in range(200):
                q = self.ice(centre + self.rng.normal(0.0, s, 2))
                if all(np.hypot(*(q - o)) >= gap for o in out):
                    out.append(q)
                    break
            else:
                s *= 1.5
        return np.array(out).reshape(n, 2)

    def waypoints(self, times: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Piecewise-linear path through ``points`` (W, 2) at ``times`` (W,), on the frame clock."""
        x = np.interp(self.t, times, points[:, 0])
        y = np.interp(self.t, times, points[:, 1])
        return self.ice(np.column_stack([x, y]))

    def wander(self, start: np.ndarray, speed: float, hop: tuple[float, float],
               around: np.ndarray | None = None, reach: float = 8.0) -> np.ndarray:
        """A path from ``start`` through random waypoints, ``hop`` seconds apart, at ``speed``."""
        times, pts = [0.0], [np.asarray(start, dtype=float)]
        while times[-1] < self.t[-1] + 1e-9:
            dt = float(self.rng.uniform(*hop))
            if around is None:
                nxt = pts[-1] + self.rng.normal(0.0, 1.0, 2) * speed * dt
            else:
                nxt = around + self.rng.normal(0.0, reach / 2, 2)
            step = nxt - pts[-1]
            dist = float(np.hypot(*step))
            if dist > speed * dt:
                nxt = pts[-1] + step * (speed * dt / dist)
            times.append(times[-1] + dt)
            pts.append(self.ice(nxt))
        return self.waypoints(np.array(times), np.array(pts))

    def holders(self, att: np.ndarray, p_none: float = 0.15) -> tuple[str | None, ...]:
        """Puck holder per frame: a present attacker, switching every 0.5-1.5 s, sometimes None."""
        m = att.shape[1]
        out: list[str | None] = []
        current: int | None = None
        until = -1.0
        for k, t in enumerate(self.t):
            present = np.flatnonzero(np.all(np.isfinite(att[k]), axis=1))
            if t >= until or current is None or current not in present:
                until = t + float(self.rng.uniform(0.5, 1.5))
                if m == 0 or present.size == 0 or self.rng.random() < p_none:
                    current = None
                else:
                    current = int(self.rng.choice(present))
            out.append(None if current is None else f"A{current + 1}")
        return tuple(out)


# ---------------------------------------------------------------------- the generators
def _through(g: _Gen, n_def: int, n_att: int, d0: np.ndarray) -> np.ndarray:
    tracks = []
    for j in range(n_att):
        aim = d0[j % n_def]
        speed = float(g.rng.uniform(4.0, 10.0))
        ang = float(g.rng.uniform(0.0, 2 * np.pi))
        direction = np.array([np.cos(ang), np.sin(ang)])
        t_hit = float(g.rng.uniform(0.2, 0.8)) * g.t[-1]
        tracks.append(g.ice(aim + np.outer(g.t - t_hit, direction * speed)))
    return np.stack(tracks, axis=1) if tracks else np.zeros((g.n_frames, 0, 2))


def _corner(g: _Gen) -> np.ndarray:
    r = g.rink
    cr = r.corner_radius
    left = g.rng.random() < 0.75
    top = g.rng.random() < 0.5
    cx = cr if left else r.length - cr
    cy = r.width - cr if top else cr
    diag = np.array([-1.0 if left else 1.0, 1.0 if top else -1.0]) / np.sqrt(2.0)
    return g.ice(np.array([cx, cy]) + diag * cr)


def _converge(g: _Gen, n_att: int, target: np.ndarray, jitter: float) -> np.ndarray:
    tracks = []
    for _ in range(n_att):
        start = g.ice(target + g.rng.normal(0.0, 6.0, 2))
        t_arrive = float(g.rng.uniform(0.3, 0.6)) * g.t[-1]
        end = g.ice(target + g.rng.normal(0.0, jitter, 2))
        path = g.waypoints(np.array([0.0, t_arrive]), np.array([start, end]))
        late = g.t > t_arrive
        if np.any(late):
            path[late] = g.wander(end, 3.0, (0.1, 0.3), around=target, reach=jitter)[late]
        tracks.append(path)
    return np.stack(tracks, axis=1) if tracks else np.zeros((g.n_frames, 0, 2))


def _board_points(g: _Gen, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points on the defensive half's boards and their inward unit normals."""
    poly = g.rink.outline
    nxt = np.roll(poly, -1, axis=0)
    mids = (poly + nxt) / 2
    edge = nxt - poly
    normal_in = np.column_stack([-edge[:, 1], edge[:, 0]])
    normal_in /= np.hypot(edge[:, 0], edge[:, 1])[:, None]
    ok = np.flatnonzero(mids[:, 0] < g.rink.half_x)
    pick = g.rng.choice(ok, size=n, replace=n > ok.size)
    return mids[pick], normal_in[pick]


def _pinned(g: _Gen, n_def: int, n_att: int) -> tuple[np.ndarray, np.ndarray]:
    """Defenders start against the boards; attackers skate in and pin them there, then leave.

    The pin is a body contact: the attacker stops ``2·radius − c`` from the boards (c up to
    :data:`PIN_SQUEEZE`), a little off the defender's line (up to 0.3 radius to either side),
    and holds 0.5-1.5 s. A recorded path that went on through a defender trapped against the
    boards could not be resolved by any physics that keeps recorded attackers on their path.
    """
    walls, inward = _board_points(g, n_def)
    d0 = g.ice(walls + inward * (g.radius + 0.02))
    tracks = []
    for j in range(n_att):
        i = j % n_def
        tangent = np.array([-inward[i, 1], inward[i, 0]])
        side = float(g.rng.uniform(-0.3, 0.3)) * g.radius
        depth = 2 * g.radius - float(g.rng.uniform(0.0, PIN_SQUEEZE))
        press = g.ice(walls[i] + inward[i] * depth + tangent * side)
        start = g.ice(press + inward[i] * g.rng.uniform(3.0, 8.0))
        t_hit = float(g.rng.uniform(0.2, 0.5)) * g.t[-1]
        t_leave = t_hit + float(g.rng.uniform(0.5, 1.5))
        out = g.ice(press + inward[i] * 5.0 + tangent * g.rng.normal(0.0, 3.0))
        tracks.append(g.waypoints(np.array([0.0, t_hit, t_leave, t_leave + 1.0]),
                                  np.array([start, press, press, out])))
    att = np.stack(tracks, axis=1) if tracks else np.zeros((g.n_frames, 0, 2))
    return d0, att


def _fast_reversal(g: _Gen, n_att: int) -> np.ndarray:
    tracks = []
    dt = 1.0 / g.fps
    for _ in range(n_att):
        pos = g.zone_point(1)[0]
        ang = float(g.rng.uniform(0.0, 2 * np.pi))
        vel = FAST * np.array([np.cos(ang), np.sin(ang)])
        flip = float(g.rng.uniform(0.2, 0.8))
        path = np.empty((g.n_frames, 2))
        for k in range(g.n_frames):
            path[k] = pos
            if g.t[k] >= flip:
                vel = -vel if g.rng.random() < 0.7 else np.array([-vel[1], vel[0]])
                flip = g.t[k] + float(g.rng.uniform(0.2, 0.8))
            nxt = g.ice(pos + vel * dt)
            if np.hypot(*(nxt - (pos + vel * dt))) > 1e-9:  # hit the boards: bounce back
                vel = -vel
            pos = nxt
        tracks.append(path)
    return np.stack(tracks, axis=1) if tracks else np.zeros((g.n_frames, 0, 2))


def _gaps(g: _Gen, att: np.ndarray, d0: np.ndarray) -> np.ndarray:
    att = att.copy()
    n = g.n_frames
    for j in range(att.shape[1]):
        for _ in range(int(g.rng.integers(1, 4))):
            s = int(g.rng.integers(1, max(2, n - 2)))
            e = min(n, s + int(g.rng.uniform(0.1, 1.5) * g.fps) + 1)
            att[s:e, j] = np.nan
            if e < n and g.rng.random() < 0.5:  # re-enter on top of a defender, then skate off
                drop = d0[int(g.rng.integers(len(d0)))]
                shift = g.ice(drop) - att[e, j]
                fade = np.clip(1.0 - (np.arange(n - e)) / max(1.0, 0.5 * g.fps), 0.0, 1.0)
                att[e:, j] = g.ice(att[e:, j] + fade[:, None] * shift)
    return att


def generate(seed: int, max_players: int = MAX_PER_TEAM, duration: float = 4.0,
             radius: float = 0.4) -> StressCase:
    """The stress case of ``seed``: deterministic (``default_rng(seed)`` is the only randomness).

    Args:
        seed: any integer >= 0; it picks the kind (:meth:`ScenarioKind.for_seed`) and the rest.
        max_players: largest team size, 1..10 (``crowd`` uses exactly this many per side).
        duration: scene length [s].
        radius: player radius [m]; recorded positions stay this far inside the boards.
    """
    if not (isinstance(seed, int) and seed >= 0):
        raise ConfigError(f"stress seed: must be an integer >= 0, got {seed!r}")
    if not (isinstance(max_players, int) and 1 <= max_players <= MAX_PER_TEAM):
        raise ConfigError(f"--players: must be an integer in 1..{MAX_PER_TEAM}, "
                          f"got {max_players!r}")
    if not (np.isfinite(duration) and 0.1 <= duration <= 60.0):
        raise ConfigError(f"--duration: must be in [0.1, 60] seconds, got {duration!r}")
    kind = ScenarioKind.for_seed(seed)
    rng = np.random.default_rng(seed)
    rink = Rink.from_preset(list(RinkPreset)[int(rng.integers(len(RinkPreset)))])
    fps = float(rng.choice(FPS_CHOICES))
    n_frames = int(round(duration * fps)) + 1
    g = _Gen(rng, rink, fps, n_frames, radius)
    M = max_players
    n_def = M if kind is ScenarioKind.CROWD else int(rng.integers(1, M + 1))
    n_att = M if kind is ScenarioKind.CROWD else int(rng.integers(1, M + 1))
    if kind is ScenarioKind.NO_HOLDER and rng.random() < 0.25:
        n_att = 0
    d0 = g.spread(g.zone_point(1)[0], n_def, 4.0)
    goal = np.array(rink.goal_point)
    if kind is ScenarioKind.THROUGH:
        att = _through(g, n_def, n_att, d0)
    elif kind is ScenarioKind.CORNER_PILEUP:
        corner = _corner(g)
        d0 = g.spread(corner, n_def, 1.5)
        att = _converge(g, n_att, corner, 1.5)
    elif kind is ScenarioKind.NET_PILEUP:
        net = g.ice(np.array([rink.goal_line + 1.0, rink.width / 2]))
        d0 = g.spread(net, n_def, 1.5)
        att = _converge(g, n_att, net, 2.0)
    elif kind is ScenarioKind.PINNED:
        d0, att = _pinned(g, n_def, n_att)
    elif kind is ScenarioKind.FAST_REVERSAL:
        att = _fast_reversal(g, n_att)
    else:
        starts = g.zone_point(n_att)
        att = np.stack([g.wander(s, float(rng.uniform(2.0, 8.0)), (0.3, 1.0)) for s in starts],
                       axis=1) if n_att else np.zeros((n_frames, 0, 2))
        if kind is ScenarioKind.GAPS:
            att = _gaps(g, att, d0)
        if kind is ScenarioKind.HOLDER_ON_GOAL and n_att:
            att[:, 0] = goal  # the holder on the goal point, the whole scene
            if n_att > 1:
                k = int(rng.integers(n_frames // 4, n_frames // 2 + 1))
                att[k:, 1] = goal  # a receiver arrives on top of it: l = 0
    if kind is ScenarioKind.NO_HOLDER:
        holder: tuple[str | None, ...] = (None,) * n_frames
    elif kind is ScenarioKind.HOLDER_ON_GOAL and n_att:
        holder = ("A1",) * n_frames
    else:
        holder = g.holders(att)
    ids = tuple(f"A{j + 1}" for j in range(n_att))
    scene = Scene(
        name=f"stress-{seed}-{kind.value}",
        description=f"generated stress scene, seed {seed}, kind {kind.value}",
        provenance=f"rink_sim.stress.scenes.generate(seed={seed}, max_players={M}, "
                   f"duration={duration:g})",
        rink=rink, fps=fps, n_defenders=n_def, attacker_ids=ids,
        attackers=att.reshape(n_frames, n_att, 2),
        attacker_interpolated=np.zeros((n_frames, n_att), dtype=bool),
        puck_holder=holder, defenders_initial=d0,
    )
    params = Params(
        p=float(rng.choice([0.5, 2.0, 10.0])),
        clamp_mode=ClampMode(str(rng.choice([m.value for m in ClampMode]))),
        solver=CbfSolver.PIQP if rng.random() < 0.25 else CbfSolver.CLOSED_FORM,
    )
    return StressCase(seed, kind, scene, params)
