"""Any defence behind the safety QP: ``SafeDefence(inner, …)`` (``--safety``).

The inner defence's command is the QP's nominal ``u_nom``; the pass-cut pairs it chose
(``Command.target``) become the QP's pass-cut rows, so the pass cut stays a constraint of the joint
QP, softer than every collision row (:mod:`controllers.safety` has the QP and its priority order).
The rest of the command (``u_nom``, ``cent``, ``mass``, ``target``, ``h``, ``clamp_overrode``) is
the inner defence's, except that ``u`` is the filtered command, ``qp_failed`` marks the defenders
of a failed safety QP (they brake) and ``clamp_overrode`` is cleared. The inner pass-cut filter's
fallbacks and clamp overrides are superseded: every final command either solves a safety QP that
holds the pass-cut row (softly, with the speed limit inside) or is a nominal command that already
satisfies every row; :meth:`SafeDefence.counters` counts the solves, failures and the rows that
needed slack instead.

The QP keeps the defenders inside the boards and clear of the goal frames of the scene's rink, with
the physics' body radii (:class:`~rink_sim.sim.world.WorldParams`).
"""

from __future__ import annotations

import logging
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from controllers.command import Command, State
from controllers.params import Params
from controllers.safety import SafetyFilter, SafetyParams, SafetyResult
from controllers.safety_rows import Kind
from rink_sim.sim.defence import Defence
from rink_sim.sim.rink import Rink
from rink_sim.sim.world import WorldParams

logger = logging.getLogger(__name__)


def kernels_cached() -> bool:
    """Whether the safety QP's compiled frame (:mod:`controllers.safety_frame`) is in numba's
    on-disk cache for this source, so a run loads it instead of compiling it (True without
    numba: nothing to compile)."""
    from controllers import safety_jit

    if not safety_jit.ENABLED:
        return True
    from controllers import safety_frame

    return safety_jit.in_cache(safety_frame.frame)


def goal_frame_segments(rink: Rink) -> np.ndarray:
    """The rink's goal frames as (S, 2, 2) segments (three per frame)."""
    frames = rink.goal_frames()
    return np.stack([frames[:, :-1], frames[:, 1:]], axis=2).reshape(-1, 2, 2)


class SafeDefence:
    """``inner`` followed by one safety QP per frame over all its defenders."""

    def __init__(self, inner: Defence, rink: Rink, params: Params,
                 world_params: WorldParams | None = None,
                 safety: SafetyParams | None = None, fps: float | None = None) -> None:
        wp = world_params if world_params is not None else WorldParams()
        sp = safety if safety is not None else SafetyParams()
        self.inner = inner
        self.name = f"{inner.name}+safety"
        if not kernels_cached():
            logger.warning("compiling the safety QP's kernels with numba: once per installation, "
                           "20-60 s; later runs load them from the cache")
        self.filter = SafetyFilter(
            replace(params, vmax=min(params.vmax, wp.vmax)),
            replace(sp, radius=wp.radius, post_radius=wp.goal_post_radius, tau=wp.tau,
                    a_max=wp.a_max),
            rink.outline, goal_frame_segments(rink))
        self.last_result: SafetyResult | None = None
        self._false: dict[int, np.ndarray] = {}
        self.dt = None if fps is None else 1.0 / float(fps)
        """The control period [s]: with ``SafetyParams.lookahead`` the defenders' velocities are
        the differences of their positions over it (None: no velocity, no lookahead); so are those
        of ``SafetyParams.brake_accel``'s braking rows."""
        self._prev: np.ndarray | None = None

    @property
    def last_phi(self) -> np.ndarray | None:
        return self.inner.last_phi

    def command(self, state: State) -> Command:
        cmd = self.inner.command(state)
        vel = None
        sp = self.filter.safety
        if self.dt is not None and (sp.lookahead > 0 or sp.brake_accel > 0):
            x = np.asarray(state.defenders, dtype=float)
            if self._prev is not None and self._prev.shape == x.shape:
                vel = (x - self._prev) / self.dt
            self._prev = x.copy()
        extra = {} if vel is None else {"def_vel": vel}  # (a filter without lookahead: none)
        res = self.filter.filter(state.defenders, state.attackers, state.attacker_vel,
                                 state.puck_holder, cmd.u, cmd.target, **extra)
        self.last_result = res
        u = np.array(res.u, dtype=float)
        u.setflags(write=False)
        n = len(u)
        if res.failed:
            failed = np.zeros(n, dtype=bool)
            failed[res.movers] = True
            failed.setflags(write=False)
        else:
            failed = self._none_set(n)
        return replace(cmd, u=u, qp_failed=failed, clamp_overrode=self._none_set(n))

    def _none_set(self, n: int) -> np.ndarray:
        """A read-only all-False (n,) mask, shared between frames."""
        got = self._false.get(n)
        if got is None:
            got = np.zeros(n, dtype=bool)
            got.setflags(write=False)
            self._false[n] = got
        return got

    def counters(self) -> dict[str, int]:
        """The safety QP's counters for the run's sidecar."""
        st = self.filter.stats
        out = {"safety_frames": st.frames, "safety_solves": st.solves,
               "safety_failures": st.failures}
        for kind in Kind:
            out[f"safety_slack_rows_{kind.name.lower()}"] = st.slack_rows[kind]
        return out

    def describe(self) -> dict[str, Any]:
        return {**self.inner.describe(), "name": self.name,
                "safety": asdict(self.filter.safety)}
