"""Benchmark: one full ``Controller.command()`` against the plain per-paper reference.

Five defenders, five attackers in the defensive zone, 0.1 m grid, paper rink; one configuration
with a pass-cut active and one with the puck holder low in the zone (Alg. 3's branch). Both
implementations run in the same process, interleaved in rounds, and each step is timed with
``time.perf_counter``; the medians are reported with their ratio and the largest centroid
difference [m]. Targets (issue 2): >= 25x faster, centroids within 1 cm, <= 0.4 ms per step.

Run: ``.venv/bin/python benchmarks/bench_controller.py [--rounds 3] [--steps 2000] [--parts]
[--numba] [--safety [--baseline DIR]]`` (``--parts`` adds a per-part breakdown of the fast step;
``--numba`` imports numba first, so the step's cell sums run compiled, and the parts then time
numpy's cells beside them;
``--safety`` also times the step behind the safety QP, :class:`rink_sim.defences.safe.
SafeDefence`, against the plain step in the same rounds, on the configurations above, where the
defence's command is already safe, and on a pile-up where the QP must run, warm (the previous
frame's active set, as in a run) and cold; goal of issue 15: <= 0.5 ms per step;
``--baseline DIR`` adds, in the same interleaved rounds, the step behind the safety filter of
another checkout DIR, e.g. main's code before a change (``git archive main | tar -x -C DIR``),
and the largest difference of the two filters' commands).
The machine is shared: the load average is printed next to the figures.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from reference_controller import ReferenceController  # noqa: E402

from controllers import passcut  # noqa: E402
from controllers.command import Controller, State  # noqa: E402
from controllers.coverage import cell_mass_centroid_unchecked, column_runs  # noqa: E402

CONFIGS = {
    "pass-cut active": State(
        defenders=np.array([[7.31, 12.13], [9.22, 18.41], [14.07, 15.29], [20.23, 8.11],
                            [22.34, 22.18]]),
        attackers=np.array([[8.21, 10.33], [12.12, 19.64], [18.43, 14.21], [6.52, 22.11],
                            [25.31, 5.22]]),
        attacker_vel=np.array([[0.5, 0.2], [-1.0, 0.3], [0.2, -0.4], [0.0, 0.0], [1.0, 1.0]]),
        puck_holder=2,
    ),
    "puck holder low (Alg. 3)": State(
        defenders=np.array([[6.13, 9.42], [8.71, 16.83], [12.94, 12.17], [16.42, 20.53],
                            [21.04, 9.91]]),
        attackers=np.array([[7.62, 6.24], [11.83, 17.12], [17.31, 12.43], [9.44, 24.02],
                            [24.13, 16.31]]),
        attacker_vel=np.array([[-0.8, 0.6], [0.4, -0.2], [-0.5, 0.1], [0.3, -0.9], [-1.2, 0.0]]),
        puck_holder=0,
    ),
}


PILEUP = State(  # five defenders and five attackers in a corner, touching: the QP runs
    defenders=np.array([[2.1, 5.2], [2.9, 4.4], [3.3, 6.1], [1.2, 6.8], [4.4, 3.1]]),
    attackers=np.array([[2.6, 6.6], [3.8, 5.0], [1.6, 4.2], [5.2, 4.4], [3.0, 3.0]]),
    attacker_vel=np.array([[-1.5, -0.5], [-2.0, 0.5], [0.5, 1.0], [-3.0, 0.0], [0.0, 2.0]]),
    puck_holder=1,
)


def _median_ms(fn, state: State, steps: int) -> float:
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        fn(state)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _parts_us(ctrl: Controller, state: State, steps: int) -> dict[str, float]:
    """Median microseconds of each part of one step, each timed alone (so it runs hot in cache;
    the parts add up to less than a full step)."""
    x, att, vel, pu = state.defenders, state.attackers, state.attacker_vel, state.puck_holder
    lay, phi = ctrl.grid.layout, ctrl.grid.empty()
    ctrl.grid.phi_unchecked(att, vel, pu, phi)
    parts = {
        "density": lambda _: ctrl.grid.phi_unchecked(att, vel, pu, phi),
        "cells": lambda _: cell_mass_centroid_unchecked(lay, phi, x),
        "(of which column runs)": lambda _: column_runs(lay, x),
    }
    if coverage_jit_active():  # --numba: the step's cells ran compiled; numpy's beside them
        parts["cells (compiled)"] = parts.pop("cells")
        parts.pop("(of which column runs)")
        parts["cells (numpy)"] = lambda _: _numpy_cells(lay, phi, x)
        parts["(of which numpy's column runs)"] = lambda _: column_runs(lay, x)
    if pu is not None:
        din, ain = ctrl.geometry.in_house(x), ctrl.geometry.in_house(att)
        parts["pairing"] = lambda _: passcut.pair_passcut_unchecked(x, att, pu, din, ain,
                                                                    ctrl._goal, ctrl.params.d)
    return {name: 1e3 * _median_ms(fn, state, steps) for name, fn in parts.items()}


def coverage_jit_active() -> bool:
    if "numba" not in sys.modules:
        return False
    from controllers import coverage_jit

    return coverage_jit.active()


def _numpy_cells(lay, phi, x):
    from controllers import coverage_jit

    coverage_jit.USE = False
    try:
        return cell_mass_centroid_unchecked(lay, phi, x)
    finally:
        coverage_jit.USE = True


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000, help="fast steps per round")
    ap.add_argument("--ref-steps", type=int, default=20, help="reference steps per round")
    ap.add_argument("--safety", action="store_true",
                    help="also time the step behind the safety QP against the plain step")
    ap.add_argument("--baseline", metavar="DIR", default=None,
                    help="with --safety: also time the safety filter of the checkout DIR "
                    "(e.g. main's code) in the same rounds")
    ap.add_argument("--numba", action="store_true",
                    help="import numba first, so the paper step's cell sums run compiled (as in "
                    "a run behind the QP or of >= controllers.coverage.IMPORT_MIN_FRAMES frames)")
    ap.add_argument("--parts", action="store_true",
                    help="also time the density, cells and pairing parts of a fast step alone")
    args = ap.parse_args()
    if args.numba:
        import numba  # noqa: F401

    fast = Controller()
    ref = ReferenceController()
    print(f"grid {fast.grid.layout.ny} x {fast.grid.layout.nx} cells of "
          f"{fast.params.grid} m; cell sums {'compiled' if coverage_jit_active() else 'numpy'}; "
          f"{os.cpu_count()} CPUs; load average before: "
          + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    for name, state in CONFIGS.items():
        cmd, res = fast.command(state), ref.command(state)
        dcent = float(np.max(np.abs(cmd.cent - res.cent)))
        du = float(np.max(np.abs(cmd.u - res.u)))
        pairs = [(i, int(t)) for i, t in enumerate(cmd.target) if t >= 0]
        print(f"\n[{name}] pass-cut pairs (defender, attacker): {pairs}")
        fast_ms, ref_ms = [], []
        for k in range(args.rounds):
            fast.command(state)  # warm
            fast_ms.append(_median_ms(fast.command, state, args.steps))
            ref_ms.append(_median_ms(ref.command, state, args.ref_steps))
            print(f"  round {k + 1}: fast {fast_ms[-1]:.3f} ms/step, reference "
                  f"{ref_ms[-1]:.2f} ms/step, ratio {ref_ms[-1] / fast_ms[-1]:.1f}x")
        f, r = statistics.median(fast_ms), statistics.median(ref_ms)
        print(f"  median: fast {f:.3f} ms/step, reference {r:.2f} ms/step, ratio {r / f:.1f}x; "
              f"largest centroid difference {dcent:.2e} m; largest command difference "
              f"{du:.2e} m/s")
        if args.parts:
            print("  parts alone (us): " + ", ".join(
                f"{k} {v:.0f}" for k, v in _parts_us(fast, state, args.steps // 2).items()))
    if args.safety:
        _bench_safety(args)
    print("\nload average after: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    return 0


def _safe_defences(args: argparse.Namespace) -> dict[str, object]:
    """The step behind the safety QP of this checkout and, with ``--baseline DIR``, the same
    step with the safety filter of the checkout DIR (e.g. main's code: ``git worktree add`` or
    ``git archive main | tar -x -C DIR``), both around this checkout's paper defence."""
    from controllers.params import Params
    from rink_sim.defences.safe import SafeDefence, goal_frame_segments
    from rink_sim.sim.defence import PaperDefence
    from rink_sim.sim.rink import Rink, RinkPreset

    rink = Rink.from_preset(RinkPreset.PAPER)
    out: dict[str, object] = {"plain": PaperDefence(rink, Params())}
    safe = SafeDefence(PaperDefence(rink, Params()), rink, Params())
    if args.baseline:
        from baseline_import import load

        base = SafeDefence(PaperDefence(rink, Params()), rink, Params())
        mod = load(args.baseline, "controllers.safety")
        f = safe.filter
        base.filter = mod.SafetyFilter(f.params, f.safety, rink.outline,
                                       goal_frame_segments(rink))
        out["baseline"] = base
    out["safety"] = safe
    return out


def _bench_safety(args: argparse.Namespace) -> None:
    steps = max(50, args.steps // 4)
    defs = _safe_defences(args)
    safe = defs["safety"]
    names = [k for k in defs if k != "plain"]
    print("\n[safety QP] 5 defenders, 5 attackers, paper rink; goal <= 0.5 ms per step"
          + (f"; baseline: the safety filter of {args.baseline}" if args.baseline else ""))
    configs = {**CONFIGS, "corner pile-up (QP runs)": PILEUP}
    for name, state in configs.items():
        for d in defs.values():
            d.command(state)  # type: ignore[attr-defined]
        res = safe.last_result  # type: ignore[attr-defined]
        assert res is not None
        ms: dict[str, list[float]] = {k: [] for k in defs}
        for _ in range(args.rounds):  # interleaved: every variant in every round
            for k, d in defs.items():
                ms[k].append(_median_ms(d.command, state, steps))  # type: ignore[attr-defined]
        med = {k: statistics.median(v) for k, v in ms.items()}
        p, s = med["plain"], med["safety"]
        moved = float(np.max(np.abs(res.u - defs["plain"].command(state).u)))  # type: ignore
        base = (f"baseline {med['baseline']:.3f} ms/step ({med['baseline'] / s:.2f}x this "
                f"code's), " if "baseline" in med else "")
        if "baseline" in defs:
            du = float(np.max(np.abs(defs["baseline"].last_result.u - res.u)))  # type: ignore
            base += f"|u - baseline's u| {du:.1e} m/s, "
        print(f"  {name}: plain {p:.3f} ms/step, {base}with safety {s:.3f} ms/step "
              f"(+{s - p:.3f} ms, {s / p:.2f}x); QP solved: {res.solved}, rows "
              f"{'-' if res.rows is None else len(res.rows)}, "
              f"defenders in the QP {len(res.movers)}, largest change of u {moved:.3f} m/s; "
              f"{'meets' if s <= 0.5 else 'misses'} the 0.5 ms goal")
    cold: dict[str, list[float]] = {k: [] for k in names}
    for _ in range(args.rounds):  # the pile-up with no active set to start from (first frame)
        for k in names:
            d = defs[k]
            warm = d.filter._warm  # type: ignore[attr-defined]
            cold[k].append(_median_ms(lambda s, d=d, warm=warm: (
                setattr(d.filter, "_warm", (warm[0][:0], warm[1][:0])), d.command(s)),
                PILEUP, steps))
    print("  corner pile-up, cold (no previous frame's active set): " + ", ".join(
        f"{'with safety' if k == 'safety' else k} {statistics.median(v):.3f} ms/step"
        for k, v in cold.items()))
    for k in names:
        st = defs[k].filter.stats  # type: ignore[attr-defined]
        dual = getattr(st, "dual", 0)  # (a baseline checkout may predate the dual method)
        print(f"  {k}: solves {st.solves} of {st.frames} frames, failures {st.failures}, by "
              f"the warm-started active-set solve {st.active_set}, by the dual method from a "
              f"cold start {dual}, by piqp {st.solves - st.active_set - dual}")


if __name__ == "__main__":
    raise SystemExit(main())
