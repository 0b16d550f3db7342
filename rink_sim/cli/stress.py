"""``stress``: adversarial generated scenes through the real world and controller."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from rink_sim.cli.common import MAX_JOBS, int_arg

MAX_SEEDS = 10_000
"""Most seeds one stress command runs (each is a generated scene run twice)."""


def _duration_arg(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--duration must be a number, got {s!r}") from None
    if not 0.1 <= v <= 60.0:
        raise argparse.ArgumentTypeError(f"--duration must be in [0.1, 60] seconds, got {s!r}")
    return v


def add_stress_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the ``stress`` subcommand on ``sub`` (the CLI's subparsers object)."""
    from rink_sim.stress.defaults import DEFAULT_DURATION, DEFAULT_SEEDS, MAX_PER_TEAM

    sp = sub.add_parser(
        "stress", help="adversarial generated scenes; check the physics invariants at every step",
        description=(
            "Generate adversarial scenes (attackers skating through defenders, pile-ups in the "
            "corners and at the net, players pinned to the boards, 10 m/s attackers with sudden "
            "reversals, crowds up to 10 v 10, players leaving view, no puck holder, a holder on "
            "the goal point) and run each through the real world and controller, checking after "
            "every physics step: bodies on the ice, no sustained deep overlap, no NaN/inf, "
            "defender speed and every command within the defence's limit (the paper's 3 m/s), QP "
            "failures handled. Every seed runs "
            "twice and must give a bit-identical result. Prints a summary table per scenario "
            "kind; exit status 0 when every check held, 1 on any violation (each listed with "
            "the seed that reproduces it: --seed-start S --seeds 1), 2 on bad options."
        ),
    )
    sp.add_argument("--seeds", type=int_arg("--seeds", 1, MAX_SEEDS), default=DEFAULT_SEEDS,
                    metavar="N",
                    help=f"how many seeds (one generated scene each; default {DEFAULT_SEEDS})")
    sp.add_argument("--players", type=int_arg("--players", 1, 10**6), default=MAX_PER_TEAM,
                    metavar="M",
                    help=f"largest team size, 1..{MAX_PER_TEAM} (default {MAX_PER_TEAM})")
    sp.add_argument("--seed-start", type=int_arg("--seed-start", 0, 2**31 - 1), default=0,
                    metavar="S",
                    help="first seed (default 0)")
    sp.add_argument("--duration", type=_duration_arg, default=DEFAULT_DURATION, metavar="S",
                    help=f"length of each generated scene [s] (default {DEFAULT_DURATION:g})")
    sp.add_argument("--jobs", type=int_arg("--jobs", 1, MAX_JOBS), default=None, metavar="J",
                    help="local worker processes (default: the number of cores; 1 runs every "
                         "seed in this process, without Dask)")
    sp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786")
    sp.add_argument("--safety", action="store_true",
                    help="also run every seed with the safety QP (one collision-aware QP over "
                         "all defenders) and print contacts without and with it side by side")
    from rink_sim.defences import defence_names

    sp.add_argument("--defence", choices=defence_names(), default="paper",
                    help="the defence under test (default paper); its own physics and safety-QP "
                         "settings apply, e.g. calibrated: vmax 7 m/s, a_max 4.4 m/s², the QP's "
                         "attacker rows at alpha 2, every row 0.25 s ahead and braking-aware "
                         "team-mate rows (brake_accel 4.4)")
    sp.add_argument("--skater", choices=["auto", "disc", "skater"], default="auto",
                    help="the defenders' physics: disc (the paper's), skater (heading, strides, "
                    "edges, stop; docs/skating.md) or auto (default: the disc for the paper's "
                    "defence)")
    sp.set_defaults(func=cmd_stress)
    return sp


def cmd_stress(args: argparse.Namespace) -> int:
    """Run the stress test; print the summary; 0 when every invariant held, else 1."""
    from rink_sim.stress.runner import StressConfig, print_report, run_stress

    jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
    config = StressConfig(seeds=args.seeds, players=args.players, seed_start=args.seed_start,
                          duration=args.duration, jobs=min(jobs, 2 * args.seeds),
                          scheduler=args.scheduler,
                          safety=args.safety, skater=args.skater, defence=args.defence)
    tty = sys.stderr.isatty()

    def progress(done: int, total: int) -> None:
        if tty:
            sys.stderr.write(f"\rstress: {done}/{total} runs")
            if done == total:
                sys.stderr.write("\n")
            sys.stderr.flush()

    report = run_stress(config, progress)
    print_report(report, sys.stdout)
    return 0 if report.ok else 1
