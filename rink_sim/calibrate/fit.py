"""Fitting the calibrated defence's formation model (deterministic; numpy).

**Design** (:func:`design`): every frame of a power play with >= 1 attacker seen gives the
features of :func:`rink_sim.defences.calibrated.features` (the puck: the holder's position, else
the tracked puck); the targets are the real killers seen in that frame, kept only on in-zone
frames (:func:`~rink_sim.calibrate.windows.in_zone_mask`).

**Fit** (:func:`fit_model`): alternating assignment regression. Slots start as a box around the
attackers' centroid; then, ``iters`` times: per frame, the real killers seen are optimally matched
to the current slot predictions; each slot is a ridge regression (``lam``; the constant is not
penalised) of the standardised features onto the killers matched to it (mirrored frame; with
the soft mirror, :data:`INPUTS`, the x and y of each slot are solved on the soft mirror's design
rows, :func:`~rink_sim.calibrate.slots.soft_rows`, against the killers on the rink).

**Rollout tuning** (:func:`tune_policy`): the policy gains (kp, kv, hyst) by closed-loop rollouts
on the training games' in-zone windows, one candidate per task on the Dask engine
(:mod:`rink_sim.dist.engine`); the candidate with the lowest pooled matched distance wins (ties:
the first in the grid order).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from controllers.command import State
from rink_sim.calibrate.slots import (
    _standardise,
    frame_scores,
    match,
    mirrored,
    predict_rows,
    soft_rows,
)
from rink_sim.calibrate.windows import (
    in_zone_mask,
    matched_distance,
    rollout,
    sub_scene,
    zone_windows,
)
from rink_sim.defences.attack_memory import DEFAULT_INPUTS, AttackerMemory, PuckFilter
from rink_sim.defences.calibrated import (
    N_FEAT,
    CalibratedDefence,
    FormationModel,
    features,
    remembered,
)
from rink_sim.dist.engine import Engine, Task, run_tasks
from rink_sim.sim.scene import Scene

PROVENANCE = ("trained on Stathletes Big Data Cup 2022 tracking (public, non-commercial)")
K_SLOTS = 4
NMAX = 6
POLICY_CANDIDATES: tuple[dict[str, float], ...] = (
    {"kp": 1.0, "kv": 1.0, "hyst": 1.0, "mem": 1.0},
    {"kp": 0.7, "kv": 1.0, "hyst": 1.0, "mem": 1.0},
    {"kp": 1.5, "kv": 1.0, "hyst": 1.0, "mem": 1.0},
    {"kp": 1.0, "kv": 1.0, "hyst": 1.0, "mem": 0.0},
    {"kp": 2.0, "kv": 1.0, "hyst": 1.0, "mem": 0.0},
    {"kp": 1.0, "kv": 0.5, "hyst": 1.0, "mem": 1.0},
    {"kp": 1.0, "kv": 1.0, "hyst": 0.0, "mem": 1.0},
    {"kp": 1.0, "kv": 1.0, "hyst": 1.0, "mem": 3.0},
)
"""The gain settings rollout tuning tries, in this order (``--budget N``: the first N)."""
ROBUST_EPS = 0.5
"""Metres: matches closer than this weigh as much as one at this distance (the IRLS floor)."""
LAM_GRID = (30.0, 100.0, 300.0, 1000.0)
INPUTS: dict[str, float] = {"hold": 0.0, "extrap": 0.0, "soft": 0.0, "fade": 0.0,
                            "puck_tau": 0.0}
"""The attacker memory and soft mirror the fit gives its models (see
:mod:`rink_sim.defences.attack_memory`)."""


def goal_of(scene: Scene) -> np.ndarray:
    from controllers.params import Params

    return np.asarray(scene.rink.density_geometry(Params()).goal, float)


class Design(NamedTuple):
    """Every frame of some power plays with an attacker seen (N rows)."""

    Phi: np.ndarray
    """(N, N_FEAT) features"""
    S: np.ndarray
    """(N,) mirror signs"""
    R: np.ndarray
    """(N, NMAX, 2) the real killers seen, NaN-padded"""
    zone: np.ndarray
    """(N,) in-zone frames (:func:`~rink_sim.calibrate.windows.in_zone_mask`): fitted on"""
    win: np.ndarray
    """(N,) frames of the in-zone windows (:func:`~rink_sim.calibrate.windows.zone_windows`):
    scored on"""
    Alt: np.ndarray
    """(N, N_FEAT) the features in the other frame (mirror sign −S), for the soft mirror"""
    Dy: np.ndarray
    """(N,) the attackers' centroid's y offset from the middle [m]"""

    def part(self, sel: np.ndarray) -> tuple[np.ndarray, ...]:
        """(Phi, S, R, Alt, Dy) of the rows ``sel``."""
        return self.Phi[sel], self.S[sel], self.R[sel], self.Alt[sel], self.Dy[sel]


def design(scenes: Sequence[Scene], inputs: dict[str, float] | None = None) -> Design:
    """The :class:`Design` of ``scenes`` (imported power plays); ``inputs``: the model's
    attacker memory (:class:`~rink_sim.defences.attack_memory.AttackerMemory`, run over each
    power play's frames as the defence runs it)."""
    inp = {**DEFAULT_INPUTS, **(inputs or {})}
    P, S, R, Z, Wn, A, D = [], [], [], [], [], [], []
    for sc in scenes:
        mem = AttackerMemory(inp["hold"], inp["extrap"], 1.0 / sc.fps, inp["fade"])
        pf = PuckFilter(inp["puck_tau"], 1.0 / sc.fps)
        assert sc.defenders_real is not None
        goal, width = goal_of(sc), sc.rink.width
        zone = in_zone_mask(sc)
        win = np.zeros(sc.n_frames, bool)
        for a, b in zone_windows(sc):
            win[a:b] = True
        ids = sc.attacker_ids
        for k in range(sc.n_frames):
            pres = np.all(np.isfinite(sc.attackers[k]), axis=1)
            pts, wts = remembered(mem, sc.attackers[k], inp)
            if not len(pts):
                continue
            h = sc.puck_holder[k]
            puck = None
            if h is not None and pres[ids.index(h)]:
                puck = sc.attackers[k, ids.index(h)]
            elif sc.puck is not None and np.all(np.isfinite(sc.puck[k])):
                puck = sc.puck[k]
            pk = pf.update(puck)
            phi, s = features(pts, pk, goal, width, None, wts)
            A.append(features(pts, pk, goal, width, -s, wts)[0])
            D.append(float(np.average(pts[:, 1], weights=wts)) - width / 2.0)
            rr = np.full((NMAX, 2), np.nan)
            seen = sc.defenders_real[k][np.all(np.isfinite(sc.defenders_real[k]), axis=1)]
            rr[:min(len(seen), NMAX)] = seen[:NMAX]
            P.append(phi)
            S.append(s)
            R.append(rr)
            Z.append(zone[k])
            Wn.append(win[k])
    if not P:
        return Design(np.zeros((0, N_FEAT)), np.zeros(0), np.zeros((0, NMAX, 2)),
                      np.zeros(0, bool), np.zeros(0, bool), np.zeros((0, N_FEAT)), np.zeros(0))
    return Design(np.array(P), np.array(S), np.array(R), np.array(Z, bool), np.array(Wn, bool),
                  np.array(A), np.array(D))


def fit_arrays(Phi: np.ndarray, S: np.ndarray, R: np.ndarray, width: float, lam: float = 10.0,
               iters: int = 25, K: int = K_SLOTS, eps: float = ROBUST_EPS,
               Alt: np.ndarray | None = None, Dy: np.ndarray | None = None, soft: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(W, mu, sd) of the alternating assignment regression (see the module doc): after the
    first pass each match is weighted by 1 / max(its distance, ``eps``) (iteratively reweighted
    least squares: the fit minimises the sum of distances, as the score does, not of squares).
    With ``soft`` > 0 (and ``Alt``, ``Dy``) the slots are fitted as the soft mirror predicts
    them (:func:`soft_rows`), on the rink (y − yc); else in the mirrored frame."""
    n, f = Phi.shape
    Z, mu, sd = _standardise(Phi)
    cx, cy = Phi[:, 1] * 10.0, Phi[:, 2] * 10.0
    if soft > 0 and Alt is not None and Dy is not None:
        za = (Alt - mu) / sd
        za[:, 0] = 1.0
        Ax, Ay = soft_rows(Z, S, za, Dy, soft)
        T = R.copy()
        T[..., 1] = R[..., 1] - width / 2.0
        sy = S
    else:
        Ax = Ay = Z
        T = mirrored(R, S, width)
        sy = np.ones(n)
    box = np.array([[-4.0, 3.0], [-4.0, -3.0], [2.0, 4.0], [2.0, -4.0], [-6.0, 0.0]])[:K]
    slots = np.stack([np.stack([cx + o[0], sy * (cy + o[1])], 1) for o in box], 1)
    reg = lam * np.eye(f)
    reg[0, 0] = 1e-6
    W = np.zeros((f, 2 * K))
    for it in range(iters):
        owner = match(T, slots)
        Wn = W.copy()
        for k in range(K):
            rows, js = np.nonzero(owner == k)
            if len(rows) < f:
                continue
            Y = T[rows, js]
            w = (1.0 / np.maximum(np.hypot(*(Y - slots[rows, k]).T), eps) if it
                 else np.ones(len(rows)))
            for c, A in ((0, Ax[rows]), (1, Ay[rows])):
                Aw = A * w[:, None]
                Wn[:, 2 * k + c] = np.linalg.solve(Aw.T @ A + reg * w.mean(), Aw.T @ Y[:, c])
        W = Wn
        slots = np.stack([Ax @ W[:, 0::2], Ay @ W[:, 1::2]], 2)
    return W, mu, sd


MIN_FIT_FRAMES = 2 * N_FEAT
"""The fewest in-zone frames with attackers :func:`fit_model` fits on."""


def game_name(name: str) -> str:
    """The game of an imported power play's name: the name without ``-p<period>-pp<n>`` (a
    name not of that form is its own game)."""
    m = re.match(r"^(.*)-p\d+-pp\d+$", name)
    return m.group(1) if m else name


def window_score(W: np.ndarray, mu: np.ndarray, sd: np.ndarray, rows: Any, width: float,
                 soft: float) -> tuple[float, int]:
    """(sum, count) of the matched distance of the slots placed directly (no dynamics) on the
    design rows ``rows`` (a part of a :class:`Design`), over the frames where it is finite: the
    inner CV's score of one held-out part."""
    md = frame_scores(*predict_rows(W, mu, sd, rows, width, soft))
    ok = np.isfinite(md)
    return float(md[ok].sum()), int(ok.sum())


def choose_lam(parts: dict[str, Design], width: float, grid: Sequence[float] = LAM_GRID,
               soft: float = 0.0) -> tuple[float, dict[str, float]]:
    """The ridge weight of ``grid`` with the lowest inner leave-one-game-out score (slots
    placed directly, no dynamics, on the held-out game's in-zone window frames); ``parts``: the
    design of each training game. A game without window frames is never held out (it has
    nothing to score); fewer than two games, or none to hold out: the grid's middle value."""
    games = sorted(parts)
    held = [g for g in games if parts[g].win.any()]
    if len(games) < 2 or not held:
        return float(grid[len(grid) // 2]), {}
    folds = []  # per held-out game: the other games' in-zone rows and its window rows
    for g in held:
        tr = [parts[h].part(parts[h].zone) for h in games if h != g]
        folds.append((tuple(np.concatenate([p[i] for p in tr]) for i in range(5)),
                      parts[g].part(parts[g].win)))
    scores: dict[str, float] = {}
    for lam in grid:
        tot, cnt = 0.0, 0
        for (Phi, S, R, Alt, Dy), window in folds:
            W, mu, sd = fit_arrays(Phi, S, R, width, lam, Alt=Alt, Dy=Dy, soft=soft)
            s, n = window_score(W, mu, sd, window, width, soft)
            tot, cnt = tot + s, cnt + n
        scores[f"{lam:g}"] = round(tot / max(cnt, 1), 4)
    best = min(grid, key=lambda v: scores[f"{v:g}"])
    return float(best), scores


def fit_model(scenes: Sequence[Scene], lam: float | None = None,
              policy: dict[str, float] | None = None,
              inputs: dict[str, float] | None = None) -> FormationModel:
    """The formation model fitted on ``scenes`` (imported power plays with real killers);
    ``lam`` None: chosen by :func:`choose_lam` on ``scenes``; ``inputs``: the model's attacker
    memory and mirror (default: :data:`INPUTS`)."""
    inp = {**DEFAULT_INPUTS, **(INPUTS if inputs is None else inputs)}
    games = sorted({game_name(s.name) for s in scenes})
    parts = {g: design([s for s in scenes if game_name(s.name) == g], inp) for g in games}
    lam_scores: dict[str, float] = {}
    if lam is None:
        lam, lam_scores = choose_lam(parts, scenes[0].rink.width, soft=inp["soft"])
    tr = [parts[g].part(parts[g].zone) for g in games]
    Phi, S, R, Alt, Dy = (np.concatenate([p[i] for p in tr]) for i in range(5))
    if len(Phi) < MIN_FIT_FRAMES:
        raise ValueError(f"calibrate: {len(Phi)} in-zone frames with attackers; need >= "
                         f"{MIN_FIT_FRAMES}")
    W, mu, sd = fit_arrays(Phi, S, R, scenes[0].rink.width, lam, Alt=Alt, Dy=Dy,
                           soft=inp["soft"])
    info = {"frames": len(Phi), "killer_frames": int(np.all(np.isfinite(R), 2).any(1).sum()),
            "lam": lam, "lam_scores": lam_scores, "scenes": [s.name for s in scenes]}
    return FormationModel(W, mu, sd, policy, PROVENANCE, info, inp)


def windows_of(scenes: Sequence[Scene]) -> list[Scene]:
    return [sub_scene(s, a, b) for s in scenes for a, b in zone_windows(s)]


def defence_factory(model: FormationModel):  # type: ignore[no-untyped-def]
    """``(scene, params, world) -> CalibratedDefence`` for :func:`rollout` (picklable data)."""
    def make(scene: Scene, params, world):  # type: ignore[no-untyped-def]
        return CalibratedDefence(model, goal_of(scene), scene.rink.width, world.vmax, scene.fps,
                                 scene.puck, attacker_track=scene.attackers)
    return make


def score_windows(model: FormationModel, windows: Sequence[Scene]) -> tuple[float, int]:
    """(sum, count) of the matched distance over ``windows`` (one rollout each, no safety QP)."""
    from rink_sim.defences import CALIBRATED_WORLD, defence_world

    wp = defence_world("calibrated", None)
    assert wp is not None and wp.vmax == CALIBRATED_WORLD["vmax"]
    tot, cnt = 0.0, 0
    for w in windows:
        md = rollout(w, defence_factory(model), world=wp)
        ok = np.isfinite(md)
        tot += float(md[ok].sum())
        cnt += int(ok.sum())
    return tot, cnt


def _candidate(model_dict: dict, windows: Sequence[Scene]) -> tuple[float, int]:
    return score_windows(FormationModel.from_dict(model_dict), windows)


def tune_policy(model: FormationModel, windows: Sequence[Scene], budget: int = 6,
                engine: Engine | None = None) -> tuple[FormationModel, list[dict]]:
    """The first ``budget`` settings of POLICY_CANDIDATES scored by closed-loop rollouts on
    ``windows`` as engine tasks; returns the model with the best (ties: the first) and every
    score."""
    grid = [dict(c) for c in POLICY_CANDIDATES[:max(1, budget)]]
    tasks = []
    for i, g in enumerate(grid):
        m = FormationModel(model.W, model.mu, model.sd, g, model.provenance, model.info,
                           model.inputs)
        tasks.append(Task(f"policy-{i}", _candidate, (m.to_dict(), list(windows))))
    out = run_tasks(tasks, engine or Engine(workers=1), "rollout tuning", progress=False)
    scores = []
    for g, r in zip(grid, out.results, strict=True):
        if r is not None:
            scores.append({**g, "score": r[0] / max(r[1], 1)})
    if not scores:
        raise RuntimeError("calibrate: every rollout-tuning candidate failed")
    best = min(scores, key=lambda d: d["score"])
    pol = {k: best[k] for k in grid[0]}
    info = {**model.info, "policy_scores": [{k: round(v, 4) for k, v in s.items()}
                                            for s in scores]}
    return (FormationModel(model.W, model.mu, model.sd, pol, model.provenance, info,
                           model.inputs), scores)


def placed(model: FormationModel, window: Scene) -> np.ndarray:
    """Per-frame matched distance (NaN: no killer seen) of the model's slots themselves on
    ``window``: the targets placed directly, no dynamics and no assignment to defenders (the
    open-loop part of the error)."""
    assert window.defenders_real is not None
    goal, width = goal_of(window), window.rink.width
    d = CalibratedDefence(model, goal, width, 1.0, window.fps, window.puck,
                          attacker_track=window.attackers)
    md = np.full(window.n_frames, np.nan)
    ids = window.attacker_ids
    for k in range(window.n_frames):
        pres = np.all(np.isfinite(window.attackers[k]), axis=1)
        h = window.puck_holder[k]
        hj = ids.index(h) if h is not None and pres[ids.index(h)] else None
        state = State(np.tile(goal, (window.n_defenders, 1)), window.attackers[k, pres],
                      np.zeros((int(pres.sum()), 2)),
                      None if hj is None else int(np.flatnonzero(pres).tolist().index(hj)))
        d.k = k
        t = d.targets(state)
        if t is not None:
            md[k] = matched_distance(t, window.defenders_real[k])
    return md
