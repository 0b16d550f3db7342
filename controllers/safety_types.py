"""The safety filter's settings, counters and per-frame result (:mod:`controllers.safety` has
the QP they belong to and its priority order)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers import safety_rows as sr


@dataclass(frozen=True)
class SafetyParams:
    """The safety filter's settings (SI units).

    Attributes:
        radius: player radius [m] (the physics' 0.4 m).
        margin_defenders, margin_attackers, margin_boards: extra gap kept from another defender,
            an attacker, the boards and goal frames [m]. They absorb the defenders' velocity lag
            (the force controller tracks u with a 0.25 s time constant).
        post_radius: radius of the goal-frame segments [m] (the physics' 0.05 m).
        alpha: class-K gain of the collision rows, ``ḣ ≥ −α h`` [1/s]. With the physics'
            τ = 0.25 s, α τ ≤ 1/4 makes the lagged approach to a barrier critically damped.
        alpha_defenders, alpha_attackers: the gain of the defender–defender and of the
            defender–attacker rows [1/s] (None: ``alpha``). A defence may approach attackers
            faster (marking) while keeping team-mates and the boards at the damped ``alpha``.
        weight_boards, weight_defenders, weight_attackers, weight_passcut: the exact-penalty
            weights of the slacks (module docstring); the goal frames share the boards' weight.
        slack_quadratic: ρ, the slacks' small quadratic weight (keeps the QP strictly convex).
        solver: ``"piqp"`` (default: piqp's own API) or ``"qpsolvers:NAME"`` (through
            qpsolvers with its solver NAME, e.g. ``qpsolvers:piqp``).
        tol: a row counts as violated when it needs more slack than this [m/s].
        lookahead: L [s]; > 0 puts every row on the predicted positions ``p = x + L·v`` of the
            defenders (v their velocity, passed to :meth:`SafetyFilter.filter`) and ``a + L·v``
            of the attackers. With a force controller that tracks u with time constant τ,
            ``v̇ = (u − v)/τ``, so ``p = x + τ·v`` moves exactly at ``ṗ = u``: L = τ makes the
            single-integrator rows exact for the lagged body (while the force is unsaturated).
            0 (the default): the rows on the positions themselves, as the issue's QP writes them.
        brake_accel: A [m/s²]; > 0 adds the braking-aware defender–defender rows of
            :mod:`controllers.safety_brake` (the double-integrator barrier
            ``h = √(2A(d − D_s)) + e·Δv``: braking at the relative deceleration A stops a pair
            before it closes to ``D_s``) for the pairs whose barrier the commands' real
            accelerations break, with their defenders' tracking polygons. Needs the defenders'
            velocities (:meth:`SafetyFilter.filter`'s ``def_vel``). 0 (the default): off.
        tau, a_max: the force controller's time constant [s] and acceleration bound [m/s²] those
            rows model (:class:`rink_sim.defences.safe.SafeDefence` sets the physics').
    """

    radius: float = 0.4
    margin_defenders: float = 0.15
    margin_attackers: float = 0.15
    margin_boards: float = 0.05
    post_radius: float = 0.05
    alpha: float = 1.0
    alpha_defenders: float | None = None
    alpha_attackers: float | None = None
    weight_boards: float = 1e6
    weight_defenders: float = 1e5
    weight_attackers: float = 1e4
    weight_passcut: float = 1e2
    slack_quadratic: float = 1.0
    solver: str = "piqp"
    warm_start: bool = True
    tol: float = 1e-6
    lookahead: float = 0.0
    brake_accel: float = 0.0
    tau: float = 0.25
    a_max: float = 4.0

    def __post_init__(self) -> None:
        for name in ("radius", "alpha", "tau", "a_max", "weight_boards", "weight_defenders",
                     "weight_attackers", "weight_passcut", "slack_quadratic", "tol", "post_radius"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and v > 0):
                raise ValueError(f"SafetyParams.{name}: got {v!r}; allowed a finite number > 0")
        if not isinstance(self.solver, str) or not (
                self.solver == "piqp" or self.solver.startswith("qpsolvers:")):
            raise ValueError(f"SafetyParams.solver: got {self.solver!r}; allowed 'piqp' "
                             "or 'qpsolvers:NAME'")
        for name in ("alpha_defenders", "alpha_attackers"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)
                                  or not (math.isfinite(v) and v > 0)):
                raise ValueError(f"SafetyParams.{name}: got {v!r}; allowed None (alpha) or a "
                                 "finite number > 0")
        la = self.lookahead
        if isinstance(la, bool) or not isinstance(la, int | float) or not (
                math.isfinite(la) and 0 <= la <= 2):
            raise ValueError(f"SafetyParams.lookahead: got {la!r}; allowed a number in [0, 2] s")
        ba = self.brake_accel
        if isinstance(ba, bool) or not isinstance(ba, int | float) or not (
                math.isfinite(ba) and 0 <= ba <= 100):
            raise ValueError(f"SafetyParams.brake_accel: got {ba!r}; allowed a number in "
                             "[0, 100] m/s² (0: off)")
        for name in ("margin_defenders", "margin_attackers", "margin_boards"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and 0 <= v <= 5):
                raise ValueError(f"SafetyParams.{name}: got {v!r}; allowed a number in [0, 5] m")

    @property
    def gains(self) -> tuple[float, float, float]:
        """(boards and goal frames, defender–defender, defender–attacker) class-K gains [1/s]."""
        a = float(self.alpha)
        return (a, a if self.alpha_defenders is None else float(self.alpha_defenders),
                a if self.alpha_attackers is None else float(self.alpha_attackers))

    def weights(self) -> np.ndarray:
        """Slack weight per :class:`controllers.safety_rows.Kind`."""
        return np.array([self.weight_boards, self.weight_boards, self.weight_defenders,
                         self.weight_attackers, self.weight_passcut])


@dataclass
class SafetyStats:
    """Counters of one filter's life (one run).

    ``frames`` calls; ``solves`` QPs solved (the others were already safe): ``active_set`` of
    them by the active set warm-started from the previous frame's, ``dual`` by the dual method
    from a cold start, the rest by piqp; ``failures`` solver failures (braking fallback);
    ``slack_max`` and ``slack_rows``, per row kind (indexed by
    :class:`~controllers.safety_rows.Kind`), the largest slack a solution needed [m/s] and how
    many rows needed more than ``tol``.
    """

    frames: int = 0
    solves: int = 0
    failures: int = 0
    active_set: int = 0
    dual: int = 0
    slack_max: list[float] = field(default_factory=lambda: [0.0] * len(sr.Kind))
    slack_rows: list[int] = field(default_factory=lambda: [0] * len(sr.Kind))


@dataclass(frozen=True, eq=False)
class SafetyResult:
    """One frame's output: ``u`` (n, 2); ``solved`` whether a QP ran; ``failed`` whether it failed
    (the movers then brake); ``rows`` the CBF rows (None when ``u_nom`` was already safe: the
    screen of :meth:`SafetyFilter.filter` proved it without building them); ``slack`` (k,) each
    row's violation ``max(0, b − a·u)`` at ``u`` [m/s]; ``movers`` the defenders the QP was
    solved for."""

    u: np.ndarray
    solved: bool
    failed: bool
    rows: sr.Rows | None
    slack: np.ndarray
    movers: np.ndarray
