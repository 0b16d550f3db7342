"""Fast reads and writes of pymunk bodies' position, velocity and force.

The hot loops of :mod:`rink_sim.sim.world` touch every body several times per physics step;
pymunk's ``Body`` properties build a ``Vec2d`` for every read. These helpers call the same
Chipmunk functions the properties wrap, so they read and write exactly the same doubles, and fall
back to the properties when pymunk's layout differs.

* :func:`handle` and :func:`writers`: a body's velocity and force written through a handle taken
  once (Chipmunk's body pointer), without a Python call in between per write.
* :class:`SpaceState`: every body's position and velocity in one Chipmunk call
  (``pymunk.batch``), as one flat list of Python floats; :class:`PlayerIndex`: where the
  defenders and the attackers present sit in it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pymunk

try:  # the C functions pymunk's Body properties wrap: the same doubles, without a Vec2d each
    from pymunk._chipmunk import lib as _cp
except ImportError:  # another pymunk layout: the public properties (same numbers, slower)
    _cp = None

_batch: Any
try:  # one call for many bodies (pymunk >= 7.1; "experimental" upstream, hence the fallback)
    from pymunk import batch as _batch
except ImportError:
    _batch = None


# ---------------------------------------------------------------- handles
def handle(body: pymunk.Body) -> Any:
    """What :func:`writers`' functions write through: Chipmunk's body pointer,
    or the body itself when the C functions are not reachable."""
    return body if _cp is None else body._body


def _set_vel_prop(body: pymunk.Body, v: tuple[float, float]) -> None:
    body.velocity = v


def _set_force_prop(body: pymunk.Body, f: tuple[float, float]) -> None:
    body.force = f


def writers() -> tuple[Callable[[Any, tuple[float, float]], None],
                       Callable[[Any, tuple[float, float]], None]]:
    """``(set_vel_h, set_force_h)``: ``set_vel_h(handle(body), (vx, vy))`` writes what
    ``body.velocity = (vx, vy)`` would, likewise the force (looked up at each call, so a
    patched ``_cp`` takes effect)."""
    if _cp is None:
        return _set_vel_prop, _set_force_prop
    return _cp.cpBodySetVelocity, _cp.cpBodySetForce


Live = tuple[pymunk.Body, Any, float, float, int]
"""An attacker present in a frame: body, handle, target x and y, offset in SpaceState's list."""


def place(live: Sequence[Live], space: pymunk.Space) -> None:
    """Put every attacker of ``live`` exactly on its target (at a frame's end)."""
    for body, _, tx, ty, _ in live:
        body.position = (tx, ty)
        space.reindex_shapes_for_body(body)


# ---------------------------------------------------------------- every body at once
class SpaceState:
    """Positions and velocities of every body in ``space``, read in one call.

    :meth:`read` returns one flat list of Python floats, ``x, y, vx, vy`` per body in an order
    of its own; :meth:`offsets` says where each body's four values start. The order is the
    space's native one (``pymunk.batch``), which adding or removing bodies changes: call
    :meth:`refresh` after any such change, before the next :meth:`read`. The doubles are the
    ones the bodies' properties return.
    """

    def __init__(self, space: pymunk.Space) -> None:
        self.space = space
        self._index: dict[int, int] = {}
        self._bodies: list[pymunk.Body] = []
        self._state_fields: Any = None
        if _batch is not None:
            fields = _batch.BodyFields
            self._state_fields = fields.POSITION | fields.VELOCITY
            self._id_fields = fields.BODY_ID
            self._buf = _batch.Buffer()
            self._ids = _batch.Buffer()
            layout = _batch.get_body_layout(self._state_fields)
            if (layout[fields.POSITION], layout[fields.VELOCITY]) != ((0, 2), (2, 2)):
                self._state_fields = None  # a layout this class does not know: per body
        self._direct = self._direct_reader() if self.batched else None
        self.refresh()

    def _direct_reader(self) -> Callable[[], list[float]] | None:
        """:meth:`read` without ``pymunk.batch.get_space_bodies``' per-call set-up: the very
        Chipmunk iteration it runs, on a request built once (None when pymunk's internals are
        not the ones this was written against: then the public call)."""
        try:
            from pymunk._chipmunk import ffi, lib

            data = ffi.new("pmBatchedData *")
            data.fields = self._state_fields.value
            data.floatArray = self._buf._float_arr
            data.intArray = self._buf._int_arr
            each, space = lib.cpSpaceEachBody, self.space._space
            func = ffi.addressof(lib, "pmSpaceBodyGetIteratorFuncBatched")
            floats, unpack = self._buf._float_arr, ffi.unpack
        except Exception:  # any other layout: the public API
            return None

        def read() -> list[float]:
            floats.num = 0
            each(space, func, data)
            return unpack(floats.arr, floats.num)  # type: ignore[no-any-return]

        return read

    @property
    def batched(self) -> bool:
        """True when one Chipmunk call reads every body (``pymunk.batch``)."""
        return _batch is not None and self._state_fields is not None

    def refresh(self) -> None:
        """Learn the order :meth:`read` returns the bodies in (after bodies came or went)."""
        if self.batched:
            self._ids.clear()
            _batch.get_space_bodies(self.space, self._id_fields, self._ids)
            order = memoryview(self._ids.int_buf()).cast("P").tolist()
            self._index = {bid: i for i, bid in enumerate(order)}
        else:
            self._bodies = list(self.space.bodies)
            self._index = {id(b): i for i, b in enumerate(self._bodies)}

    def offsets(self, bodies: Sequence[pymunk.Body]) -> list[int]:
        """Where each of ``bodies`` (all in the space) starts in :meth:`read`'s list."""
        key: Callable[[pymunk.Body], int] = (
            (lambda b: b.id) if self.batched else id  # type: ignore[assignment]
        )
        return [4 * self._index[key(b)] for b in bodies]

    def read(self) -> list[float]:
        """``[x, y, vx, vy]`` of every body, concatenated, in :meth:`refresh`'s order."""
        if self._direct is not None:
            return self._direct()
        if self.batched:
            buf = self._buf
            buf.clear()
            _batch.get_space_bodies(self.space, self._state_fields, buf)
            floats: list[Any] = memoryview(buf.float_buf()).cast("d").tolist()  # floats: "d"
            return floats
        out: list[float] = []
        for b in self._bodies:
            p, v = b.position, b.velocity
            out += (p.x, p.y, v.x, v.y)
        return out


class PlayerIndex:
    """Where each player's ``x, y, vx, vy`` start in :class:`SpaceState`'s list: the defenders
    (always in the space) and the attackers, only those present in it (:meth:`learn`)."""

    def __init__(self, state: SpaceState, defenders: Sequence[pymunk.Body],
                 attackers: Sequence[pymunk.Body]) -> None:
        self.state = state
        self.defenders, self.attackers = tuple(defenders), tuple(attackers)
        self.defender: list[int] = []
        """Each defender's offset."""
        self.attacker: list[int] = []
        """Each attacker's offset; -1 for one not in the space."""
        self._js: list[int] = []  # the attackers present
        self._rows: list[int] = []  # their records (offset / 4)

    def learn(self, present: Sequence[bool]) -> None:
        """Relearn the order (after bodies came or went); ``present``: which attackers are in
        the space now."""
        state = self.state
        state.refresh()
        self.defender = state.offsets(self.defenders)
        inside = [b for b, now in zip(self.attackers, present, strict=True) if now]
        where = iter(state.offsets(inside))
        self.attacker = [next(where) if now else -1 for now in present]
        self._js = [j for j, o in enumerate(self.attacker) if o >= 0]
        self._rows = [self.attacker[j] // 4 for j in self._js]

    def live(self, targets: np.ndarray, present: np.ndarray) -> list[Live]:
        """:data:`Live` of every attacker ``present`` (m,) bool, with its ``targets`` (m, 2)
        row; the order known is :meth:`learn`'s."""
        tl = targets.tolist()
        off, bodies = self.attacker, self.attackers
        return [(bodies[j], handle(bodies[j]), tl[j][0], tl[j][1], off[j])
                for j, now in enumerate(present.tolist()) if now]

    def defender_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The defenders' positions and velocities now, each (n, 2)."""
        st, off = self.state.read(), self.defender
        pos = np.array([(st[o], st[o + 1]) for o in off], dtype=float).reshape(-1, 2)
        vel = np.array([(st[o + 2], st[o + 3]) for o in off], dtype=float).reshape(-1, 2)
        return pos, vel

    def attacker_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The attackers' positions and velocities now, each (m, 2); NaN rows for those not in
        the space."""
        m = len(self.attackers)
        pos = np.full((m, 2), np.nan)
        vel = np.full((m, 2), np.nan)
        if self._rows:
            rows = np.array(self.state.read(), dtype=float).reshape(-1, 4)[self._rows]
            pos[self._js] = rows[:, :2]
            vel[self._js] = rows[:, 2:]
        return pos, vel
