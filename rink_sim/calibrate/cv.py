"""Leave-one-game-out cross-validation of defences against real penalty kills.

Fold = one game held out: the calibrated defence is fitted (and its gains tuned by rollouts) on
the other games' power plays only, then every defence is run on the held-out game's in-zone
windows (:mod:`~rink_sim.calibrate.windows`). The fixed defences (paper, static, shadow) fit
nothing. Score: the matched distance pooled over the held-out frames with >= 1 real killer seen
(frame-weighted); "total" pools every game. The calibrated defence runs as ``run --defence
calibrated`` does: its physics defaults (vmax 7 m/s, a_max 4.4 m/s²) behind the safety QP; the
others with the default physics (vmax 3 m/s). :func:`placed_cv` is the quick part of it: the
formation model's own held-out error (its slots placed), without any rollout.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.params import Params
from rink_sim.calibrate.coach import Deviations, short_name
from rink_sim.calibrate.fit import (
    defence_factory,
    fit_model,
    game_name,
    placed,
    tune_policy,
    windows_of,
)
from rink_sim.calibrate.windows import rollout, rollout_positions
from rink_sim.defences import behind_safety, defence_world
from rink_sim.defences.calibrated import FormationModel
from rink_sim.dist.engine import Engine
from rink_sim.sim.scene import Scene

FIXED = ("paper", "static", "shadow")
BINS = ((0.0, 1.0), (1.0, 3.0), (3.0, 6.0), (6.0, 10.0), (10.0, float("inf")))
PLACED = "calibrated slots, placed"
FitFn = Callable[[Sequence[Scene], int, Engine | None], FormationModel]


def game_of(scene: Scene) -> str:
    """The game of an imported power play (its name without ``-p<period>-pp<n>``:
    :func:`~rink_sim.calibrate.fit.game_name`)."""
    return game_name(scene.name)


def fit_fold(train: Sequence[Scene], budget: int, engine: Engine | None,
             inputs: dict[str, float] | None = None) -> FormationModel:
    """The calibrated defence's model from ``train`` only: fit (``inputs``: the model's
    attacker memory and mirror, default :data:`~rink_sim.calibrate.fit.INPUTS`), then rollout
    tuning."""
    model = fit_model(train, inputs=inputs)
    if budget > 1:
        model, _ = tune_policy(model, windows_of(train), budget, engine)
    return model


def calibrated_maker(model: FormationModel) -> Callable[..., Any]:
    """``model`` as the calibrated defence, behind its safety QP exactly as
    ``make_defence("calibrated")`` puts it there (:func:`rink_sim.defences.behind_safety`)."""
    inner = defence_factory(model)

    def make(scene: Scene, params: Params, world: Any) -> Any:
        return behind_safety("calibrated", inner(scene, params, world), scene, params, world)
    return make


@dataclass
class CvResult:
    games: list[str]
    sums: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    """defence -> game -> [sum, count]"""
    by_time: dict[str, list[list[float]]] = field(default_factory=dict)
    """defence -> per BINS [sum, count] (time since the window start)"""
    models: dict[str, dict] = field(default_factory=dict)
    fitted: dict[str, dict] = field(default_factory=dict)
    coach: Deviations = field(default_factory=Deviations)
    """the calibrated defence's (as shipped) deviations per power play and killer"""

    def add(self, name: str, game: str, md: np.ndarray, fps: float) -> None:
        ok = np.isfinite(md)
        cell = self.sums.setdefault(name, {}).setdefault(game, [0.0, 0])
        cell[0] += float(md[ok].sum())
        cell[1] += int(ok.sum())
        bins = self.by_time.setdefault(name, [[0.0, 0] for _ in BINS])
        t = np.arange(len(md)) / fps
        for b, (a, e) in zip(bins, BINS, strict=True):
            sel = ok & (t >= a) & (t < e)
            b[0] += float(md[sel].sum())
            b[1] += int(sel.sum())

    def mean(self, name: str, games: Sequence[str] | None = None) -> float:
        gs = self.games if games is None else games
        cells = [self.sums[name][g] for g in gs if g in self.sums.get(name, {})]
        n = sum(c[1] for c in cells)
        return sum(c[0] for c in cells) / n if n else float("nan")

    def table(self) -> str:
        head = "| defence | " + " | ".join(self.games) + " | total |"
        lines = [head, "|---|" + "---|" * (len(self.games) + 1)]
        for name in self.sums:
            cells = [f"{self.mean(name, [g]):.2f}" for g in self.games]
            lines.append(f"| {name} | " + " | ".join(cells) + f" | {self.mean(name):.2f} |")
        frames = [str(self.sums[next(iter(self.sums))].get(g, [0, 0])[1]) for g in self.games]
        lines.append("| frames scored | " + " | ".join(frames) + " | |")
        return "\n".join(lines)

    def time_table(self) -> str:
        cols = [f"{a:g}-{e:g} s" if np.isfinite(e) else f">{a:g} s" for a, e in BINS]
        lines = ["| defence | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
        for name, bins in self.by_time.items():
            lines.append(f"| {name} | " + " | ".join(
                f"{b[0] / b[1]:.2f}" if b[1] else "-" for b in bins) + " |")
        return "\n".join(lines)


def cross_validate(scenes: Sequence[Scene], budget: int = 4, engine: Engine | None = None,
                   fit: FitFn = fit_fold, fixed: Sequence[str] = FIXED,
                   log: Callable[[str], None] = lambda s: None,
                   fitted_baselines: bool = True) -> CvResult:
    """Leave-one-game-out CV over ``scenes`` (imported power plays of >= 2 games); with
    ``fitted_baselines`` also the fitted mix and the paper-fitted defence (``budget``
    candidates), both fitted on the training games only."""
    games = sorted({game_of(s) for s in scenes})
    if len(games) < 2:
        raise ValueError(f"calibrate --cv game: the scenes hold {len(games)} game(s); need >= 2")
    res = CvResult(games)
    wins = {g: windows_of([s for s in scenes if game_of(s) == g]) for g in games}
    for name in fixed:
        for g in games:
            for w in wins[g]:
                res.add(name, g, rollout(w, name), w.fps)
        log(f"{name}: {res.mean(name):.3f} m")
    wp = defence_world("calibrated", None)
    if fitted_baselines:  # the floor: a chaser that knows the answer (not a defence)
        from rink_sim.calibrate.baselines import oracle_maker

        for label, world in (("oracle 3 m/s (floor)", None), ("oracle 7 m/s (floor)", wp)):
            for g in games:
                for w in wins[g]:
                    res.add(label, g, rollout(w, oracle_maker, world=world), w.fps)
            log(f"{label}: {res.mean(label):.3f} m")
    for g in games:
        train = [s for s in scenes if game_of(s) != g]
        if fitted_baselines:
            from rink_sim.calibrate.baselines import fit_mix, fit_paper, mix_maker, paper_setting

            b, c = fit_mix(train)
            for w in wins[g]:
                res.add("fitted mix", g, rollout(w, mix_maker(b, c)), w.fps)
            values, train_score = fit_paper(train, budget, engine)
            prm, pwp = paper_setting(values)
            for w in wins[g]:
                res.add("paper-fitted", g, rollout(w, "paper", prm, pwp), w.fps)
            res.fitted[g] = {"mix": {"b": round(b, 4), "c": round(c, 4)},
                             "paper": {k: round(v, 4) for k, v in values.items()},
                             "paper_train_score": round(train_score, 4)}
            log(f"fold {g}: mix {res.mean('fitted mix', [g]):.3f} m (b={b:.3f} c={c:.3f}), "
                f"paper-fitted {res.mean('paper-fitted', [g]):.3f} m")
        model = fit(train, budget, engine)
        res.models[g] = model.to_dict()
        for w in wins[g]:
            md = res.coach.add(w, rollout_positions(w, calibrated_maker(model), world=wp))
            res.add("calibrated", g, md, w.fps)
        for w in wins[g]:  # the same model without the safety QP (its cost, measured)
            res.add("calibrated, no QP", g, rollout(w, defence_factory(model), world=wp), w.fps)
        for w in wins[g]:  # its slots placed directly: the model's own error, no dynamics
            res.add(PLACED, g, placed(model, w), w.fps)
        log(f"fold {g}: calibrated {res.mean('calibrated', [g]):.3f} m (policy {model.policy})")
    return res


def placed_cv(scenes: Sequence[Scene], inputs: dict[str, float] | None = None,
              lam: float | None = None, log: Callable[[str], None] = lambda s: None
              ) -> CvResult:
    """The quick leave-one-game-out of the formation model alone (``calibrate --cv placed``):
    per fold the model is fitted on the other games (its ridge weight by the inner CV on them,
    unless ``lam``) and its slots are placed on the held-out game's in-zone windows
    (:func:`~rink_sim.calibrate.fit.placed`). The row equals :func:`cross_validate`'s
    "calibrated slots, placed" (the gains play no part in it); no rollouts, so it takes about a
    minute on the shared games instead of many."""
    games = sorted({game_of(s) for s in scenes})
    if len(games) < 2:
        raise ValueError(f"calibrate --cv placed: the scenes hold {len(games)} game(s); "
                         "need >= 2")
    res = CvResult(games)
    for g in games:
        model = fit_model([s for s in scenes if game_of(s) != g], lam, inputs=inputs)
        res.models[g] = model.to_dict()
        for w in windows_of([s for s in scenes if game_of(s) == g]):
            res.add(PLACED, g, placed(model, w), w.fps)
        log(f"fold {g}: slots placed {res.mean(PLACED, [g]):.3f} m "
            f"(ridge weight {model.info['lam']:g})")
    return res


def cv_chart(res: CvResult, path: Any) -> list[Any]:
    """Grouped bars: held-out matched distance per defence, one group per game and the total."""
    from rink_sim.analysis.charts import Panel, Series, save_chart

    cats = [*res.games, "total"]
    short = [short_name(g) for g in cats]
    series = [Series(name, short,
                     [res.mean(name, [g]) if g != "total" else res.mean(name) for g in cats])
              for name in res.sums]
    panel = Panel("held-out matched distance to the real killers", "held-out game",
                  "matched distance [m]", series, kind="bar")
    return save_chart([panel], path, title="leave-one-game-out CV", formats=("png",))
