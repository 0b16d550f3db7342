"""The calibrated defence behind the safety QP at several gain settings, over real play.

    python tools/safety_gains.py renders/bdc none '{"alpha": 2.0}' '{"alpha": 1.0}' \
        '{"alpha": 1.0, "alpha_attackers": 2.0}'

For each setting (``none``: no QP; else :class:`~controllers.safety.SafetyParams` fields as JSON)
every in-zone window of the imported power plays in SCENES (``import-bdc``) is run closed loop
with the shipped model, as ``run --defence calibrated`` runs it, and the tool prints the matched
distance to the real killers per game and pooled (in-sample: the shipped model was fitted on these
games; the point is the difference between settings) and how often simulated defenders overlap
each other or an attacker (frames with a distance below 2 × the radius, and how many such
contacts start). The stress scenes (``stress --defence calibrated --safety``) are the adversarial
side of the same choice.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controllers.params import Params  # noqa: E402
from rink_sim import defences  # noqa: E402
from rink_sim.calibrate.cv import game_of  # noqa: E402
from rink_sim.calibrate.fit import windows_of  # noqa: E402
from rink_sim.calibrate.windows import matched_distance  # noqa: E402
from rink_sim.defences import DefenceSpec, defence_world, make_defence  # noqa: E402
from rink_sim.sim.scene import Scene, load_scene  # noqa: E402
from rink_sim.sim.simulation import Simulation  # noqa: E402

TOUCH = 0.8 - 1e-3
"""Two bodies of radius 0.4 m closer than this [m] overlap."""


def evaluate(windows: list[tuple[str, Scene]], setting: str
             ) -> tuple[dict[str, list[float]], int, int, int]:
    """({game: [sum, count]} of the matched distance, D–D overlap frames, D–D contact starts,
    D–A overlap frames) of one setting."""
    entry = defences.DEFENCES["calibrated"]
    if setting == "none":
        spec = DefenceSpec("calibrated", safety=False)
    else:
        defences.DEFENCES["calibrated"] = replace(entry, safety_defaults=json.loads(setting))
        spec = DefenceSpec("calibrated", safety=True)
    per: dict[str, list[float]] = {}
    dd = starts = da = 0
    try:
        for game, w in windows:
            prm = Params()
            wp = defence_world(spec, None)
            sim = Simulation(w, prm, wp, defence=make_defence(spec, w, prm, wp))
            acc = per.setdefault(game, [0.0, 0])
            before = False
            for fr in sim:
                x = fr.def_pos
                if fr.real_def_pos is not None:
                    md = matched_distance(x, fr.real_def_pos)
                    if np.isfinite(md):
                        acc[0] += md
                        acc[1] += 1
                d = np.hypot(*(x[:, None] - x[None]).transpose(2, 0, 1))
                np.fill_diagonal(d, np.inf)
                now = bool((d < TOUCH).any())
                dd += now
                starts += now and not before
                before = now
                a = fr.att_pos[np.all(np.isfinite(fr.att_pos), axis=1)]
                if len(a):
                    da += bool((np.hypot(*(x[:, None] - a[None]).transpose(2, 0, 1))
                                < TOUCH).any())
    finally:
        defences.DEFENCES["calibrated"] = entry
    return per, dd, starts, da


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenes", type=Path, help="folder of imported power plays (import-bdc)")
    ap.add_argument("settings", nargs="+", help="'none' or SafetyParams fields as JSON")
    args = ap.parse_args(argv)
    paths = sorted(args.scenes.glob("*.json"))
    if not paths:
        ap.error(f"{args.scenes}: no scene files (*.json); import them with import-bdc")
    windows = [(game_of(sc), w) for sc in map(load_scene, paths) for w in windows_of([sc])]
    print(f"{len(windows)} in-zone windows")
    for setting in args.settings:
        per, dd, starts, da = evaluate(windows, setting)
        total = sum(v[0] for v in per.values()) / sum(v[1] for v in per.values())
        games = "  ".join(f"{g}: {s / n:.3f}" for g, (s, n) in sorted(per.items()))
        print(f"{setting}\n  matched [m]  {games}  total: {total:.3f}\n"
              f"  D–D overlap frames {dd} (contacts {starts}), D–A overlap frames {da}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
