"""How does the formation model's held-out error fall with more training data? Measured.

``calibrate --cv placed`` scores the calibrated defence's formation model leave-one-game-out: fit
on two games' power plays, its slots placed on the third game's in-zone windows. This tool refits
the same model on less data, per held-out game, and scores each fit the same way:

* (a) **one game**: each single other game (with 3 games, 6 train/test pairs);
* (b) **both games**: the CV's folds themselves (the shipped fit on every other power play);
* (c) **power-play subsets**: seeded random subsets of the other games' power plays, of each size
  of ``--sizes`` (``--seeds`` draws each), up to all of them, which is (b). Power plays with no
  in-zone frame or no window frame are never drawn (the inner ridge CV scores each training
  game on its window frames), and a subset with fewer in-zone frames than the fit accepts is
  drawn again.

Every fit is the shipped one, :func:`rink_sim.calibrate.fit.fit_model`: the model's inputs
(:data:`~rink_sim.calibrate.fit.INPUTS`), :func:`~rink_sim.calibrate.fit.design`, the ridge
weight by the inner leave-one-game-out of :func:`~rink_sim.calibrate.fit.choose_lam` on the
training games (one training game: the grid's middle, 300, as the CV does), then
:func:`~rink_sim.calibrate.fit.fit_arrays`. Each fit is scored as the inner CV scores: the 4
slots of :func:`~rink_sim.calibrate.slots.predict_rows` against the killers seen on the held-out
power plays' window frames (:func:`~rink_sim.calibrate.slots.frame_scores`), pooled
frame-weighted per game and over the games. That differs from ``--cv placed``
(:func:`~rink_sim.calibrate.fit.placed`) only on the one power play with 5 killers, where the
defence adds a fifth point; ``--placed`` also runs the CV's own scorer on (b) to show it.

The pooled curve (per size: the mean over draws of the error pooled over the held-out games,
against the mean training frames) is fitted with ``err(n) = a + b * (n / 1000) ^ (-c)``
(n: in-zone training frames, 30 per second). The asymptote ``a`` comes with a bootstrap
interval (the held-out power plays resampled within each game, the draws within each size, the
curve refitted) and the per-game fits. The in-sample score (fitted on every power play, scored on
them; and each game fitted on itself) is printed as a lower reference: more data of the same kind
cannot bring the held-out error below what the model reaches on the frames it was fitted on.

Run: ``python tools/learning_curve.py renders/bdc [--seeds 5] [--out docs/img/x.png]``
(scenes imported by ``import-bdc``; 400 s on the shared games with ``--seeds 8 --placed``;
run it under ``nice -n 19``).
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from rink_sim.calibrate.coach import short_name as _short
from rink_sim.calibrate.cv import PLACED, placed_cv
from rink_sim.calibrate.fit import (
    INPUTS,
    MIN_FIT_FRAMES,
    Design,
    design,
    fit_model,
    window_score,
)
from rink_sim.calibrate.fit import game_name as game_of  # the CV's rule
from rink_sim.defences.attack_memory import DEFAULT_INPUTS
from rink_sim.defences.calibrated import FormationModel
from rink_sim.sim.scene import Scene, load_scene

MIN_FRAMES = MIN_FIT_FRAMES
"""The fewest in-zone frames :func:`~rink_sim.calibrate.fit.fit_model` fits on."""
SIZES = (1, 2, 3, 5, 7)
GOALS = (2.0, 2.5)


def subsets(frames: Mapping[str, int], held: str, sizes: Sequence[int], draws: int, seed: int,
            min_frames: int = MIN_FRAMES) -> dict[int, list[tuple[str, ...]]]:
    """Seeded subsets of the training pool of held-out game ``held``: the power plays of
    ``frames`` (name -> in-zone frames) of every other game with >= 1 in-zone frame. Per size
    smaller than the pool, ``draws`` subsets drawn without replacement (sorted names), each
    drawn again until it holds >= ``min_frames`` frames; the same arguments give the same
    subsets (the generator is seeded by ``seed``, the game's name and the size)."""
    pool = sorted(n for n, f in frames.items() if f > 0 and game_of(n) != held)
    out: dict[int, list[tuple[str, ...]]] = {}
    for k in sizes:
        if not 1 <= k < len(pool):
            continue
        rng = np.random.default_rng([seed, zlib.crc32(held.encode()), k])
        got: list[tuple[str, ...]] = []
        for _ in range(draws):
            for _try in range(1000):
                pick = tuple(sorted(pool[i] for i in rng.choice(len(pool), k, replace=False)))
                if sum(frames[n] for n in pick) >= min_frames:
                    break
            else:
                raise ValueError(f"no {k} power plays of the pool hold {min_frames} frames")
            got.append(pick)
        out[k] = got
    return out


def saturating(n: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    """``a + b * (n / 1000) ^ (-c)``: the error after ``n`` training frames."""
    return a + b * (np.asarray(n, float) / 1000.0) ** (-c)


def _least_squares(f: Callable[..., np.ndarray], x: np.ndarray, y: np.ndarray,
                   p0: Sequence[float], lo: Sequence[float], hi: Sequence[float]
                   ) -> tuple[float, ...]:
    import warnings

    from scipy.optimize import OptimizeWarning, curve_fit

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OptimizeWarning)
        p, _ = curve_fit(f, x, y, p0=p0, bounds=(lo, hi), maxfev=20000)
    return tuple(float(v) for v in p)


def fit_curve(n: Sequence[float], err: Sequence[float]) -> tuple[float, float, float]:
    """(a, b, c) of :func:`saturating` by least squares (a, b >= 0; 0.05 <= c <= 3)."""
    x, y = np.asarray(n, float), np.asarray(err, float)
    p0 = (max(float(y.min()) - 0.2, 0.0), max(float(y.max() - y.min()), 0.1), 0.5)
    a, b, c = _least_squares(saturating, x, y, p0, (0.0, 0.0, 0.05), (20.0, 1e3, 3.0))
    return a, b, c


def fit_joint(n: Sequence[float], held: Sequence[float], n_in: Sequence[float],
              own: Sequence[float]) -> tuple[float, float, float, float, float]:
    """(a, b, c, d, e): the held-out curve ``a + b (n/1000)^-c`` and the in-sample curve
    ``a - d (n/1000)^-e`` fitted together, one asymptote ``a`` (the error that infinitely many
    frames of the same kind would give, approached from above held out and from below
    in-sample)."""
    x = np.concatenate([np.asarray(n, float), np.asarray(n_in, float)])
    y = np.concatenate([np.asarray(held, float), np.asarray(own, float)])
    m = len(held)

    def f(xx: np.ndarray, a: float, b: float, c: float, d: float, e: float) -> np.ndarray:
        t = np.asarray(xx, float) / 1000.0
        return np.concatenate([a + b * t[:m] ** -c, a - d * t[m:] ** -e])

    p0 = (float(np.mean(y)), 0.5, 0.5, 0.5, 0.5)
    a, b, c, d, e = _least_squares(f, x, y, p0, (0.0, 0.0, 0.05, 0.0, 0.05),
                                   (20.0, 1e3, 3.0, 1e3, 3.0))
    return a, b, c, d, e


def frames_for(err: float, a: float, b: float, c: float) -> float:
    """The training frames at which the curve reaches ``err`` (inf: never, ``a`` >= ``err``)."""
    if err <= a:
        return float("inf")
    return 1000.0 * (b / (err - a)) ** (1.0 / c)


def _scores(model: FormationModel, parts: Mapping[str, Design], names: Sequence[str],
            width: float) -> np.ndarray:
    """(len(names), 2): the sum and count of the slots' matched distance on each power play's
    window frames (the inner CV's scorer)."""
    out = np.zeros((len(names), 2))
    soft = model.inputs.get("soft", 0.0)
    for i, n in enumerate(names):
        d = parts[n]
        if not d.win.any():
            continue
        out[i] = window_score(model.W, model.mu, model.sd, d.part(d.win), width, soft)
    return out


def _mean(s: np.ndarray) -> float:
    return float(s[..., 0].sum() / max(s[..., 1].sum(), 1))


class Curves:
    """Every fit's training frames and its per-held-out-power-play (sum, count)."""

    def __init__(self, scenes: Sequence[Scene], log: Callable[[str], None]) -> None:
        self.scenes = {s.name: s for s in scenes}
        self.names = sorted(self.scenes)
        self.games = sorted({game_of(n) for n in self.names})
        self.width = scenes[0].rink.width
        inp = {**DEFAULT_INPUTS, **INPUTS}
        self.parts = {n: design([self.scenes[n]], inp) for n in self.names}
        self.frames = {n: int(self.parts[n].zone.sum()) for n in self.names}
        self.pool = {n: f if self.parts[n].win.any() else 0 for n, f in self.frames.items()}
        """the frames the sampler sees: 0 (never drawn) without a window frame, which the
        inner ridge CV needs of every training game"""
        self.of = {g: [n for n in self.names if game_of(n) == g] for g in self.games}
        self.log = log
        self.step = 0

    def fit(self, train: Sequence[str], scored: Sequence[str], what: str,
            lam: float | None = None) -> tuple[int, float, np.ndarray, np.ndarray]:
        """Fit on ``train`` (the shipped fit; ``lam`` None: its ridge by the inner CV);
        (frames, ridge, scores on ``scored``, scores on ``train`` itself)."""
        t0 = time.perf_counter()
        model = fit_model([self.scenes[n] for n in train], lam)
        held = _scores(model, self.parts, scored, self.width)
        own = _scores(model, self.parts, train, self.width)
        self.step += 1
        self.log(f"[{self.step}] {what}: {len(train)} power plays, {model.info['frames']} "
                 f"frames, ridge {model.info['lam']:g}: {_mean(held):.3f} m held out, "
                 f"{_mean(own):.3f} m in-sample ({time.perf_counter() - t0:.1f} s)")
        return int(model.info["frames"]), float(model.info["lam"]), held, own


def run(c: Curves, sizes: Sequence[int], draws: int, seed: int, boot: int,
        rng_seed: int = 0) -> dict:
    """Every measurement; the dict the report and the chart are made of."""
    G = c.games
    single: dict[tuple[str, str], tuple[int, np.ndarray]] = {}
    for g in G:
        for h in G:
            if h != g:
                n, _, s, _ = c.fit(c.of[h], c.of[g], f"one game: {_short(h)} -> {_short(g)}")
                single[(h, g)] = n, s
    pts: dict[int, list[dict]] = {}  # size (0 = all) -> per draw: game -> (frames, held, own)
    lam_all: dict[str, float] = {}
    for g in G:
        n, lam, s, o = c.fit([m for m in c.names if game_of(m) != g], c.of[g],
                             f"both other games -> {_short(g)}")
        lam_all[g] = lam
        pts.setdefault(0, [{}])[0][g] = (n, s, o)
        for k, subs in subsets(c.pool, g, sizes, draws, seed).items():
            rows = pts.setdefault(k, [{} for _ in range(draws)])
            for d, sub in enumerate(subs):
                n, _, s, o = c.fit(sub, c.of[g], f"{k} of {_short(g)}'s pool, draw {d + 1}")
                rows[d][g] = (n, s, o)
    order = [*sorted(k for k in pts if k and all(len(r) == len(G) for r in pts[k])), 0]

    def curve(pp: Mapping[str, np.ndarray] | None = None,
              dr: Mapping[int, np.ndarray] | None = None,
              own: np.random.Generator | None = None) -> tuple[list, list, list]:
        """The pooled curve; resampled: the held-out power plays ``pp`` per game, the draws
        ``dr`` per size, each fit's training power plays by ``own``."""
        def tr(v: np.ndarray) -> np.ndarray:
            return v[own.integers(0, len(v), len(v))] if own is not None else v

        xs, ys, ins = [], [], []
        for k in order:
            rows = [pts[k][d] for d in (dr[k] if dr else range(len(pts[k])))]
            xs.append(float(np.mean([[r[g][0] for g in G] for r in rows])))
            ys.append(float(np.mean([_mean(np.concatenate(
                [r[g][1][pp[g]] if pp else r[g][1] for g in G])) for r in rows])))
            ins.append(float(np.mean([_mean(np.concatenate([tr(r[g][2]) for g in G]))
                                      for r in rows])))
        return xs, ys, ins

    xs, ys, ins = curve()
    t0 = time.perf_counter()
    rng = np.random.default_rng(rng_seed)
    free, joint = [], []
    for _ in range(boot):
        bx, by, bi = curve({g: rng.integers(0, len(c.of[g]), len(c.of[g])) for g in G},
                           {k: rng.integers(0, len(pts[k]), len(pts[k])) for k in order}, rng)
        try:  # a refit that does not converge is left out (counted in the report)
            free.append(fit_curve(bx, by))
            joint.append(fit_joint(bx, by, bx, bi))
        except (RuntimeError, ValueError):
            pass
    c.log(f"bootstrap: {boot} resamples, {len(free)} refitted ({time.perf_counter() - t0:.1f} s)")
    per_game = {}
    for g in G:
        gx = [float(np.mean([r[g][0] for r in pts[k]])) for k in order]
        gy = [float(np.mean([_mean(r[g][1]) for r in pts[k]])) for k in order]
        per_game[g] = {"x": gx, "y": gy, "fit": fit_curve(gx, gy)}
    n_all, lam_in, s_all, _ = c.fit(c.names, c.names, "in-sample: every power play")
    _, _, s_all1, _ = c.fit(c.names, c.names, "in-sample: every power play, ridge 1", lam=1.0)
    self_fit = {g: c.fit(c.of[g], c.of[g], f"in-sample: {_short(g)} on itself")[2] for g in G}
    return {"games": G, "single": single, "lam": lam_all, "sizes": order,
            "x": xs, "y": ys, "in": ins, "fit": fit_curve(xs, ys),
            "joint": fit_joint(xs, ys, xs, ins), "boot_free": np.array(free),
            "boot_joint": np.array(joint), "per_game": per_game,
            "in_all": _mean(s_all), "frames_all": n_all, "lam_in": lam_in, "in_all1": _mean(s_all1),
            "in_self": _mean(np.concatenate(list(self_fit.values()))),
            "in_self_game": {g: _mean(v) for g, v in self_fit.items()},
            "draws": {k: len(pts[k]) for k in order},
            "both": {g: _mean(pts[0][0][g][1]) for g in G}}


def _interval(v: np.ndarray) -> str:
    lo, med, hi = np.percentile(v, [5, 50, 95])
    return f"median {med:.2f}, 90 % interval {lo:.2f}-{hi:.2f}"


def _reach(name: str, fit: Sequence[float], boots: np.ndarray, now: float) -> list[str]:
    out = []
    for goal in GOALS:
        need = np.array([frames_for(goal, *p[:3]) for p in boots])
        fin = np.isfinite(need)
        med = f"; median there {np.median(need[fin]):.3g}" if fin.any() else ""
        out.append(f"  {name}, {goal:.1f} m: reached at {frames_for(goal, *fit[:3]):.3g} "
                   f"frames (all data: {now:.0f}); reached at all in {100 * fin.mean():.0f} % "
                   f"of the refits{med}")
    return out


def report(r: dict) -> str:
    G = r["games"]
    lines = ["| trained on | " + " | ".join(_short(g) for g in G) + " | total |",
             "|---|" + "---|" * (len(G) + 1)]
    for h in G:
        cells = [f"{_mean(r['single'][(h, g)][1]):.2f}" if h != g else "-" for g in G]
        lines.append(f"| {_short(h)} alone | " + " | ".join(cells) + " | |")
    one = {g: np.stack([r["single"][(h, g)][1] for h in G if h != g]) for g in G}
    both = _mean(np.concatenate([v.reshape(-1, 2) for v in one.values()]))
    lines.append("| one other game (mean of the two) | " + " | ".join(
        f"{_mean(one[g]):.2f}" for g in G) + f" | {both:.2f} |")
    lines.append("| both other games (the CV's folds; ridge " + " / ".join(
        f"{r['lam'][g]:g}" for g in G) + ") | " + " | ".join(
        f"{r['both'][g]:.2f}" for g in G) + f" | {r['y'][-1]:.2f} |")
    lines += ["", "| power plays | draws | training frames (mean) | held out [m] | "
              "in-sample [m] |", "|---|---|---|---|---|"]
    for k, x, y, i in zip(r["sizes"], r["x"], r["y"], r["in"], strict=True):
        lines.append(f"| {k or 'all'} | {r['draws'][k]} | {x:.0f} | {y:.2f} | {i:.2f} |")
    a, b, c = r["fit"]
    ja, jb, jc, jd, je = r["joint"]
    lines += ["", f"held out alone: err(n) = {a:.2f} + {b:.2f} (n/1000)^-{c:.2f} "
              "(n: in-zone training frames)",
              f"  asymptote {a:.2f} m{' (its bound 0: no floor seen)' if a < 1e-3 else ''}; "
              f"bootstrap ({len(r['boot_free'])} refits; held-out power "
              "plays, draws and training power plays resampled): "
              f"{_interval(r['boot_free'][:, 0])} m",
              f"with the in-sample curve, one asymptote: held out {ja:.2f} + {jb:.2f} "
              f"(n/1000)^-{jc:.2f}, in-sample {ja:.2f} - {jd:.2f} (n/1000)^-{je:.2f}",
              f"  asymptote {ja:.2f} m; bootstrap ({len(r['boot_joint'])} refits): "
              f"{_interval(r['boot_joint'][:, 0])} m"]
    lines += _reach("held out alone", r["fit"], r["boot_free"], r["x"][-1])
    lines += _reach("with the in-sample curve", r["joint"], r["boot_joint"], r["x"][-1])
    lines.append("held out alone, per held-out game: " + "; ".join(
        f"{_short(g)} a = {p['fit'][0]:.2f} (b {p['fit'][1]:.2f}, c {p['fit'][2]:.2f})"
        for g, p in r["per_game"].items()))
    lines.append(f"in-sample (lower reference): fitted on every power play {r['in_all']:.2f} m "
                 f"(ridge {r['lam_in']:g}; ridge 1: {r['in_all1']:.2f} m); each game fitted on "
                 f"itself {r['in_self']:.2f} m (" + ", ".join(
                     f"{_short(g)} {v:.2f}" for g, v in r["in_self_game"].items()) + ")")
    return "\n".join(lines)


def chart(r: dict, path: Path) -> list[Path]:
    from rink_sim.analysis.charts import Panel, Series, save_chart

    x = np.array(r["x"])
    grid = np.geomspace(700.0, 1e6, 80)
    ends = np.array([grid[0], grid[-1]])
    one = sorted(r["single"].items(), key=lambda kv: kv[1][0])
    series = [
        Series("held out, pooled (power-play subsets; all = the CV's folds)", x, r["y"],
               markers=True),
        Series("in-sample on the training power plays", x, r["in"], markers=True),
        Series("held out, one whole other game (each pair)", [v[0] for _, v in one],
               [_mean(v[1]) for _, v in one], markers=True, linestyle="none"),
        Series(f"fit, held out alone (a = {r['fit'][0]:.2f} m)", grid,
               saturating(grid, *r["fit"]), linestyle="dashed"),
        Series(f"fit with the in-sample curve (a = {r['joint'][0]:.2f} m)", grid,
               saturating(grid, *r["joint"][:3]), linestyle="dashdot"),
        Series("", grid, r["joint"][0] - r["joint"][3] * (grid / 1000.0) ** -r["joint"][4],
               linestyle="dashdot", color="#7b52ab"),
        Series("in-sample, fitted on every power play", [r["frames_all"]], [r["in_all"]],
               markers=True, linestyle="none"),
        *(Series("goals 2.0 and 2.5 m" if v == GOALS[0] else "", ends, [v, v],
                 linestyle="dotted", color="#5f5f5f") for v in GOALS)]
    panel = Panel("formation model, slots placed: error against training data",
                  "in-zone training frames (30 per s)", "matched distance [m]", series,
                  log_x=True)
    return save_chart([panel], path, formats=("png",))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", type=Path, help="folder of imported power plays (import-bdc)")
    ap.add_argument("--seeds", type=int, default=5, metavar="N",
                    help="random subsets drawn per size and held-out game (default 5)")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), metavar="K",
                    help="subset sizes in power plays (default 1 2 3 5 7; all is always run)")
    ap.add_argument("--seed", type=int, default=0, help="the subsets' seed (default 0)")
    ap.add_argument("--boot", type=int, default=1000, help="bootstrap refits (default 1000)")
    ap.add_argument("--placed", action="store_true",
                    help="also run calibrate --cv placed's own scorer on the full folds")
    ap.add_argument("--out", type=Path, default=None, metavar="PNG", help="write the chart")
    a = ap.parse_args(argv)
    files = sorted(a.scenes.glob("*.json")) if a.scenes.is_dir() else []
    if not files:
        print(f"learning_curve: no scene JSON files in {str(a.scenes)!r} "
              "(a folder of power plays imported by import-bdc)", file=sys.stderr)
        return 2
    if a.seeds < 1:
        print("learning_curve: --seeds must be >= 1", file=sys.stderr)
        return 2
    scenes = [load_scene(p) for p in files]
    if any(s.defenders_real is None for s in scenes):
        print("learning_curve: every scene needs its real killers (import-bdc)", file=sys.stderr)
        return 2
    if len({game_of(s.name) for s in scenes}) < 2:
        print("learning_curve: the scenes hold one game; need >= 2", file=sys.stderr)
        return 2
    t0 = time.perf_counter()

    def log(s: str) -> None:
        print(f"{time.perf_counter() - t0:6.0f} s  {s}", file=sys.stderr, flush=True)

    r = run(Curves(scenes, log), a.sizes, a.seeds, a.seed, a.boot)
    print(report(r))
    if a.placed:
        res = placed_cv(scenes, log=log)
        print("calibrate --cv placed's scorer on the same folds: " + ", ".join(
            f"{_short(g)} {res.mean(PLACED, [g]):.2f}" for g in res.games)
            + f", total {res.mean(PLACED):.2f} m")
    if a.out is not None:
        for p in chart(r, a.out):
            print(f"wrote {p}")
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
