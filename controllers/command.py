"""The paper's comprehensive loop (Alg. 4): one frame's state in, every defender's command out.

Per frame: the density phi from the attackers (eqs. 21-29, Alg. 3), the defenders' Voronoi cells,
their masses and centroids (eqs. 2, 6, 7), ``u_nom = -k (x - cent)`` (eq. 8), the pass-cut pairs
(Alg. 2), the ellipsoidal-CBF filter (eqs. 30-36) for each paired defender, and the speed limit
``|u| <= vmax``. With ``ClampMode.PAPER`` (the default, the paper's order) the limit is a clamp
after the filter; when the clamp turns a command that met the CBF condition into one that does
not, ``Command.clamp_overrode`` says so and the ``controllers`` logger records it at INFO level.
With ``ClampMode.QP`` the limit is part of the filter's QP.

Inputs must be finite: the caller drops absent attackers (and re-indexes the puck holder) before
building a :class:`State`.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from controllers import cbf, passcut
from controllers.coverage import cell_mass_centroid_unchecked, u_nom
from controllers.density import DensityGrid
from controllers.geometry import DensityGeometry
from controllers.params import CbfSolver, ClampMode, Params

logger = logging.getLogger(__name__)

_TOL = 1e-9
"""Slack (m/s, the filter's scaled units) below which the CBF condition counts as violated."""


def _points(name: str, value: object, min_rows: int) -> np.ndarray:
    arr = np.array(value, dtype=float)  # a private copy
    if arr.size == 0 and min_rows == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < min_rows:
        raise ValueError(f"State.{name}: shape {arr.shape}; allowed (k, 2) with k >= {min_rows}")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        raise ValueError(f"State.{name}: non-finite value(s) in rows {np.flatnonzero(bad).tolist()}"
                         "; allowed finite numbers only (drop absent players before the State)")
    arr.setflags(write=False)
    return arr


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class State:
    """What the controller sees at one frame.

    Attributes:
        defenders: (n, 2) defender positions [m], n >= 1 (4 or 5 in a game).
        attackers: (m, 2) positions of the attackers present [m]; m may be 0.
        attacker_vel: (m, 2) their velocities [m/s] (eq. 21's Pdot_i).
        puck_holder: index into ``attackers`` of the puck holder, or None.
        puck: (2,) the puck's position [m] or None. Read only with
            :attr:`Params.puck_in_flight` and no puck holder (the puck in flight, §7.3).
        puck_vel: (2,) the puck's velocity [m/s] (the ellipse end's Xdot_2 of eq. 36); zero
            when omitted; only with ``puck``.

    Raises:
        ValueError: a wrong shape, a non-finite value, a puck holder that is not None or an
            index into ``attackers``, or ``puck_vel`` without ``puck``; the message names the
            field.
    """

    defenders: np.ndarray
    attackers: np.ndarray
    attacker_vel: np.ndarray
    puck_holder: int | None = None
    puck: np.ndarray | None = None
    puck_vel: np.ndarray | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "defenders", _points("defenders", self.defenders, 1))
        set_(self, "attackers", _points("attackers", self.attackers, 0))
        set_(self, "attacker_vel", _points("attacker_vel", self.attacker_vel, 0))
        m = len(self.attackers)
        if self.attacker_vel.shape != self.attackers.shape:
            raise ValueError(f"State.attacker_vel: shape {self.attacker_vel.shape}; allowed "
                             f"{self.attackers.shape}, one row per attacker")
        pu = self.puck_holder
        if pu is not None:
            if isinstance(pu, bool) or not isinstance(pu, int | np.integer):
                raise ValueError(f"State.puck_holder: got {pu!r}; allowed None or an int index")
            if not 0 <= pu < m:
                raise ValueError(f"State.puck_holder: got {pu}; allowed None or 0..{m - 1} "
                                 f"(there are {m} attackers)")
            set_(self, "puck_holder", int(pu))
        if self.puck is None:
            if self.puck_vel is not None:
                raise ValueError("State.puck_vel: given without State.puck; allowed only with a "
                                 "puck position")
            return
        for name in ("puck", "puck_vel"):
            value = getattr(self, name)
            arr = np.zeros(2) if value is None else np.array(value, dtype=float).reshape(-1)
            if arr.shape != (2,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"State.{name}: got {value!r}; allowed a finite (x, y)")
            set_(self, name, _frozen(arr))

    @classmethod
    def trusted(cls, defenders: np.ndarray, attackers: np.ndarray, attacker_vel: np.ndarray,
                puck_holder: int | None = None, puck: np.ndarray | None = None,
                puck_vel: np.ndarray | None = None) -> State:
        """A State of arrays its maker vouches for, without the checks and private copies of
        the constructor: float64, the shapes and finite values the constructor requires,
        ``puck_holder`` an int index or None, ``puck_vel`` given exactly with ``puck``, and
        arrays nobody writes to again (they are made read-only here). The simulation's loop
        builds its states so, from arrays it has just made and checked."""
        state = object.__new__(cls)
        set_ = object.__setattr__
        set_(state, "defenders", _frozen(defenders))
        set_(state, "attackers", _frozen(attackers))
        set_(state, "attacker_vel", _frozen(attacker_vel))
        set_(state, "puck_holder", puck_holder)
        set_(state, "puck", None if puck is None else _frozen(puck))
        set_(state, "puck_vel", None if puck_vel is None else _frozen(puck_vel))
        return state


@dataclass(frozen=True, eq=False)
class Command:
    """The controller's output for one :class:`State`, one row per defender.

    Attributes:
        u: (n, 2) final velocity command [m/s], ``|u| <= vmax``.
        u_nom: (n, 2) coverage command of eq. 8.
        cent: (n, 2) centroid of the defender's Voronoi cell (eq. 7); its own position when the
            cell has no mass.
        mass: (n,) mass of the cell (eq. 6).
        target: (n,) index into the state's attackers of the receiver whose lane the defender
            cuts (Alg. 2), -1 for none.
        h: (n,) ellipsoidal barrier value (eq. 30) for paired defenders, NaN otherwise.
        clamp_overrode: (n,) the speed clamp turned a CBF-feasible command into a violating one.
        qp_failed: (n,) the filter could not solve its problem and used its documented fallback.
    """

    u: np.ndarray
    u_nom: np.ndarray
    cent: np.ndarray
    mass: np.ndarray
    target: np.ndarray
    h: np.ndarray
    clamp_overrode: np.ndarray
    qp_failed: np.ndarray


class Controller:
    """Alg. 4 with its precomputation cached: build once per run, call :meth:`command` per frame.

    Args:
        params: the paper's parameters (default :class:`Params`).
        outline: (K, 2) ice outline Q (default: the paper rink's).
        geometry: the density constants on this rink (default: the paper's).
    """

    def __init__(
        self,
        params: Params | None = None,
        outline: np.ndarray | None = None,
        geometry: DensityGeometry | None = None,
    ) -> None:
        self.params = params if params is not None else Params()
        self.grid = DensityGrid(outline, self.params, geometry)
        self.geometry = self.grid.geometry
        self._goal = np.asarray(self.geometry.goal, dtype=float)
        self._phi = self.grid.empty()
        self._has_phi = False

    @property
    def last_phi(self) -> np.ndarray | None:
        """A copy of phi (ny, nx) of the latest :meth:`command` (grid: ``self.grid.layout``)."""
        return self._phi.copy(order="K") if self._has_phi else None

    def _in_house(self, points: np.ndarray) -> np.ndarray:
        """:meth:`DensityGeometry.in_house` (eqs. 24-26) on plain floats, the same arithmetic:
        a handful of players per frame costs less this way than in numpy calls."""
        (cx, cy), r2 = self.geometry.house_centre, self.geometry.house_radius**2
        (a1, b1, c1), (a2, b2, c2) = self.geometry.house_lines
        return np.array([
            (px - cx) ** 2 + (py - cy) ** 2 <= r2 and a1 * px + b1 * py + c1 >= 0
            and a2 * px + b2 * py + c2 >= 0
            for px, py in points.tolist()
        ], dtype=bool).reshape(len(points))

    @staticmethod
    def _source(state: State, pu: int) -> tuple[np.ndarray, np.ndarray]:
        """X2 and V2 of eq. 36: the puck holder's (``pu >= 0``), else the puck in flight's."""
        if pu >= 0:
            return state.attackers[pu], state.attacker_vel[pu]
        assert state.puck is not None and state.puck_vel is not None
        return state.puck, state.puck_vel

    @staticmethod
    def _pair_rows(
        state: State, di: int, ai: int, pu: int
    ) -> tuple[cbf.Vec, cbf.Vec, cbf.Vec, cbf.Vec, cbf.Vec]:
        """X, X1, X2, V1, V2 of eq. 36 for defender ``di`` cutting attacker ``ai``, as floats
        (``pu`` -1: X2 and V2 are the puck's)."""
        x, att, vel = state.defenders, state.attackers, state.attacker_vel
        x2, v2 = Controller._source(state, pu)
        return (
            (float(x[di, 0]), float(x[di, 1])), (float(att[ai, 0]), float(att[ai, 1])),
            (float(x2[0]), float(x2[1])), (float(vel[ai, 0]), float(vel[ai, 1])),
            (float(v2[0]), float(v2[1])),
        )

    def _filter(
        self, pairs: list[tuple[int, int]], state: State, pu: int, un: np.ndarray, u: np.ndarray,
        target: np.ndarray, h: np.ndarray, failed: np.ndarray, held: dict[int, bool],
    ) -> None:
        """The CBF filter (eq. 36) for each pass-cut pair, written into the per-defender rows."""
        prm = self.params
        x, att, vel = state.defenders, state.attackers, state.attacker_vel
        if prm.solver is CbfSolver.CLOSED_FORM and prm.clamp_mode is not ClampMode.QP:
            for di, ai in pairs:  # the product's path: plain floats, inputs validated by State
                u0, u1, hv, slack, _, bad = cbf.cbf_filter_unchecked(
                    (float(un[di, 0]), float(un[di, 1])), *self._pair_rows(state, di, ai, pu),
                    prm.d, prm.alpha_gain)
                u[di, 0], u[di, 1] = u0, u1
                target[di], h[di], failed[di], held[di] = ai, hv, bad, slack >= -_TOL
            return
        vmax = prm.vmax if prm.clamp_mode is ClampMode.QP else None
        x2, v2 = self._source(state, pu)
        for di, ai in pairs:
            res = cbf.cbf_filter(un[di], x[di], att[ai], x2, vel[ai], v2, prm.d,
                                 prm.alpha_gain, vmax, prm.solver)
            u[di] = res.u
            target[di] = ai
            h[di] = res.h
            failed[di] = res.failed
            held[di] = res.constraint >= -_TOL

    def command(self, state: State) -> Command:
        """Alg. 4 for one frame."""
        prm = self.params
        x, att, vel, pu = state.defenders, state.attackers, state.attacker_vel, state.puck_holder
        n = len(x)
        # the puck in flight stands in for the holder only when asked (Params.puck_in_flight)
        flight = state.puck if pu is None and prm.puck_in_flight else None
        if flight is None:
            phi = self.grid.phi_unchecked(att, vel, pu, self._phi)  # State validated its arrays
        else:
            phi = self.grid.phi_unchecked(att, vel, None, self._phi, flight)
        self._has_phi = True
        mass, cent = cell_mass_centroid_unchecked(self.grid.layout, phi, x)
        un = u_nom(x, cent, prm.k)
        u = un.copy()
        target = np.full(n, -1, dtype=np.intp)
        h = np.full(n, np.nan)
        failed = np.zeros(n, dtype=bool)
        held: dict[int, bool] = {}
        src = pu if pu is not None else (-1 if flight is not None else None)
        if pu is not None and len(att) > 1:
            pairs = passcut.pair_passcut_unchecked(x, att, pu, self._in_house(x),
                                                   self._in_house(att), self._goal, prm.d)
            if pairs:
                self._filter(pairs, state, pu, un, u, target, h, failed, held)
        elif flight is not None and len(att) > 0:
            pairs = passcut.pair_passcut_from_unchecked(
                x, att, (float(flight[0]), float(flight[1])), -1, self._in_house(x),
                self._in_house(att), self._goal, prm.d)
            if pairs:
                self._filter(pairs, state, -1, un, u, target, h, failed, held)
        speed = np.hypot(u[:, 0], u[:, 1])
        fast = speed > prm.vmax
        overrode = np.zeros(n, dtype=bool)
        if fast.any():
            u[fast] *= (prm.vmax / speed[fast])[:, None]
            for di, ok in held.items():  # held is non-empty only with a holder or puck
                if ok and fast[di] and src is not None:
                    ai = int(target[di])
                    slack = cbf.cbf_slack_unchecked(
                        (float(u[di, 0]), float(u[di, 1])), *self._pair_rows(state, di, ai, src),
                        prm.d, prm.alpha_gain)
                    if slack < -_TOL:
                        overrode[di] = True
                        logger.info(
                            "speed clamp broke the CBF of defender %d (cutting attacker %d): "
                            "|u| %.3f -> %.3f m/s, slack %.3g m/s, h %.3g",
                            di, ai, speed[di], prm.vmax, slack, h[di],
                        )
        return Command(
            u=_frozen(u), u_nom=_frozen(un), cent=_frozen(cent), mass=_frozen(mass),
            target=_frozen(target), h=_frozen(h), clamp_overrode=_frozen(overrode),
            qp_failed=_frozen(failed),
        )


_CACHE: OrderedDict[tuple[object, ...], Controller] = OrderedDict()
_CACHE_SIZE = 4


def command(
    state: State,
    params: Params | None = None,
    outline: np.ndarray | None = None,
    geometry: DensityGeometry | None = None,
) -> Command:
    """Alg. 4 in one call (paper rink and parameters by default).

    Keeps the last few :class:`Controller` objects, keyed by parameters, outline and geometry,
    so repeated calls do not rebuild the grid.
    """
    prm = params if params is not None else Params()
    poly = None if outline is None else np.ascontiguousarray(outline, dtype=float)
    key = (prm, geometry, None if poly is None else (poly.shape, poly.tobytes()))
    ctrl = _CACHE.get(key)
    if ctrl is None:
        ctrl = Controller(prm, poly, geometry)
        _CACHE[key] = ctrl
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return ctrl.command(state)
