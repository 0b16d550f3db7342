"""The world with skating defenders: :class:`World`'s bodies, boards and attackers, with each
defender's force chosen by :class:`~rink_sim.sim.skater.SkaterControl` instead of the disc's
force controller.

Differences from the disc world (everything else — contacts, the per-step move cap, the squeeze
safety net, the attackers' kinematics — is :class:`World`'s own code):

* the defenders' force is the skater's (heading, strides, edges, stop; :mod:`rink_sim.sim.skater`);
* the space's flat damping does not act on the defenders: their glide friction and air drag
  are physical forces instead;
* the speed cap is the skater's safety cap ``skating.v_cap`` (10 m/s, above any skater's top
  speed: only contact pushes can reach it), not the paper's 3 m/s: a defence commanding more than
  3 m/s meets the skater's real limits. ``WorldParams`` checks the cap against the non-tunnelling
  bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pymunk

from rink_sim.sim.bodies import place, writers
from rink_sim.sim.rink import Rink
from rink_sim.sim.skater import MODE_NAMES, SkaterControl, wrap
from rink_sim.sim.world import World, WorldParams


def _undamped(body: pymunk.Body, gravity: tuple[float, float], damping: float,
              dt: float) -> None:
    pymunk.Body.update_velocity(body, gravity, 1.0, dt)


class SkaterWorld(World):
    """:class:`World` whose defenders skate (see the module docstring)."""

    def __init__(
        self,
        rink: Rink,
        n_defenders: int,
        attacker_ids: Sequence[str],
        params: WorldParams | None = None,
    ) -> None:
        super().__init__(rink, n_defenders, attacker_ids, params)
        p = self.params
        self.control = SkaterControl(n_defenders, p.skating, p.mass, p.tau)
        for body in self.defender_bodies:
            body.velocity_func = _undamped

    @property
    def speed_cap(self) -> float:
        return self.params.skating.v_cap

    @property
    def headings(self) -> np.ndarray:
        """(n,) body headings [rad], 0 = +x, counter-clockwise."""
        return np.array(self.control.heading, dtype=float)

    def face(self, point: np.ndarray) -> None:
        """Turn every defender's body towards ``point`` (2,) (at rest, before the run)."""
        pos, _ = self.defender_state()
        d = np.asarray(point, float)[None, :] - pos
        self.control.face([math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-9 else math.pi / 2
                           for dx, dy in d])

    def mode_seconds(self, dt: float) -> dict[str, float]:
        """Seconds the defenders spent in each skating mode, summed over defenders."""
        steps = self.control.mode_steps
        return {name: round(sum(s[k] for s in steps) * dt, 6)
                for k, name in enumerate(MODE_NAMES)}

    def step_frame(
        self,
        u_cmd: np.ndarray,
        attacker_targets: np.ndarray,
        frame_dt: float,
        observer: Callable[[World], None] | None = None,
    ) -> None:
        """:meth:`World.step_frame` with the skaters' forces (same arguments and errors)."""
        u, targets, present, n, dt = self._begin_frame(u_cmd, attacker_targets, frame_dt)
        control = self.control
        ul = u.tolist()
        live = self._live_attackers(targets, present)
        set_vel, set_force = writers()
        handles = self._def_handles
        st, pos, vel = self._defender_state()
        step, hypot = self.space.step, math.hypot
        for k in range(n):
            left = (n - k) * dt
            for _, h, tx, ty, o in live:
                set_vel(h, ((tx - st[o]) / left, (ty - st[o + 1]) / left))
            for i, (h, (vx, vy)) in enumerate(zip(handles, vel, strict=True)):
                fx, fy = control.step(i, vx, vy, ul[i][0], ul[i][1], dt)
                self.max_force_applied = max(self.max_force_applied, hypot(fx, fy))
                set_force(h, (fx, fy))
            step(dt)
            st = self._state.read()
            pos, vel = self._enforce_limits(pos, st)
            if observer is not None:
                observer(self)
                st, pos, vel = self._reread()
        place(live, self.space)


def make_world(rink: Rink, n_defenders: int, attacker_ids: Sequence[str],
               params: WorldParams, skater: bool) -> World:
    """A :class:`SkaterWorld` when ``skater``, else the disc :class:`World`."""
    cls = SkaterWorld if skater else World
    return cls(rink, n_defenders, attacker_ids, params)


__all__ = ["SkaterWorld", "make_world", "wrap"]
