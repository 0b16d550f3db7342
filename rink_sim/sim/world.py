"""The pymunk world: boards, goal frames, players and the defenders' force controllers.

Physics (pymunk 7, Chipmunk2D) runs at a fixed timestep ``dt = frame_dt / substeps`` with
``substeps = ceil(frame_dt / max_dt)``; the controller runs once per control frame.

* **Boards**: static segments along :attr:`rink_sim.sim.rink.Rink.outline`, each edge offset
  OUTWARD by the board radius ``R_b``, so the inner face of the boards is exactly the outline
  polygon (the controller's ice Q) and the boards are ``2·R_b`` thick.
* **Goal frames**: static segments (two sides and the back) from :meth:`Rink.goal_frames`.
* **Defenders**: dynamic circles (radius 0.4 m, 85 kg). Each physics step the force controller
  applies ``F = m·(u_cmd − v)/τ + m·v·(1 − d)/dt`` clamped to ``|F| ≤ m·a_max``, where
  ``d = damping**dt`` is the ice drag of one step. The drag term cancels the drag exactly, so an
  unsaturated controller is the discrete first-order lag ``v ← v + (dt/τ)(u_cmd − v)`` (velocity
  after τ ≈ 1 − 1/e of a step); a saturated one ramps by ``a_max`` per second less the drag.
  After every step the body's velocity is clamped explicitly to ``|v| ≤ vmax``: a
  ``velocity_func`` is not enough, because Chipmunk applies contact impulses after it, so a push
  from an attacker would otherwise exceed the cap.
* **Attackers**: kinematic circles (infinite mass) driven along their recorded positions. Each
  substep sets ``v = (target − pos) / (time left in the frame)``: a straight, constant-speed path
  that reaches the recorded point at the control instant (the position is then set exactly to it).
  Kinematic bodies push defenders but do not collide with static shapes, so recorded targets are
  first clamped onto the ice with margin ``radius`` (:meth:`Rink.clamp_inside`); the clamped region
  is convex, so the straight path between two clamped targets stays on the ice too. An absent
  attacker (NaN target) is removed from the space at the start of the frame and re-added, at rest,
  at its target when it reappears.
* **Non-tunnelling**: a free defender moves at most ``vmax·dt`` per step (velocity cap); in
  contact, Chipmunk's impulses and position correction act before the cap, so every step's move
  is also capped at ``max_step`` (0.1 m, :attr:`World.n_step_caps` counts these), and
  :class:`WorldParams` demands ``vmax·max_dt <= 0.1·(radius + min(R_b, goal_post_radius))``: a
  defender can never step past a board's or post's centre line within one step (at the defaults
  0.0125 m per step against 0.45 m). Collision slop is 5 mm (pymunk's default 0.1 is meant for
  pixels). As a last safety net for a defender squeezed between a kinematic attacker (infinite mass)
  and the boards, any defender whose centre comes closer than ``radius − squeeze_tolerance`` to the
  boards is projected back (:attr:`World.n_projections` counts these) and its outward velocity is
  removed. Every defender centre therefore stays inside the outline by ``radius −
  squeeze_tolerance``.
* **Determinism**: bodies are created and stepped in index order; no clock, no randomness, no
  dict/set iteration. Same inputs give bit-identical states.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pymunk

from rink_sim.errors import ConfigError, SimulationError
from rink_sim.sim.bodies import Live, PlayerIndex, SpaceState, handle, place, writers
from rink_sim.sim.physics import WorldParams
from rink_sim.sim.rink import Rink


class World:
    """Boards, goal frames, ``n_defenders`` dynamic defenders and one kinematic body per attacker.

    Args:
        rink: the rink (its outline becomes the boards).
        n_defenders: number of defenders (>= 1).
        attacker_ids: one id per attacker, in the scene's order; attackers start absent.
        params: physics parameters.
    """

    def __init__(
        self,
        rink: Rink,
        n_defenders: int,
        attacker_ids: Sequence[str],
        params: WorldParams | None = None,
    ) -> None:
        if n_defenders < 1:
            raise ConfigError(f"n_defenders: must be >= 1, got {n_defenders}")
        self.rink = rink
        self.params = p = params if params is not None else WorldParams()
        self.attacker_ids = tuple(attacker_ids)
        space = pymunk.Space()
        space.damping = p.damping
        space.collision_slop = p.collision_slop
        space.iterations = p.iterations
        space.collision_bias = (1.0 - p.overlap_correction) ** (1.0 / p.max_dt)
        space.solver_mode = pymunk.SolverMode.BASELINE  # pinned: a later default may change
        self.space = space
        self._add_statics()
        moment = pymunk.moment_for_circle(p.mass, 0.0, p.radius)
        self.defender_bodies: tuple[pymunk.Body, ...] = tuple(
            self._add_circle(pymunk.Body(p.mass, moment))
            for _ in range(n_defenders)
        )
        self.attacker_bodies: tuple[pymunk.Body, ...] = tuple(
            pymunk.Body(body_type=pymunk.Body.KINEMATIC) for _ in self.attacker_ids
        )
        self._attacker_shapes = tuple(self._circle(b) for b in self.attacker_bodies)
        self._present = [False] * len(self.attacker_ids)
        self.max_force_applied = 0.0
        """Largest force magnitude the controllers applied so far [N] (<= params.force_bound)."""
        self.n_projections = 0
        """How often the squeeze safety net had to put a defender back on the ice."""
        self.n_step_caps = 0
        """How often a defender's move in one physics step had to be shortened to ``max_step``."""
        self._safe_margin = p.radius - p.squeeze_tolerance
        self._safe_test = rink.unchanged_box(self._safe_margin)
        """The squeeze net's quick test (:meth:`_enforce_limits`): inside the core box
        ``[lo, hi_x] × [lo, hi_y]`` stretched along x or along y by the corner disc."""
        self._def_handles = [handle(b) for b in self.defender_bodies]
        self._state = SpaceState(space)
        self._index = PlayerIndex(self._state, self.defender_bodies, self.attacker_bodies)
        self._def_off: list[int] = []  # PlayerIndex.defender, kept at hand
        self._order_stale = True
        self._refresh()

    # ------------------------------------------------------------------ construction
    def _add_statics(self) -> None:
        p, body = self.params, self.space.static_body
        outline = self.rink.outline
        nxt = np.roll(outline, -1, axis=0)
        for a, b in zip(outline, nxt, strict=True):
            edge = b - a
            normal_out = np.array([edge[1], -edge[0]]) / np.hypot(*edge)  # CCW: right is outside
            off = normal_out * p.board_radius
            seg = pymunk.Segment(body, tuple(a + off), tuple(b + off), p.board_radius)
            seg.elasticity, seg.friction = p.board_elasticity, p.board_friction
            self.space.add(seg)
        for frame in self.rink.goal_frames():
            for a, b in zip(frame[:-1], frame[1:], strict=True):
                seg = pymunk.Segment(body, tuple(a), tuple(b), p.goal_post_radius)
                seg.elasticity, seg.friction = p.board_elasticity, p.board_friction
                self.space.add(seg)

    def _circle(self, body: pymunk.Body) -> pymunk.Circle:
        p = self.params
        shape = pymunk.Circle(body, p.radius)
        shape.elasticity, shape.friction = p.player_elasticity, p.player_friction
        return shape

    def _add_circle(self, body: pymunk.Body) -> pymunk.Body:
        self.space.add(body, self._circle(body))
        return body

    @property
    def bodies(self) -> tuple[pymunk.Body, ...]:
        """Every player body: the defenders, then the attackers (present or not)."""
        return self.defender_bodies + self.attacker_bodies

    @property
    def speed_cap(self) -> float:
        """The defenders' speed cap [m/s]: ``vmax`` for the disc."""
        return self.params.vmax

    @property
    def attackers_present(self) -> np.ndarray:
        """(m,) bool: which attackers are in the space now."""
        return np.array(self._present, dtype=bool)

    # ------------------------------------------------------------------ placement
    def set_defender_positions(self, pos: np.ndarray) -> None:
        """Place the defenders at ``pos`` (n, 2), at rest.

        Raises:
            ConfigError: wrong shape, or a position not on the ice by at least one player radius.
        """
        pos = self._array(pos, (len(self.defender_bodies), 2), "defender positions")
        ok = self.rink.contains(pos, margin=self._safe_margin)
        if not np.all(ok):
            i = int(np.flatnonzero(~ok)[0])
            raise ConfigError(
                f"defender {i} position {pos[i].tolist()}: must be on the ice, at least "
                f"{self._safe_margin} m inside the boards of rink {str(self.rink.preset)!r}"
            )
        for body, xy in zip(self.defender_bodies, pos, strict=True):
            body.position = (float(xy[0]), float(xy[1]))
            body.velocity = (0.0, 0.0)
            self.space.reindex_shapes_for_body(body)

    def set_attacker_positions(self, pos: np.ndarray) -> None:
        """Place the attackers at ``pos`` (m, 2), at rest; NaN rows make an attacker absent.

        Positions off the ice are clamped onto it (margin one player radius).
        """
        pos = self._array(pos, (len(self.attacker_bodies), 2), "attacker positions", nan_ok=True)
        present = np.all(np.isfinite(pos), axis=1)
        clamped = self.rink.clamp_inside(pos, self.params.radius)
        for j, body in enumerate(self.attacker_bodies):
            self._set_present(j, bool(present[j]))
            if present[j]:
                body.position = (float(clamped[j, 0]), float(clamped[j, 1]))
                body.velocity = (0.0, 0.0)
                self.space.reindex_shapes_for_body(body)

    # ------------------------------------------------------------------ state
    def defender_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Defenders' positions and velocities, each (n, 2)."""
        self._refresh(always=False)
        return self._index.defender_arrays()

    def attacker_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Attackers' positions and velocities, each (m, 2); NaN rows for absent attackers."""
        self._refresh(always=False)
        return self._index.attacker_arrays()

    # ------------------------------------------------------------------ stepping
    def _begin_frame(self, u_cmd: np.ndarray, attacker_targets: np.ndarray, frame_dt: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float]:
        """Checks a frame's inputs and places attackers that come into view: ``(u, targets,
        present, substeps, dt)`` for :meth:`step_frame` (every body model shares this)."""
        p = self.params
        if not (math.isfinite(frame_dt) and frame_dt > 0):
            raise ConfigError(f"frame_dt: must be finite and > 0, got {frame_dt}")
        u = self._array(u_cmd, (len(self.defender_bodies), 2), "defender commands")
        targets = self._array(
            attacker_targets, (len(self.attacker_bodies), 2), "attacker targets", nan_ok=True
        )
        present = np.isfinite(targets).all(axis=1)
        targets = self.rink.clamp_inside(targets, p.radius)
        was = self._present
        for j, now in enumerate(present.tolist()):
            if now != was[j]:  # comes into view (placed at its target, at rest) or leaves it
                if now:
                    body = self.attacker_bodies[j]
                    body.position = (float(targets[j, 0]), float(targets[j, 1]))
                    body.velocity = (0.0, 0.0)
                self._set_present(j, now)
        n = p.substeps(1.0 / frame_dt)
        return u, targets, present, n, frame_dt / n

    def step_frame(
        self,
        u_cmd: np.ndarray,
        attacker_targets: np.ndarray,
        frame_dt: float,
        observer: Callable[[World], None] | None = None,
    ) -> None:
        """Advance one control frame of ``frame_dt`` seconds in ``substeps`` fixed physics steps.

        Args:
            u_cmd: (n, 2) velocity commands [m/s] the defenders' force controllers track.
            attacker_targets: (m, 2) recorded attacker positions at the end of the frame; NaN rows
                for attackers absent then.
            frame_dt: the control period [s] (1 / fps).
            observer: called with the world after every physics step (tests, diagnostics).

        Raises:
            SimulationError: a non-finite command, or a defender state turned non-finite.
        """
        p = self.params
        u, targets, present, n, dt = self._begin_frame(u_cmd, attacker_targets, frame_dt)
        drag = (1.0 - p.damping**dt) / dt  # velocity fraction the ice takes per second of step
        f_max, mass, tau = p.force_bound, p.mass, p.tau
        # Python floats throughout: the same IEEE operations in the same order as the numpy
        # scalars they replace, without numpy's per-call overhead (this loop runs substeps times
        # per frame); every body's state is read in one call per step (SpaceState), the
        # present attackers are listed once per frame, not tested per substep
        live = self._live_attackers(targets, present)
        set_vel, set_force = writers()
        cmds = u.tolist()
        handles = self._def_handles
        st, pos, vel = self._defender_state()
        step, hypot = self.space.step, math.hypot
        peak = self.max_force_applied
        for k in range(n):
            left = (n - k) * dt
            for _, h, tx, ty, o in live:
                set_vel(h, ((tx - st[o]) / left, (ty - st[o + 1]) / left))
            for h, (vx, vy), (ux, uy) in zip(handles, vel, cmds, strict=True):
                fx = mass * ((ux - vx) / tau + vx * drag)
                fy = mass * ((uy - vy) / tau + vy * drag)
                f = hypot(fx, fy)
                if f > f_max:
                    fx, fy, f = fx * f_max / f, fy * f_max / f, f_max
                if f > peak:
                    peak = f
                set_force(h, (fx, fy))
            self.max_force_applied = peak
            step(dt)
            st = self._state.read()
            pos, vel = self._enforce_limits(pos, st)
            if observer is not None:
                observer(self)  # it may move them
                st, pos, vel = self._reread()
                peak = self.max_force_applied
        place(live, self.space)

    def _live_attackers(self, targets: np.ndarray, present: np.ndarray) -> list[Live]:
        """:meth:`PlayerIndex.live` after attackers came or went in :meth:`_begin_frame`."""
        self._refresh(always=False)
        return self._index.live(targets, present)

    def _refresh(self, always: bool = True) -> None:
        """Learn where the defenders sit in :class:`SpaceState`'s list after bodies came or
        went (``always=False``: only when :meth:`_set_present` added or removed one since)."""
        if always or self._order_stale:
            self._index.learn(self._present)
            self._def_off = self._index.defender
            self._order_stale = False

    def _reread(self) -> tuple[list[float], list[tuple[float, float]],
                               list[tuple[float, float]]]:
        """:meth:`_defender_state` after an observer ran (it may have moved or swapped bodies)."""
        self._refresh()
        return self._defender_state()

    def _defender_state(self) -> tuple[list[float], list[tuple[float, float]],
                                       list[tuple[float, float]]]:
        """Every body's state in one read, and the defenders' positions and velocities."""
        st = self._state.read()
        off = self._def_off
        return st, [(st[o], st[o + 1]) for o in off], [(st[o + 2], st[o + 3]) for o in off]

    def _enforce_limits(
        self, before: list[tuple[float, float]], state: list[float] | None = None
    ) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
        """Speed cap (explicit, after contact impulses), per-step move cap, squeeze safety net.

        ``before``: the defenders' positions before the step; ``state``: :class:`SpaceState`'s
        list read after it (read here when omitted). Returns the defenders' positions and
        velocities after the limits."""
        if state is None:
            self._refresh()
            state = self._state.read()
        vmax, max_step = self.speed_cap, self.params.max_step
        lo, hi_x, hi_y, lo_r, hx_r, hy_r = self._safe_test
        isfinite, hypot = math.isfinite, math.hypot
        set_vel = writers()[0]
        handles = self._def_handles
        pos: list[tuple[float, float]] = []
        vel: list[tuple[float, float]] = []
        inside = True
        for i, (o, h, (x0, y0)) in enumerate(zip(self._def_off, handles, before, strict=True)):
            vx, vy = state[o + 2], state[o + 3]
            if not (isfinite(vx) and isfinite(vy)):
                raise SimulationError(f"defender {i}: non-finite velocity ({vx}, {vy})")
            speed = hypot(vx, vy)
            if speed > vmax:
                vx, vy = vx * vmax / speed, vy * vmax / speed
                set_vel(h, (vx, vy))
            x, y = state[o], state[o + 1]
            step = hypot(x - x0, y - y0)
            if step > max_step:
                x, y = x0 + (x - x0) * max_step / step, y0 + (y - y0) * max_step / step
                body = self.defender_bodies[i]
                body.position = (x, y)
                self.space.reindex_shapes_for_body(body)
                self.n_step_caps += 1
            pos.append((x, y))
            vel.append((vx, vy))
            # surely in the safe region (Rink.clamp_inside with the squeeze margin) by more than
            # 1e-9 m: the core box stretched along x or along y by the corner disc's radius;
            # False is no verdict: clamp_inside decides below
            if inside and not ((lo <= x <= hi_x and lo_r <= y <= hy_r)
                               or (lo <= y <= hi_y and lo_r <= x <= hx_r)):
                inside = False
        if inside:  # every centre is where Rink.clamp_inside would leave it unchanged
            return pos, vel
        arr = np.array(pos, dtype=float)
        safe = self.rink.clamp_inside(arr, self._safe_margin)
        moved = np.flatnonzero(np.any(safe != arr, axis=1))
        for i in moved.tolist():
            body = self.defender_bodies[i]
            out = arr[i] - safe[i]
            normal = out / np.hypot(*out)
            v = np.array(tuple(body.velocity))
            v -= max(0.0, float(v @ normal)) * normal
            body.position = (float(safe[i, 0]), float(safe[i, 1]))
            body.velocity = (float(v[0]), float(v[1]))
            self.space.reindex_shapes_for_body(body)
            self.n_projections += 1
            pos[i] = (float(safe[i, 0]), float(safe[i, 1]))
            vel[i] = (float(v[0]), float(v[1]))
        return pos, vel

    # ------------------------------------------------------------------ helpers
    def _set_present(self, j: int, present: bool) -> None:
        if present == self._present[j]:
            return
        body, shape = self.attacker_bodies[j], self._attacker_shapes[j]
        if present:
            self.space.add(body, shape)
        else:
            self.space.remove(body, shape)
        self._present[j] = present
        self._order_stale = True  # the space's body order changed (SpaceState)

    @staticmethod
    def _array(
        value: np.ndarray, shape: tuple[int, int], what: str, nan_ok: bool = False
    ) -> np.ndarray:
        arr = np.asarray(value, dtype=float)
        if arr.size == 0 and shape[0] == 0:
            return arr.reshape(shape)
        if arr.shape != shape:
            raise ConfigError(f"{what}: expected shape {shape}, got {arr.shape}")
        if (not np.isinf(arr).any()) if nan_ok else bool(np.isfinite(arr).all()):
            return arr
        bad = np.isinf(arr) if nan_ok else ~np.isfinite(arr)
        if np.any(bad):
            row = int(np.flatnonzero(np.any(bad, axis=1))[0])
            allowed = "finite numbers or NaN for absent" if nan_ok else "finite numbers"
            raise SimulationError(f"{what}: row {row} is {arr[row].tolist()}; allowed: {allowed}")
        return arr
