"""``calibrate``: fit the calibrated defence on imported power plays (``--cv game``: CV)."""

from __future__ import annotations

import argparse
import functools
import math
import sys
import time
from pathlib import Path
from typing import Any

from rink_sim.cli.guards import Named, check_outputs
from rink_sim.errors import ConfigError


def add_calibrate_parser(sub: Any) -> None:
    sp = sub.add_parser(
        "calibrate",
        help="fit the calibrated defence to real penalty kills (imported scenes)",
        description="Fit the calibrated defence's formation model to the real penalty killers "
        "of imported power plays (python -m rink_sim import-bdc DIR -o SCENES), tune its gains "
        "by closed-loop rollouts and write MODEL.json (run --defence calibrated --model "
        "MODEL.json). --cv game prints the leave-one-game-out table of every defence (held-out "
        "games only) and, per power play, where the real killers deviated most from the "
        "calibrated defence; it writes MODEL.cv.png and MODEL.cv.deviation.csv (per power play "
        "and killer). --cv placed is the quick check of the formation model alone: per fold, "
        "its slots placed directly on the held-out game (no dynamics, no rollouts; about a "
        "minute), then the final fit.",
    )
    sp.add_argument("--scenes", nargs="+", type=Path, required=True, metavar="DIR|FILE",
                    help="imported scene JSON files, or folders of them")
    sp.add_argument("--cv", choices=["game", "placed"], default=None,
                    help="leave-one-game-out cross-validation before the final fit: game = "
                    "every defence in closed loop; placed = the model's slots alone, placed")
    sp.add_argument("--budget", type=int, default=4, metavar="N",
                    help="candidate gain settings scored by rollouts (default 4; 1 = no tuning)")
    sp.add_argument("--scheduler", default=None, metavar="ADDR",
                    help="a Dask scheduler for the rollout candidates (default: in-process)")
    sp.add_argument("--soft-mirror", type=float, default=0.0, metavar="M",
                    help="blend the mirrored and unmirrored predictions with a logistic weight "
                    "of the attackers' centroid's offset from the middle, scale M metres "
                    "(default 0: the hard flip, as the shipped model)")
    sp.add_argument("-o", "--out", type=Path, required=True, metavar="MODEL.json")
    sp.set_defaults(func=cmd_calibrate)


def _scene_files(items: list[Path]) -> list[Path]:
    out: list[Path] = []
    for p in items:
        if p.is_dir():
            found = sorted(p.glob("*.json"))
            if not found:
                raise ConfigError(f"--scenes {str(p)!r}: no scene JSON files in the folder")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise ConfigError(f"--scenes {str(p)!r}: no such file or folder")
    return out


def cmd_calibrate(args: argparse.Namespace) -> int:
    from rink_sim import atomic
    from rink_sim.calibrate.cv import cross_validate, cv_chart, fit_fold, game_of, placed_cv
    from rink_sim.dist.engine import Engine
    from rink_sim.sim.scene import load_scene

    if args.budget < 1:
        raise ConfigError(f"--budget {args.budget}: allowed an integer >= 1")
    if not (math.isfinite(args.soft_mirror) and args.soft_mirror >= 0):
        raise ConfigError(f"--soft-mirror {args.soft_mirror}: allowed a finite value >= 0")
    inputs = {"soft": float(args.soft_mirror)}
    fit = functools.partial(fit_fold, inputs=inputs)
    # every output is checked before minutes of fitting, not when it is written: writable, and
    # neither an input scene nor another output
    files = _scene_files(args.scenes)
    outputs: list[Named] = [("--out", args.out)]
    if args.cv == "game":
        outputs += [("--out chart", args.out.with_suffix(".cv.png")),
                    ("--out deviation table", args.out.with_suffix(".cv.deviation.csv"))]
    check_outputs([("the input scene", f) for f in files], outputs)
    scenes = [load_scene(p) for p in files]
    bad = [s.name for s in scenes if s.defenders_real is None]
    if bad:
        raise ConfigError(f"--scenes: {bad[0]!r} has no real defenders; allowed: imported "
                          "power plays (import-bdc)")
    games = sorted({game_of(s) for s in scenes})
    if args.cv and len(games) < 2:
        raise ConfigError(f"--cv {args.cv}: the scenes hold {len(games)} game(s) ({games[0]!r}); "
                          "need >= 2 (imported power plays are named <game>-p<period>-pp<n>)")
    engine = Engine(scheduler=args.scheduler) if args.scheduler else Engine(workers=1)
    t0 = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", file=sys.stderr, flush=True)

    if args.cv == "placed":
        res = placed_cv(scenes, inputs, log=log)
        print("held-out mean matched distance [m] of the model's slots placed directly "
              "(leave-one-game-out, in-zone windows, no dynamics)")
        print(res.table())
    elif args.cv:
        res = cross_validate(scenes, args.budget, engine, fit=fit, log=log)
        print("held-out mean matched distance [m] (leave-one-game-out, in-zone windows)")
        print(res.table())
        print("\nby time since the window start [m]")
        print(res.time_table())
        print("\nwhere the real killers deviated most from the calibrated defence, per power "
              "play (held out)")
        print(res.coach.pp_table())
        png = cv_chart(res, args.out.with_suffix(".cv.png"))
        dev = res.coach.write_csv(args.out.with_suffix(".cv.deviation.csv"))
        print(f"chart {png[0]}; per power play and killer {dev}")
        for g in res.games:
            print(f"fold {g}: calibrated policy {res.models[g]['policy']}; "
                  f"fitted {res.fitted.get(g)}")
    model = fit(scenes, args.budget, engine)
    with atomic.atomic_open(args.out, what="--out") as fh:
        fh.write(model.dumps())
    print(f"model {args.out} ({len(scenes)} scenes, policy {model.policy}; "
          f"{time.perf_counter() - t0:.0f} s)")
    return 0
