"""Run one stress case headless and check the invariants at every physics step.

The case runs through :class:`rink_sim.sim.simulation.Simulation` itself — the product's loop, world
and controller — with an ``observer`` that the world calls after every physics step.

Invariants (:class:`Check`), with the tolerances of :class:`Limits`:

* after every physics step: every body's centre on the ice (:meth:`Rink.contains`); no NaN or inf
  in any position or velocity; every defender's speed ``<= body_vmax + tol`` (the world's speed
  cap: the paper's 3 m/s for the disc, the safety cap for the skater model); no defender moving more
  than one radius in one physics step (``jump``: tunnelling risk); no defender overlapping another
  defender or an attacker by more than ``deep`` metres for longer than ``sustain`` seconds while
  it could have left — time during which it is trapped (boxed in by players and statics with no
  free direction, :mod:`rink_sim.stress.geometry`) is measured and reported, not failed, since no
  physics can separate a trapped defender from a recorded attacker that keeps walking into it
  (attacker-attacker overlaps are recorded data, not physics, and are not checked);
* every control frame: every array of the :class:`Command` finite (``h`` where a pass-cut is set),
  ``|u| <= vmax + tol``; a controller or world exception is a violation (QP failures must come back
  as ``Command.qp_failed``, which is counted, never raised);
* determinism: :attr:`CaseResult.digest` hashes every state after every physics step and every
  command; :mod:`rink_sim.stress.runner` reruns each seed and demands equal digests.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from controllers.command import Command
from controllers.safety import SafetyParams
from controllers.safety_rows import Kind
from rink_sim.defences import (
    DefenceSpec,
    behind_safety,
    command_limit,
    defence_world,
    make_defence,
)
from rink_sim.defences.safe import SafeDefence
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.skater_world import SkaterWorld
from rink_sim.sim.world import World, WorldParams
from rink_sim.stress.contacts import ContactCounter
from rink_sim.stress.geometry import Ice, Obstacles
from rink_sim.stress.scenes import StressCase


class Check(StrEnum):
    """The invariants."""

    OFF_ICE = "off_ice"
    OVERLAP = "overlap"
    NON_FINITE = "non_finite"
    DEFENDER_SPEED = "defender_speed"
    JUMP = "jump"
    COMMAND_SPEED = "command_speed"
    EXCEPTION = "exception"
    NONDETERMINISM = "nondeterminism"


@dataclass(frozen=True)
class Limits:
    """Tolerances of the invariants.

    Attributes:
        vmax: the commands' limit [m/s] (the paper's 3 m/s), and the defenders' speed limit
            unless ``body_vmax`` is given.
        body_vmax: the defenders' speed limit [m/s] (None: ``vmax``).
        tol: slack allowed on ``vmax`` (floating point) [m/s].
        deep: an overlap deeper than this counts as deep [m].
        sustain: a deep overlap lasting longer than this is a violation [s].
    """

    vmax: float = 3.0
    body_vmax: float | None = None
    tol: float = 1e-6
    deep: float = 0.2
    sustain: float = 0.5


@dataclass(frozen=True)
class Violation:
    """One broken invariant: where (seed, frame, physics step within the frame) and what."""

    seed: int
    kind: str
    check: Check
    frame: int
    step: int
    detail: str

    def line(self) -> str:
        return (f"seed {self.seed} ({self.kind}) frame {self.frame} step {self.step}: "
                f"{self.check.value}: {self.detail}")


@dataclass(frozen=True)
class CaseResult:
    """What one run of a stress case measured."""

    seed: int
    kind: str
    frames: int
    steps: int
    max_penetration: float
    trapped_seconds: float
    max_jump: float
    max_speed: float
    max_u: float
    qp_failures: int
    clamp_overrides: int
    projections: int
    violations: tuple[Violation, ...]
    digest: str
    wall_seconds: float = field(compare=False)
    safety: bool = False
    contacts_defenders: int = 0
    contacts_attackers: int = 0
    contacts_boards: int = 0
    contacts_pushed: int = 0
    contacts_initial: int = 0
    contacts_first: tuple[str, ...] = ()
    board_penetration: float = 0.0
    safety_solves: int = 0
    safety_failures: int = 0
    slack_collision: float = 0.0
    slack_passcut: float = 0.0


class _Observer:
    """Called by :meth:`World.step_frame` after every physics step: checks and hashes the state."""

    def __init__(self, case: StressCase, world: World, limits: Limits, dt: float,
                 max_violations: int) -> None:
        self.case, self.world, self.limits, self.dt = case, world, limits, dt
        self.rink = case.scene.rink
        self.ice = Ice(self.rink)
        self.obstacles = Obstacles(self.rink, world.params.radius,
                                   world.params.goal_post_radius)
        self.trapped_time = 0.0
        self.max_jump = 0.0
        self.prev: np.ndarray | None = None
        self.radius = world.params.radius
        self.hash = hashlib.blake2b(digest_size=16)
        self.frame = 0
        self.step = 0
        self.steps = 0
        self.max_pen = 0.0
        self.max_speed = 0.0
        self.violations: list[Violation] = []
        self.max_violations = max_violations
        n, m = case.scene.n_defenders, len(case.scene.attacker_ids)
        self.deep_time = np.zeros((n, n + m))  # how long each pair has been deeply overlapping
        self.reported: set[tuple[int, int]] = set()
        self.upper = np.triu(np.ones((n, n), dtype=bool), 1)
        wp = world.params
        self.contacts = ContactCounter(self.rink, wp.radius, wp.goal_post_radius, dt,
                                       wp.vmax / wp.a_max)

    def fail(self, check: Check, detail: str) -> None:
        if len(self.violations) < self.max_violations:
            self.violations.append(Violation(self.case.seed, self.case.kind.value, check,
                                             self.frame, self.step, detail))

    def __call__(self, world: World) -> None:
        self.step += 1
        self.steps += 1
        self.check_state(*world.defender_state(), *world.attacker_state(),
                         impacts=physical_contacts(world))

    def check_state(self, dp: np.ndarray, dv: np.ndarray, ap: np.ndarray, av: np.ndarray,
                    impacts: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        for a in (dp, dv, ap, av):
            self.hash.update(a.tobytes())
        present = np.all(np.isfinite(ap), axis=1)
        if not (np.all(np.isfinite(dp)) and np.all(np.isfinite(dv))
                and np.all(np.isfinite(av[present]))):
            self.fail(Check.NON_FINITE, f"defenders {dp.tolist()} {dv.tolist()}, attackers "
                      f"{ap.tolist()} {av.tolist()}; allowed: finite numbers")
            return
        if np.any(np.isinf(ap)) or not np.array_equal(present, self.world.attackers_present):
            self.fail(Check.NON_FINITE, f"attacker positions {ap.tolist()}; allowed: finite "
                      "rows for the attackers in the space, NaN rows for the absent")
        if self.prev is not None:
            moved = np.hypot(*(dp - self.prev).T)
            self.max_jump = max(self.max_jump, float(moved.max()))
            if moved.max() > self.radius:
                i = int(moved.argmax())
                self.fail(Check.JUMP, f"D{i + 1} moved {moved[i]:.3f} m in one physics step; "
                          f"allowed: at most one radius, {self.radius:g} m (tunnelling risk)")
        self.prev = dp
        speed = np.hypot(dv[:, 0], dv[:, 1])
        self.max_speed = max(self.max_speed, float(speed.max()))
        lim = self.limits
        cap = lim.vmax if lim.body_vmax is None else lim.body_vmax
        if speed.max() > cap + lim.tol:
            i = int(speed.argmax())
            self.fail(Check.DEFENDER_SPEED, f"defender D{i + 1} at {speed[i]:.9g} m/s; allowed: "
                      f"<= {cap:g} m/s + {lim.tol:g}")
        bodies = np.vstack([dp, ap[present]])
        ok = self.ice.contains(bodies)
        if not np.all(ok):
            b = int(np.flatnonzero(~ok)[0])
            who = f"D{b + 1}" if b < len(dp) else self.case.scene.attacker_ids[
                int(np.flatnonzero(present)[b - len(dp)])]
            self.fail(Check.OFF_ICE, f"{who} at {bodies[b].tolist()} is outside the "
                      f"{self.rink.preset.value!r} rink's outline; allowed: inside the boards")
        self.check_overlap(dp, ap)
        self.contacts(dp, ap, impacts)

    def check_overlap(self, dp: np.ndarray, ap: np.ndarray) -> None:
        n = len(dp)
        others = np.vstack([dp, ap])  # absent attackers: NaN rows -> no overlap
        diff = dp[:, None, :] - others[None, :, :]
        with np.errstate(invalid="ignore"):
            pen = 2.0 * self.radius - np.hypot(diff[..., 0], diff[..., 1])
        pen = np.nan_to_num(pen, nan=-np.inf)
        pen[:, :n][~self.upper] = -np.inf  # each defender pair once, never a body with itself
        worst = float(pen.max()) if pen.size else 0.0
        self.max_pen = max(self.max_pen, worst)
        deep = pen > self.limits.deep
        if np.any(deep):
            trapped = np.zeros(n, dtype=bool)
            for i in np.flatnonzero(deep.any(axis=1)):
                rest = np.delete(others, i, axis=0)
                trapped[i] = self.obstacles.trapped(dp[i], rest)
            self.trapped_time += self.dt * int(np.count_nonzero(deep.any(axis=1) & trapped))
            free = deep & ~trapped[:, None]
            # a trapped step pauses the clock, only a shallow step resets it
            self.deep_time = np.where(free, self.deep_time + self.dt,
                                      np.where(deep, self.deep_time, 0.0))
        else:
            self.deep_time[:] = 0.0
        for i, j in zip(*np.nonzero(self.deep_time > self.limits.sustain + 1e-12), strict=True):
            if (i, j) in self.reported:
                continue
            self.reported.add((int(i), int(j)))
            other = f"D{j + 1}" if j < n else f"attacker {self.case.scene.attacker_ids[j - n]}"
            self.fail(Check.OVERLAP, f"D{i + 1} and {other} overlap {pen[i, j]:.3f} m, deeper than "
                      f"{self.limits.deep:g} m for {self.deep_time[i, j]:.3f} s while D{i + 1} "
                      f"could have left; allowed: at most {self.limits.sustain:g} s")

    def check_command(self, cmd: Command) -> None:
        for name in ("u", "u_nom", "cent", "mass"):
            self.hash.update(np.ascontiguousarray(getattr(cmd, name), dtype=float).tobytes())
        self.hash.update(np.ascontiguousarray(cmd.target).tobytes())
        arrays = {"u": cmd.u, "u_nom": cmd.u_nom, "cent": cmd.cent, "mass": cmd.mass,
                  "h (paired defenders)": cmd.h[cmd.target >= 0]}
        for name, a in arrays.items():
            if not np.all(np.isfinite(a)):
                self.fail(Check.NON_FINITE, f"Command.{name} = {np.asarray(a).tolist()}; "
                          "allowed: finite numbers")
        speed = np.hypot(cmd.u[:, 0], cmd.u[:, 1])
        lim = self.limits
        if np.any(speed > lim.vmax + lim.tol):
            i = int(np.argmax(speed))
            self.fail(Check.COMMAND_SPEED, f"|u| of D{i + 1} = {speed[i]:.9g} m/s; allowed: "
                      f"<= {lim.vmax:g} m/s + {lim.tol:g}")


def physical_contacts(world: World) -> tuple[np.ndarray, np.ndarray]:
    """The contacts the physics resolved in its last step, from its arbiters (pairs of shapes
    the solver applied an impulse between): ``(defender–attacker (n, m), defender–defender
    (n, n))`` bool matrices. A contact that the step's impulse already separated again is in
    these and not in the positions the step ended with."""
    dbodies, abodies = world.defender_bodies, world.attacker_bodies
    index = {id(b): ("d", i) for i, b in enumerate(dbodies)}
    index.update({id(b): ("a", j) for j, b in enumerate(abodies)})
    da = np.zeros((len(dbodies), len(abodies)), dtype=bool)
    dd = np.zeros((len(dbodies), len(dbodies)), dtype=bool)
    for i, body in enumerate(dbodies):
        def note(arb: Any, i: int = i) -> None:
            if arb.total_impulse.length <= 0.0:
                return
            for other in arb.bodies:
                kind, j = index.get(id(other), ("", -1))
                if kind == "a":
                    da[i, j] = True
                elif kind == "d" and j != i:
                    dd[i, j] = dd[j, i] = True
        body.each_arbiter(note)
    return da, dd


FrameHook = Callable[[int, np.ndarray, np.ndarray, np.ndarray, Command], None]
"""``hook(frame, def_pos, def_vel, att_pos, command)``, called at every control frame."""


def run_case(case: StressCase, world_params: WorldParams | None = None,
             limits: Limits | None = None, max_violations: int = 20,
             on_frame: FrameHook | None = None, safety: SafetyParams | None = None,
             defence: str = "paper") -> CaseResult:
    """Simulate ``case`` headless, checking every invariant at every physics step.

    Args:
        case: the generated case (scene + controller parameters).
        world_params: physics parameters (the documented defaults when omitted).
        limits: tolerances (default: the case's ``vmax``, 1e-6, 0.2 m, 0.5 s).
        max_violations: keep at most this many violations (all kinds together).
        on_frame: called with each control frame's state and command (tests compare it with
            :class:`Simulation`).
        safety: run the defence through the safety QP with these settings (``--safety``).
        defence: a registered defence's name (``stress --defence``); its physics defaults
            (:func:`rink_sim.defences.defence_world`) apply over ``world_params``, and the
            commands' limit is its own (:func:`rink_sim.defences.command_limit`).
    """
    start = time.perf_counter()
    scene = case.scene
    spec = DefenceSpec(defence, safety=False)
    wp = defence_world(spec, world_params if world_params is not None else WorldParams())
    assert wp is not None
    base = make_defence(spec, scene, case.params, wp)
    if safety is not None:
        base = behind_safety(defence, base, scene, case.params, wp, safety)
    safe = base if isinstance(base, SafeDefence) else None
    sim = Simulation(scene, case.params, wp, defence=base)
    world = sim.world
    lim = (limits if limits is not None
           else Limits(vmax=command_limit(defence, case.params, wp),
                       body_vmax=world.speed_cap if isinstance(world, SkaterWorld) else None))
    obs = _Observer(case, world, lim, sim.world_params.physics_dt(scene.fps), max_violations)
    sim.observer = obs
    max_u = 0.0
    frames = 0
    try:
        for fr in sim:
            k = fr.frame
            obs.frame, obs.step = k, 0  # the physics steps after this frame count as frame k's
            if k == 0:
                obs.check_state(fr.def_pos, fr.def_vel, fr.att_pos, fr.att_vel)
            cmd = fr.command
            frames += 1
            if on_frame is not None:
                on_frame(k, fr.def_pos, fr.def_vel, fr.att_pos, cmd)
            obs.check_command(cmd)
            max_u = max(max_u, float(np.max(np.hypot(cmd.u[:, 0], cmd.u[:, 1]), initial=0.0)))
    except Exception as e:  # any exception is the finding, never a crash of the stress run
        if frames and obs.step >= sim.world_params.substeps(scene.fps):
            obs.frame, obs.step = frames, 0  # the physics finished: the next frame's controller
        obs.fail(Check.EXCEPTION, f"{type(e).__name__}: {e}")
    qp_failures, clamp_overrides = sim.stats.qp_failures, sim.stats.clamp_overrides
    c = obs.contacts.counts
    st = safe.filter.stats if safe is not None else None
    slack = [0.0] * len(Kind) if st is None else st.slack_max
    return CaseResult(
        seed=case.seed, kind=case.kind.value, frames=frames, steps=obs.steps,
        max_penetration=obs.max_pen, trapped_seconds=obs.trapped_time, max_jump=obs.max_jump,
        max_speed=obs.max_speed, max_u=max_u,
        qp_failures=qp_failures, clamp_overrides=clamp_overrides,
        projections=world.n_projections, violations=tuple(obs.violations),
        digest=obs.hash.hexdigest(), wall_seconds=time.perf_counter() - start,
        safety=st is not None, contacts_defenders=c.defenders, contacts_attackers=c.attackers,
        contacts_boards=c.boards, contacts_pushed=c.pushed, board_penetration=c.board_penetration,
        contacts_initial=c.initial, contacts_first=tuple(c.first),
        safety_solves=0 if st is None else st.solves,
        safety_failures=0 if st is None else st.failures,
        slack_collision=max(slack[k] for k in (Kind.BOARDS, Kind.SEGMENTS, Kind.DEFENDERS,
                                               Kind.ATTACKERS)),
        slack_passcut=slack[Kind.PASSCUT],
    )
