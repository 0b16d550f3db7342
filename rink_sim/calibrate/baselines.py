"""Two fitted baselines of the cross-validation: the fitted mix and the paper's defence fitted.

* **fitted mix** (:class:`MixDefence`): defender targets ``(1 − b − c)·a + b·puck + c·P_goal``
  for the attackers ``a`` nearest the goal point (puck: the holder, else the attackers'
  centroid), optimally assigned; ``(b, c)`` by least squares against the real killers of the
  training games' in-zone frames, alternating with the optimal matching (:func:`fit_mix`).
* **paper-fitted** (:func:`fit_paper`): the paper's defence with its parameters (p, k, σ², goal
  offset, distance radius, the CBF's α gain, Alg. 3's gains, the force controller's time
  constant τ and the speed cap vmax) chosen by a seeded TPE search
  (optuna, extra ``calibrate``) under a budget of candidates, each scored by closed-loop rollouts
  of the training windows as tasks on the Dask engine. The default parameters are candidate 0.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from controllers.command import Command, State
from controllers.params import Params
from rink_sim.calibrate.fit import goal_of, windows_of
from rink_sim.calibrate.windows import in_zone_mask, rollout
from rink_sim.defences.baselines import goal_side_targets
from rink_sim.dist.engine import Engine, Task, run_tasks
from rink_sim.errors import ConfigError
from rink_sim.sim.defence import command_towards
from rink_sim.sim.physics import WorldParams
from rink_sim.sim.scene import Scene

PAPER_SPACE: dict[str, tuple[float, float]] = {
    "p": (0.2, 20.0), "k": (0.3, 4.0), "sigma2": (1.0, 30.0), "goal_offset": (0.0, 4.0),
    "distance_radius": (10.0, 45.0), "alpha_gain": (0.2, 5.0),
    "alg3_near_gain": (0.0, 0.5), "alg3_far_gain": (0.0, 0.5),
    "tau": (0.1, 0.6), "vmax": (3.0, 7.0),
}
WORLD_KEYS = {"tau", "vmax"}
"""Keys of PAPER_SPACE that are physics (:class:`WorldParams`); vmax is also the controller's
cap (Params.vmax). 7 m/s keeps vmax·max_dt inside the non-tunnelling bound."""
LOG_KEYS = {"p", "sigma2", "alpha_gain"}


def mix_targets(d: np.ndarray, a: np.ndarray, puck: np.ndarray, goal: np.ndarray, b: float,
                c: float) -> np.ndarray:
    """The fitted mix's targets: each of the attackers nearest the goal gives the spot
    ``(1 − b − c)·attacker + b·puck + c·goal``, assigned like the shadow's."""
    return goal_side_targets(d, a, goal, lambda chosen: (1 - b - c) * chosen + b * puck + c * goal)


class MixDefence:
    name = "mix"
    last_phi = None

    def __init__(self, goal: np.ndarray, b: float, c: float, params: Params) -> None:
        self.goal, self.b, self.c, self.params = np.asarray(goal, float), b, c, params

    def command(self, state: State) -> Command:
        a = np.asarray(state.attackers, float).reshape(-1, 2)
        puck = (a[state.puck_holder] if state.puck_holder is not None
                else a.mean(0) if len(a) else self.goal)
        t = mix_targets(np.asarray(state.defenders, float), a, puck, self.goal, self.b, self.c)
        return command_towards(state.defenders, t, 3.0 * self.params.k, self.params.vmax)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "b": self.b, "c": self.c}


def fit_mix(train: Sequence[Scene], iters: int = 10) -> tuple[float, float]:
    rows = []
    for s in train:
        assert s.defenders_real is not None
        goal = goal_of(s)
        for k in np.flatnonzero(in_zone_mask(s)):
            pres = np.all(np.isfinite(s.attackers[k]), 1)
            r = s.defenders_real[k][np.all(np.isfinite(s.defenders_real[k]), 1)]
            if len(r) == 0:
                continue
            a = s.attackers[k][pres]
            h = s.puck_holder[k]
            hj = s.attacker_ids.index(h) if h is not None else -1
            p = s.attackers[k, hj] if hj >= 0 and pres[hj] else a.mean(0)
            o = np.argsort(np.hypot(a[:, 0] - goal[0], a[:, 1] - goal[1]), kind="stable")
            rows.append((a[o[:s.n_defenders]], p, r, goal))
    b, c = 0.0, 1.0 / 3.0
    for _ in range(iters):
        X, Y = [], []
        for a, p, r, goal in rows:
            t = (1 - b - c) * a + b * p + c * goal
            cost = np.hypot(r[:, None, 0] - t[None, :, 0], r[:, None, 1] - t[None, :, 1])
            i, j = linear_sum_assignment(cost)
            for ii, jj in zip(i, j, strict=True):
                X.append(np.stack([p - a[jj], goal - a[jj]], 1))
                Y.append(r[ii] - a[jj])
        sol = np.linalg.lstsq(np.concatenate(X), np.concatenate(Y), rcond=None)[0]
        b, c = float(sol[0]), float(sol[1])
    return b, c


def mix_maker(b: float, c: float) -> Any:
    def make(scene: Scene, params: Params, world: Any) -> MixDefence:
        return MixDefence(goal_of(scene), b, c, params)
    return make


def paper_setting(values: dict[str, float]) -> tuple[Params, WorldParams]:
    """(controller, physics) parameters of a PAPER_SPACE point (missing keys: defaults)."""
    world = {k: v for k, v in values.items() if k in WORLD_KEYS}
    ctrl = {k: v for k, v in values.items() if k not in WORLD_KEYS or k == "vmax"}
    return (dataclasses.replace(Params(), **dict[str, Any](ctrl)),
            dataclasses.replace(WorldParams(), **dict[str, Any](world)))


def paper_defaults() -> dict[str, float]:
    base, wp = Params(), WorldParams()
    return {k: float(getattr(wp if k in WORLD_KEYS - {"vmax"} else base, k)) for k in PAPER_SPACE}


def score_paper(values: dict[str, float], windows: Sequence[Scene]) -> tuple[float, int]:
    prm, wp = paper_setting(values)
    tot, cnt = 0.0, 0
    for w in windows:
        md = rollout(w, "paper", prm, wp)
        ok = np.isfinite(md)
        tot += float(md[ok].sum())
        cnt += int(ok.sum())
    return tot, cnt


def fit_paper(train: Sequence[Scene], budget: int, engine: Engine | None = None,
              seed: int = 0, batch: int = 2) -> tuple[dict[str, float], float]:
    """(best parameter values, their training score) of a seeded TPE search of PAPER_SPACE."""
    try:
        import optuna
    except ImportError:
        raise ConfigError("calibrate: the paper-parameter fit needs optuna; install the extra: "
                          "pip install 'rink_sim[calibrate]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.TPESampler(seed=seed))
    study.enqueue_trial(paper_defaults())
    wins = windows_of(train)
    done = 0
    while done < budget:
        trials = [study.ask() for _ in range(min(batch, budget - done))]
        vals = [{k: t.suggest_float(k, lo, hi, log=k in LOG_KEYS)
                 for k, (lo, hi) in PAPER_SPACE.items()} for t in trials]
        tasks = [Task(f"paper-{done + i}", score_paper, (v, wins)) for i, v in enumerate(vals)]
        out = run_tasks(tasks, engine or Engine(workers=1), "paper fit", progress=False)
        for t, r in zip(trials, out.results, strict=True):
            if r is None:
                study.tell(t, state=optuna.trial.TrialState.FAIL)
            else:
                study.tell(t, r[0] / max(r[1], 1))
        done += len(trials)
    return dict(study.best_params), float(study.best_value)


class OracleTrack:
    """Not a defence: chases the real killers seen (optimal assignment, gain 4/s, the physics'
    vmax) and holds otherwise. It uses the answer; its error is the floor that the physics (speed
    cap, lag) and the killers out of view leave to any defence."""

    name = "oracle"
    last_phi = None

    def __init__(self, real: np.ndarray, vmax: float) -> None:
        self.real, self.vmax, self.k = real, float(vmax), 0

    def command(self, state: State) -> Command:
        d = np.asarray(state.defenders, float)
        r = self.real[min(self.k, len(self.real) - 1)]
        self.k += 1
        r = r[np.all(np.isfinite(r), axis=1)]
        t = d.copy()
        if len(r):
            cost = np.hypot(d[:, None, 0] - r[None, :, 0], d[:, None, 1] - r[None, :, 1])
            i, j = linear_sum_assignment(cost)
            t[i] = r[j]
        return command_towards(d, t, 4.0, self.vmax)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name}


def oracle_maker(scene: Scene, params: Params, world: Any) -> OracleTrack:
    assert scene.defenders_real is not None
    return OracleTrack(scene.defenders_real, world.vmax)
