"""How close can any speed-limited defence come to the real killers? A non-causal bound, measured.

``calibrate --cv game`` scores defences by the matched distance to the real killers seen, pooled
over the in-zone windows of the shared power plays (:mod:`rink_sim.calibrate.windows`). Its
"oracle" row is a *causal chaser*: told where the real killers are now, it skates towards them.
This tool asks the stronger question: what is the least matched distance of defenders that

* start where the real killers were at the window's first frame (as every rollout does),
* never skate faster than ``vmax`` (any acceleration, no collisions, no boards: a looser limit
  than the simulator's, so the number is optimistic for a simulated defence),
* and know **every** frame of the real killers in advance, the frames out of view included?

It minimises the CV's own score over such trajectories, per window, by alternation:

1. each frame's optimal assignment between the current trajectories and the killers seen (the
   score's Hungarian matching);
2. for that assignment, each defender's trajectory minimising the sum of its matched distances
   (weighted 1 / pairs in the frame, as the score weighs them) under the speed limit: iteratively
   reweighted least squares for the distances, each least-squares problem solved by ADMM
   (a tridiagonal solve per iteration for the positions, the steps projected on the disc of
   radius ``vmax / fps``), then made exactly feasible by clipping any step still too long.

Each step lowers the score for the other fixed, so the result is a local optimum from the chaser
as a start: an *upper* bound on the true optimum, i.e. a defence that provably exists (it is
checked feasible and scored with the CV's scorer). It is not a lower bound; it says what
foresight and a speed limit alone leave.

Run: ``python tools/floor.py renders/bdc [--vmax 3 7 10]`` (scenes imported by ``import-bdc``);
prints per game and in total, the same pooling as the CV table, for each speed limit two rows:
``chaser`` (the causal start alone: it knows where the killers seen are now, and steps straight
at them, infinite gain) and ``foresight`` (the optimised trajectories).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.linalg import solveh_banded

from rink_sim.analysis.assignment import assign
from rink_sim.calibrate.cv import game_of
from rink_sim.calibrate.fit import windows_of
from rink_sim.calibrate.windows import matched_distance
from rink_sim.sim.scene import Scene, load_scene

EPS = 0.05
"""IRLS floor [m]: weights 1 / max(distance, EPS) turn squares into distances."""


def _assign(x: np.ndarray, real: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, each defender's matched killer position (NaN: none) and the pair's score
    weight (1 / pairs in the frame; 0: none): the score's own optimal assignment
    (:func:`rink_sim.analysis.assignment.assign`, every frame at once)."""
    k_n, n = x.shape[:2]
    sim_of = assign(x, real).sim_of  # (K, R): the defender paired with each killer, or -1
    tgt = np.full((k_n, n, 2), np.nan)
    w = np.zeros((k_n, n))
    kk, jj = np.nonzero(sim_of >= 0)
    ii = sim_of[kk, jj]
    tgt[kk, ii] = real[kk, jj]
    pairs = np.count_nonzero(sim_of >= 0, axis=1)
    w[kk, ii] = 1.0 / pairs[kk]
    return tgt, w


def _feasible(x: np.ndarray, x0: np.ndarray, step: float) -> np.ndarray:
    """``x`` with its first frame at ``x0`` and every step clipped to ``step`` (forward)."""
    out = x.copy()
    out[0] = x0
    for k in range(1, len(out)):
        d = out[k] - out[k - 1]
        n = np.hypot(d[..., 0], d[..., 1])
        s = np.where(n > step, step / np.maximum(n, 1e-300), 1.0)
        out[k] = out[k - 1] + d * s[..., None]
    return out


def _smooth(target: np.ndarray, w: np.ndarray, x0: np.ndarray, step: float, x: np.ndarray,
            rho: float = 2.0, iters: int = 150) -> np.ndarray:
    """min sum_k w_k |x_k - target_k|^2 s.t. |x_{k+1} - x_k| <= step, x_0 = x0 (one defender,
    (K, 2)), by ADMM on the steps, warm-started at ``x``."""
    k_n = len(target)
    w = w.copy()
    t = np.where(np.isfinite(target), target, 0.0)
    w[0], t[0] = 1e6, x0
    # (2W + rho D'D) in upper banded form
    ab = np.zeros((2, k_n))
    diag = np.full(k_n, 2.0 * rho)
    diag[0] = diag[-1] = rho
    ab[1] = 2.0 * w + diag
    ab[0, 1:] = -rho
    z = np.diff(x, axis=0)
    u = np.zeros_like(z)
    rhs0 = 2.0 * w[:, None] * t
    for _ in range(iters):
        v = z - u
        dtv = np.zeros((k_n, 2))
        dtv[1:] += v
        dtv[:-1] -= v
        x = solveh_banded(ab, rhs0 + rho * dtv, check_finite=False)
        dx = np.diff(x, axis=0)
        q = dx + u
        n = np.hypot(q[:, 0], q[:, 1])
        z = q * np.minimum(1.0, step / np.maximum(n, 1e-300))[:, None]
        u = q - z
    return x


def _score(x: np.ndarray, real: np.ndarray) -> np.ndarray:
    return np.array([matched_distance(x[k], real[k]) for k in range(len(x))])


def chaser(real: np.ndarray, x0: np.ndarray, step: float) -> np.ndarray:
    """The causal start: each frame every defender steps (<= ``step``) towards its matched
    killer, the others hold."""
    x = np.empty((len(real), *x0.shape))
    x[0] = x0
    for k in range(1, len(real)):
        tgt, _ = _assign(x[k - 1:k], real[k:k + 1])
        t = np.where(np.isfinite(tgt[0]), tgt[0], x[k - 1])
        x[k] = _feasible(np.stack([x[k - 1], t]), x[k - 1], step)[1]
    return x


def chaser_score(window: Scene, vmax: float) -> np.ndarray:
    """Per-frame matched distance of :func:`chaser` (causal: it knows the killers seen now)."""
    real = window.defenders_real
    assert real is not None
    return _score(chaser(real, np.asarray(window.initial_defenders(), float),
                         vmax / window.fps), real)


def foresight(window: Scene, vmax: float, rounds: int = 6, irls: int = 3) -> np.ndarray:
    """Per-frame matched distance of the best speed-limited trajectories found (module doc)."""
    real = window.defenders_real
    assert real is not None
    x0 = np.asarray(window.initial_defenders(), float)
    step = vmax / window.fps
    x = chaser(real, x0, step)
    best, best_md = x, _score(x, real)
    for _ in range(rounds):
        tgt, pw = _assign(x, real)
        y = x.copy()
        for i in range(x.shape[1]):
            xi = x[:, i]
            for _ in range(irls):
                d = np.hypot(*(np.nan_to_num(tgt[:, i] - xi)).T)
                xi = _smooth(tgt[:, i], pw[:, i] / np.maximum(d, EPS), x0[i], step, xi)
            y[:, i] = xi
        x = _feasible(y, x0, step)
        md = _score(x, real)
        if np.nanmean(md) < np.nanmean(best_md):
            best, best_md = x, md
    assert np.all(np.hypot(*np.diff(best, axis=0).transpose(2, 0, 1)) <= step * (1 + 1e-9))
    return best_md


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", type=Path, help="folder of imported power plays (import-bdc)")
    ap.add_argument("--vmax", type=float, nargs="+", default=[3.0, 7.0, 10.0],
                    help="speed limits [m/s] (default 3 7 10)")
    ap.add_argument("--rounds", type=int, default=6, help="alternation rounds (default 6)")
    a = ap.parse_args(argv)
    scenes = [load_scene(p) for p in sorted(a.scenes.glob("*.json"))]
    if not scenes:
        print(f"floor: no scene JSON in {a.scenes}", file=sys.stderr)
        return 2
    games = sorted({game_of(s) for s in scenes})
    wins = {g: windows_of([s for s in scenes if game_of(s) == g]) for g in games}
    print("| speed limit | " + " | ".join(games) + " | total |")
    print("|---|" + "---|" * (len(games) + 1))
    for v in a.vmax:
        for label in ("chaser", "foresight"):
            t0 = time.perf_counter()
            sums = {g: [0.0, 0] for g in games}
            for g in games:
                for w in wins[g]:
                    md = foresight(w, v, a.rounds) if label == "foresight" else chaser_score(w, v)
                    ok = np.isfinite(md)
                    sums[g][0] += float(md[ok].sum())
                    sums[g][1] += int(ok.sum())
            tot = sum(s[0] for s in sums.values()) / sum(s[1] for s in sums.values())
            cells = " | ".join(f"{sums[g][0] / sums[g][1]:.2f}" for g in games)
            print(f"| {label} {v:g} m/s | {cells} | {tot:.2f} |"
                  f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
