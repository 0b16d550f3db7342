"""Fast reads and writes of pymunk bodies' position, velocity and force.

The hot loops of :mod:`rink_sim.sim.world` touch every body several times per physics step;
pymunk's ``Body`` properties build a ``Vec2d`` for every read. These helpers call the same
Chipmunk functions the properties wrap, so they read and write exactly the same doubles, and fall
back to the properties when pymunk's layout differs.
"""

from __future__ import annotations

import pymunk

try:  # the C functions pymunk's Body properties wrap: the same doubles, without a Vec2d each
    from pymunk._chipmunk import lib as _cp
except ImportError:  # another pymunk layout: the public properties (same numbers, slower)
    _cp = None


def get_pos(body: pymunk.Body) -> tuple[float, float]:
    if _cp is None:
        p = body.position
        return p.x, p.y
    v = _cp.cpBodyGetPosition(body._body)
    return v.x, v.y


def get_vel(body: pymunk.Body) -> tuple[float, float]:
    if _cp is None:
        v = body.velocity
        return v.x, v.y
    c = _cp.cpBodyGetVelocity(body._body)
    return c.x, c.y


def set_vel(body: pymunk.Body, vx: float, vy: float) -> None:
    if _cp is None:
        body.velocity = (vx, vy)
    else:
        _cp.cpBodySetVelocity(body._body, (vx, vy))


def set_force(body: pymunk.Body, fx: float, fy: float) -> None:
    if _cp is None:
        body.force = (fx, fy)
    else:
        _cp.cpBodySetForce(body._body, (fx, fy))
