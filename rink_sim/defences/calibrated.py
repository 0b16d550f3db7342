"""``calibrated``: a formation model learned from real penalty kills (numpy only at run time).

The model (``formation_model/2``, a small JSON; the default one ships in
``rink_sim/defences/models/calibrated.json``) maps features of the attack to K role slots:

* **features** (:func:`features`): in a frame mirrored about the goal's y so that the attackers'
  centroid lies on the upper half (the rink is symmetric), a constant; the centroid ``c`` (/10 m),
  its squares and cross term; hinge terms past the blue line and the half line; the attackers'
  spread; their count /5; the attacker nearest the goal point; the x extremes; and the **puck**
  (the holder's position, else the tracked puck) relative to ``c`` and to the goal point, with a
  flag saying whether it is known. When no attacker is seen, the last features are kept.
* **slots**: ``slot_r = z @ W[:, 2r:2r+2]`` with ``z = (phi − mu) / sd`` (``z[0] = 1``), in the
  mirrored frame (y relative to the goal's y), then un-mirrored. With the model's
  ``inputs["soft"]`` > 0 (the **soft mirror**, :mod:`.attack_memory`): ``x_r = (w·z₊ + (1 − w)·z₋)
  @ W[:, 2r]`` and ``y_r − yc = (w·z₊ − (1 − w)·z₋) @ W[:, 2r+1]``, with ``z₊``, ``z₋`` the features
  in the frame as is and mirrored, and ``w`` the logistic weight of the centroid's offset: the
  slots move continuously as the centroid crosses the middle (the fit solves the same rows). The
  model's inputs may also keep absent attackers in memory and low-pass the puck (off in the
  shipped model: both raised the held-out error). More defenders than slots: the
  extra ones stand half way between the slots' mean and the goal point, side by side
  (:func:`extend`).
* **policy** (:class:`CalibratedDefence`): defenders are assigned to slots (optimal assignment;
  the previous assignment is kept unless the new one is shorter by more than ``hyst`` metres in
  total) and skate with ``u = kp·(t − x) + kv·ṫ``, clipped to the physics' ``vmax``. With
  ``mem`` > 0 the target keeps the defender's offset from its slot at the first frame (where the
  run starts: the real killers, for an imported window), fading as ``exp(−t/mem)``: killers'
  deviations from the formation persist for a while.

Fitting lives in :mod:`rink_sim.calibrate`; this module only reads and applies a model.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.command import Command, State
from rink_sim.defences.attack_memory import (
    DEFAULT_INPUTS,
    AttackerMemory,
    PuckFilter,
    blend_weight,
)
from rink_sim.errors import ConfigError
from rink_sim.sim.defence import command_towards

FORMAT = "formation_model/2"
N_FEAT = 20
BLUE_LINE_X = 22.86
HALF_LINE_X = 30.48
DEFAULT_MODEL = Path(__file__).with_name("models") / "calibrated.json"
_PERMS: dict[tuple[int, int], np.ndarray] = {}
MAX_ENUMERATED = 5040
"""Most pairings :func:`assign` enumerates (7! = 5040); larger problems go to scipy's solver."""
DEFAULT_POLICY = {"kp": 2.0, "kv": 1.0, "hyst": 1.0, "mem": 0.0}
"""kp [1/s], kv [-], hyst [m], mem [s] (0: no memory of the start); see CalibratedDefence."""


def assign(cost: np.ndarray) -> np.ndarray:
    """Optimal assignment of the rows of an (r, c) cost matrix, r <= c: the column of each row.

    Up to :data:`MAX_ENUMERATED` pairings (7 defenders) by brute force over permutations (ties go
    to the first in lexicographic order); beyond that the count grows as c!/(c − r)! (3.6 million
    for 10, gigabytes a frame), so :func:`scipy.optimize.linear_sum_assignment` solves it.
    """
    r, c = cost.shape
    if r == 0:
        return np.zeros(0, np.intp)
    if math.perm(c, r) > MAX_ENUMERATED:
        from scipy.optimize import linear_sum_assignment

        rows, cols = linear_sum_assignment(cost)
        out = np.empty(r, np.intp)
        out[rows] = cols
        return out
    key = (r, c)
    if key not in _PERMS:
        _PERMS[key] = np.array(list(itertools.permutations(range(c), r)), dtype=np.intp)
    perms = _PERMS[key]
    total = cost[np.arange(r)[None, :], perms].sum(1)
    return perms[int(np.argmin(total))]


def features(attackers: np.ndarray, puck: np.ndarray | None, goal: np.ndarray,
             width: float, side: float | None = None,
             weights: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """(phi (N_FEAT,), mirror sign s) of one frame with >= 1 attacker (see the module doc);
    ``side`` forces the mirror sign (+1: as is, -1: mirrored)."""
    a = np.asarray(attackers, float).reshape(-1, 2)
    yc = width / 2.0
    c = a.mean(0)
    if weights is not None:  # weighted centroid; the others drawn towards it by 1 − w
        w = np.asarray(weights, float)
        c = (w[:, None] * a).sum(0) / w.sum()
        a = c + w[:, None] * (a - c)
    s = (1.0 if c[1] >= yc else -1.0) if side is None else float(side)
    am = a.copy()
    am[:, 1] = yc + s * (a[:, 1] - yc)
    cm = am.mean(0) if weights is None else np.array([c[0], yc + s * (c[1] - yc)])
    dg = np.hypot(am[:, 0] - goal[0], am[:, 1] - yc)
    g = am[int(np.argmin(dg))]
    if puck is not None:
        p = np.array(puck, float)
        p[1] = yc + s * (p[1] - yc)
        known = 1.0
    else:
        p, known = cm, 0.0
    sx = float(a[:, 0].std()) if len(a) > 1 else 0.0
    sy = float(a[:, 1].std()) if len(a) > 1 else 0.0
    n_att = len(a) if weights is None else float(np.sum(weights))
    x, y = cm[0] / 10.0, (cm[1] - yc) / 10.0
    phi = np.array([
        1.0, x, y, x * x, y * y, x * y,
        max(0.0, cm[0] - BLUE_LINE_X) / 10.0, max(0.0, cm[0] - HALF_LINE_X) / 10.0,
        sx / 10.0, sy / 10.0, n_att / 5.0,
        g[0] / 10.0, (g[1] - yc) / 10.0,
        am[:, 0].min() / 10.0, am[:, 0].max() / 10.0,
        known * (p[0] - cm[0]) / 10.0, known * (p[1] - cm[1]) / 10.0,
        known * (p[0] - goal[0]) / 10.0, known * (p[1] - yc) / 10.0, known,
    ])
    return phi, s


class FormationModel:
    """K role slots as linear functions of standardised attack features (mirrored frame)."""

    def __init__(self, W: Any, mu: Any, sd: Any, policy: dict[str, float] | None = None,
                 provenance: str = "", info: dict[str, Any] | None = None,
                 inputs: dict[str, float] | None = None) -> None:
        self.W = np.asarray(W, float)
        self.mu = np.asarray(mu, float)
        self.sd = np.asarray(sd, float)
        if self.W.ndim != 2 or self.W.shape[0] != N_FEAT or self.W.shape[1] % 2:
            raise ValueError(f"W: shape {self.W.shape}; allowed ({N_FEAT}, 2K)")
        if self.mu.shape != (N_FEAT,) or self.sd.shape != (N_FEAT,) or np.any(self.sd <= 0):
            raise ValueError(f"mu, sd: shapes {self.mu.shape}, {self.sd.shape}; allowed "
                             f"({N_FEAT},) with sd > 0")
        if not (np.all(np.isfinite(self.W)) and np.all(np.isfinite(self.mu))):
            raise ValueError("W, mu: must be finite")
        self.policy = _settings("policy", policy, DEFAULT_POLICY)
        self.inputs = _settings("inputs", inputs, DEFAULT_INPUTS)
        self.provenance = provenance
        self.info = dict(info or {})

    @property
    def K(self) -> int:
        return self.W.shape[1] // 2

    def slots(self, phi: np.ndarray, s: float, width: float) -> np.ndarray:
        """(K, 2) slot points on the rink for features ``phi`` with mirror sign ``s``."""
        z = (phi - self.mu) / self.sd
        z[0] = 1.0
        out = (z @ self.W).reshape(self.K, 2)
        out[:, 1] = width / 2.0 + s * out[:, 1]
        return out

    def predict(self, attackers: np.ndarray, puck: np.ndarray | None, goal: np.ndarray,
                width: float, weights: np.ndarray | None = None) -> np.ndarray:
        """(K, 2) slots for the attackers (>= 1) and the puck: the mirrored frame's prediction,
        or with ``inputs["soft"]`` > 0 both frames' blended (:mod:`.attack_memory`)."""
        soft = self.inputs["soft"]
        if soft <= 0:
            return self.slots(*features(attackers, puck, goal, width, None, weights), width)
        a = np.asarray(attackers, float).reshape(-1, 2)
        wa = np.ones(len(a)) if weights is None else np.asarray(weights, float)
        w = blend_weight(float((wa * a[:, 1]).sum() / wa.sum() - width / 2.0), soft)
        zu, zd = (self.standardised(features(attackers, puck, goal, width, side, weights)[0])
                  for side in (1.0, -1.0))
        out = np.stack([(w * zu + (1 - w) * zd) @ self.W[:, 0::2],
                        (w * zu - (1 - w) * zd) @ self.W[:, 1::2]], 1)
        out[:, 1] += width / 2.0
        return out

    def standardised(self, phi: np.ndarray) -> np.ndarray:
        z = (phi - self.mu) / self.sd
        z[0] = 1.0
        return z

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "provenance": self.provenance, "K": self.K,
                "policy": self.policy, "info": self.info, "inputs": self.inputs,
                "W": np.round(self.W, 6).tolist(), "mu": np.round(self.mu, 6).tolist(),
                "sd": np.round(self.sd, 6).tolist()}

    def dumps(self) -> str:
        return json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n"

    @classmethod
    def from_dict(cls, d: Any, where: str = "model") -> FormationModel:
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise ConfigError(f"{where}: format {got!r}; allowed {FORMAT!r}")
        try:
            return cls(d["W"], d["mu"], d["sd"], d.get("policy"), d.get("provenance", ""),
                       d.get("info"), d.get("inputs"))
        except (KeyError, ValueError, TypeError) as e:
            raise ConfigError(f"{where}: bad model: {e}") from None


def load_model(path: str | Path | None = None) -> FormationModel:
    """The model in ``path`` (JSON), or the shipped default."""
    p = Path(path) if path is not None else DEFAULT_MODEL
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(f"--model {str(p)!r}: cannot read: {e.strerror or e}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"--model {str(p)!r}: not valid JSON ({e})") from None
    return FormationModel.from_dict(data, f"--model {str(p)!r}")


def _settings(name: str, given: dict[str, float] | None, defaults: dict[str, float]
              ) -> dict[str, float]:
    """``given`` over ``defaults``; raises ValueError on an unknown key or a value that is not
    finite and >= 0 (the message names the block ``name``)."""
    out = {**defaults, **(given or {})}
    bad = sorted(set(out) - set(defaults))
    if bad:
        raise ValueError(f"{name}: unknown key {bad[0]!r}; allowed {sorted(defaults)}")
    if any(not np.isfinite(v) or v < 0 for v in out.values()):
        raise ValueError(f"{name}: {out}; allowed finite values >= 0")
    return out


EXTRA_SPACING = 1.5
"""Distance [m] between the extra defenders' targets (more defenders than slots, beyond one)."""


def extend(slots: np.ndarray, n: int, goal: np.ndarray) -> np.ndarray:
    """``n`` target points from the K slots: the first n, or the K slots and the extra ones.

    The first extra stands half way between the slots' mean and the goal point; further extras
    stand beside it on the line across the goal (y), :data:`EXTRA_SPACING` apart and centred on
    that point, so that no two defenders are sent to the same place.
    """
    if n <= len(slots):
        return slots[:n]
    centre = 0.5 * (slots.mean(0) + goal)
    e = n - len(slots)
    if e == 1:
        return np.vstack([slots, centre[None]])
    offsets = (np.arange(e) - 0.5 * (e - 1)) * EXTRA_SPACING
    extra = np.column_stack([np.full(e, centre[0]), centre[1] + offsets])
    return np.vstack([slots, extra])


def puck_point(puck_track: np.ndarray | None, k: int, state: State) -> np.ndarray | None:
    """The puck as the model sees it: the holder's position, else the tracked puck, else None."""
    if state.puck_holder is not None:
        return np.asarray(state.attackers[state.puck_holder], float)
    if state.puck is not None:
        return np.asarray(state.puck, float)
    if puck_track is not None and k < len(puck_track) and np.all(np.isfinite(puck_track[k])):
        return np.asarray(puck_track[k], float)
    return None


def remembered(mem: AttackerMemory, pos: np.ndarray, inputs: dict[str, float]
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """(points, weights or None) of one frame ``pos`` (NaN rows: not seen) through ``mem``:
    faded weights with ``inputs["fade"]`` > 0, else held positions (weights None)."""
    if inputs["fade"] > 0:
        return mem.update_weighted(pos)
    if inputs["hold"] > 0:
        return mem.update(pos), None
    return pos[np.all(np.isfinite(pos), axis=1)], None


class CalibratedDefence:
    """The formation model as a closed-loop defence (one instance per run)."""

    name = "calibrated"
    last_phi = None

    def __init__(self, model: FormationModel, goal: np.ndarray, width: float, vmax: float,
                 fps: float, puck_track: np.ndarray | None = None, model_path: str = "",
                 attacker_track: np.ndarray | None = None) -> None:
        self.model = model
        self.goal = np.asarray(goal, float)
        self.width = float(width)
        self.vmax = float(vmax)
        self.dt = 1.0 / float(fps)
        self.puck_track = puck_track
        self.attacker_track = attacker_track
        self.model_path = model_path
        self.k = 0
        self.attack = AttackerMemory(model.inputs["hold"], model.inputs["extrap"], self.dt,
                                     model.inputs["fade"])
        self.puck_filter = PuckFilter(model.inputs["puck_tau"], self.dt)
        self.memory: np.ndarray | None = None
        self.prev_cols: np.ndarray | None = None
        self.prev_t: np.ndarray | None = None
        self.last_targets: np.ndarray | None = None
        self.offset: np.ndarray | None = None

    def targets(self, state: State) -> np.ndarray | None:
        """(n, 2) slot points (before assignment) of this frame, or None (nothing seen yet)."""
        pts, wts = self.seen_attackers(state)
        if len(pts):
            puck = self.puck_filter.update(puck_point(self.puck_track, self.k, state))
            self.memory = self.model.predict(pts, puck, self.goal, self.width, wts)
        if self.memory is None:
            return None
        return extend(self.memory, len(state.defenders), self.goal)

    def seen_attackers(self, state: State) -> tuple[np.ndarray, np.ndarray | None]:
        """(points, weights or None) the features read: the attackers in ``state``, plus the
        remembered ones when the model keeps a memory and the attack's track tells who is who
        (the attackers present in the track at this frame, in track order, are those of
        ``state``)."""
        a = np.asarray(state.attackers, float).reshape(-1, 2)
        tr = self.attacker_track
        inp = self.model.inputs
        if (inp["hold"] <= 0 and inp["fade"] <= 0) or tr is None or self.k >= len(tr):
            return a, None
        pres = np.all(np.isfinite(tr[self.k]), axis=1)
        if int(pres.sum()) != len(a):
            return a, None
        pos = np.full((len(pres), 2), np.nan)
        pos[pres] = a
        return remembered(self.attack, pos, inp)

    def command(self, state: State) -> Command:
        d = np.asarray(state.defenders, float)
        sl = self.targets(state)
        self.k += 1
        if sl is None:
            return command_towards(d, d, 0.0, self.vmax)
        pol = self.model.policy
        cost = np.hypot(d[:, None, 0] - sl[None, :, 0], d[:, None, 1] - sl[None, :, 1])
        cols = assign(cost)
        rows = np.arange(len(d))
        if self.prev_cols is not None and len(self.prev_cols) == len(cols):
            if cost[rows, self.prev_cols].sum() <= cost[rows, cols].sum() + pol["hyst"]:
                cols = self.prev_cols
        t = sl[cols]
        if self.offset is None:  # where each defender starts, relative to its slot
            self.offset = d - t
        if pol["mem"] > 0:
            t = t + self.offset * np.exp(-(self.k - 1) * self.dt / pol["mem"])
        same = self.prev_cols is not None and np.array_equal(cols, self.prev_cols)
        vt = ((t - self.prev_t) / self.dt if same and self.prev_t is not None
              else np.zeros_like(t))
        vt = np.clip(vt, -self.vmax, self.vmax)
        self.prev_cols, self.prev_t, self.last_targets = cols, t, t
        u = pol["kp"] * (t - d) + pol["kv"] * vt
        speed = np.hypot(u[:, 0], u[:, 1])
        fast = speed > self.vmax
        u[fast] *= (self.vmax / speed[fast])[:, None]
        cmd = command_towards(d, t, 0.0, self.vmax)  # cent = the targets, no pass cut
        uu = np.array(u)
        uu.setflags(write=False)
        return replace(cmd, u=uu, u_nom=uu)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "model": self.model_path or "default",
                "policy": dict(self.model.policy), "slots": self.model.K,
                "provenance": self.model.provenance}
