"""Contacts between bodies, counted after every physics step of a stress case.

A **contact** is a pair of shapes closer than touching by more than :data:`CONTACT_TOL`: two
players' centres closer than ``2·radius``, a defender's centre closer than ``radius`` to the boards'
inner face (the outline polygon) or than ``radius + post radius`` to a goal-frame segment. Each
contact is counted once, when it starts (a pair that stays in contact is one contact).

Recorded attackers are kinematic: no command of a defender can stop one that walks into it, and a
defender shoved by one keeps the push's velocity for a while. A defender is **pushed** from a
step where it touches an attacker, or touches a pushed defender, until ``push_window`` seconds
after the last such touch (default ``vmax / a_max``: the time the force controller needs to
brake from full speed); one already pushed that touches a pushed defender is pushed at least as
long as that one. Defender–defender and defender–boards contacts that involve a pushed
defender are counted apart (``pushed``); the collision-aware controller's goal is zero of the
others. Contacts already present when the case starts (the generated positions overlap) are the
scene's, not the controller's: they are counted apart (``initial``), and while one lasts the
contact solver pushes its defender out (up to 0.1 m per frame, more than any command moves it):
such a defender is pushed too, like one an attacker touches.

"Touches" is what the physics did, not only where the bodies ended: a contact the solver resolved
with an impulse inside a physics step (its arbiters, ``impacts``) counts even when that impulse
separated the bodies again by the end of the step — an attacker at 18 m/s hits and bounces a
defender off within one 1/240 s step, and the positions after it show a gap of a few mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rink_sim.sim.rink import Rink

CONTACT_TOL = 1e-3
"""Overlap below this [m] is not a contact (the physics' resting contacts overlap ~0 m)."""


@dataclass
class ContactCounts:
    """What one case measured (see the module docstring)."""

    defenders: int = 0
    attackers: int = 0
    boards: int = 0
    pushed: int = 0
    initial: int = 0
    board_penetration: float = 0.0
    first: list[str] = field(default_factory=list)
    """Where the first few defender–defender and board contacts no attacker pushed happened."""


class ContactCounter:
    """Call with the defender and attacker positions after every physics step."""

    def __init__(self, rink: Rink, radius: float, post_radius: float, dt: float,
                 push_window: float) -> None:
        a = np.asarray(rink.outline, dtype=float)
        e = np.roll(a, -1, axis=0) - a
        self.normals = np.column_stack([-e[:, 1], e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
        self.offsets = np.einsum("kj,kj->k", self.normals, a)
        frames = rink.goal_frames()
        self.seg_a = np.vstack([f[:-1] for f in frames])
        self.seg_b = np.vstack([f[1:] for f in frames])
        self.radius, self.post_radius = radius, post_radius
        self.dt, self.window = dt, push_window
        self.counts = ContactCounts()
        self._pushed_for: np.ndarray | None = None  # seconds of push left per defender
        self._initial: tuple[np.ndarray, np.ndarray] | None = None  # first-step contacts left
        self._prev: dict[str, np.ndarray] = {}
        self.step = 0

    def _onsets(self, name: str, now: np.ndarray) -> np.ndarray:
        """Contacts in ``now`` (bool array) that were not in contact at the previous step; at the
        first step, every contact is the scene's (counted in ``initial``, returned as none)."""
        before = self._prev.get(name)
        self._prev[name] = now
        if before is None:
            self.counts.initial += int(np.count_nonzero(np.triu(now, 1) if name == "d" else now))
            return np.zeros_like(now)
        return now & ~before

    def _note(self, what: str, where: np.ndarray) -> None:
        if len(self.counts.first) < 5:
            for idx in zip(*np.nonzero(where), strict=True):
                self.counts.first.append(f"step {self.step}: {what} {[int(i) for i in idx]}")

    def statics_gap(self, dp: np.ndarray) -> np.ndarray:
        """(n,) clearance of each defender to the boards and goal frames [m] (< 0: overlap)."""
        boards = np.min(dp @ self.normals.T - self.offsets, axis=1) - self.radius
        ab = self.seg_b - self.seg_a
        ap = dp[:, None, :] - self.seg_a[None]
        t = np.clip(np.einsum("nkj,kj->nk", ap, ab) / np.einsum("kj,kj->k", ab, ab), 0.0, 1.0)
        diff = ap - t[..., None] * ab[None]
        frames = np.hypot(diff[..., 0], diff[..., 1]).min(axis=1) - self.radius - self.post_radius
        return np.minimum(boards, frames)

    def __call__(self, dp: np.ndarray, ap: np.ndarray,
                 impacts: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """One physics step: positions ``dp`` (n, 2), ``ap`` (m, 2) (NaN rows: absent), and the
        contacts the step resolved, ``impacts = (defender–attacker (n, m), defender–defender
        (n, n))`` bool matrices (:func:`rink_sim.stress.check.physical_contacts`), or None."""
        self.step += 1
        n = len(dp)
        if self._pushed_for is None:
            self._pushed_for = np.zeros(n)
        present = np.all(np.isfinite(ap), axis=1)
        att = ap[present]
        r2 = 2.0 * self.radius - CONTACT_TOL
        da = dp[:, None, :] - att[None, :, :]
        touch_a = np.hypot(da[..., 0], da[..., 1]) < r2  # (n, m_present)
        dd = dp[:, None, :] - dp[None, :, :]
        touch_d = np.hypot(dd[..., 0], dd[..., 1]) < r2
        np.fill_diagonal(touch_d, False)
        gap = self.statics_gap(dp)
        touch_s = gap < -CONTACT_TOL
        c = self.counts
        c.board_penetration = max(c.board_penetration, float(-gap.min(initial=0.0)))
        hit_a, hit_d = touch_a, touch_d
        if impacts is not None:
            hit_a = touch_a | impacts[0][:, present]
            hit_d = touch_d | impacts[1]
        # the scene's own overlaps, while they last, push their defenders out
        if self._initial is None:
            self._initial = (touch_d.copy(), touch_s.copy())
        init_d, init_s = self._initial
        init_d &= touch_d
        init_s &= touch_s
        # pushed: touched by an attacker, or by a pushed defender (to a fixed point); a defender
        # newly touched by a pushed one is pushed for the whole window, one already pushed for at
        # least as long as the pushed defender touching it (so two defenders resting against each
        # other do not keep each other pushed for ever)
        timer = self._pushed_for - self.dt
        timer[timer < 1e-9 * self.dt] = 0.0  # a window of k steps ends after k steps exactly
        timer[hit_a.any(axis=1) | init_d.any(axis=1) | init_s] = self.window
        for _ in range(n + 1):
            pushed = timer > 0.0
            link = hit_d & pushed[None, :]
            grown = np.maximum(timer, np.where(link, timer[None, :], 0.0).max(axis=1,
                                                                                 initial=0.0))
            grown[link.any(axis=1) & ~pushed] = self.window
            if np.array_equal(grown, timer):
                break
            timer = grown
        pushed = timer > 0.0
        self._pushed_for = timer
        full_a = np.zeros((n, len(ap)), dtype=bool)
        full_a[:, present] = touch_a
        c.attackers += int(np.count_nonzero(self._onsets("a", full_a)))
        new_d = np.triu(self._onsets("d", touch_d), 1)
        pair_pushed = pushed[:, None] | pushed[None, :]
        c.pushed += int(np.count_nonzero(new_d & pair_pushed))
        c.defenders += int(np.count_nonzero(new_d & ~pair_pushed))
        self._note("defenders", new_d & ~pair_pushed)
        new_s = self._onsets("s", touch_s)
        c.pushed += int(np.count_nonzero(new_s & pushed))
        c.boards += int(np.count_nonzero(new_s & ~pushed))
        self._note("statics", new_s & ~pushed)
