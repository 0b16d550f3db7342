"""``python -m rink_sim``: the command line.

Every user error (bad scene, bad option, unwritable output) is a :class:`RinkSimError`: the CLI
prints it as one line on stderr and exits with status 2. Ctrl-C exits with status 130 and leaves no
half-written output behind.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from rink_sim.errors import ConfigError, RinkSimError

if TYPE_CHECKING:
    from controllers.params import Params

DEFAULT_OUT = Path("renders")

EPILOG = """examples:
  python -m rink_sim scenes
  python -m rink_sim run --scene finland                 # renders/finland.mp4 + trace
  python -m rink_sim run --scene czech --p 10 --no-video
  python -m rink_sim run --scene my_scene.json --snapshot 12
"""


def _float_arg(name: str, strict: bool) -> Callable[[str], float]:
    """argparse type: a finite number > 0 (``strict``) or >= 0; the message names the option."""
    bound = "> 0" if strict else ">= 0"

    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        ok = (v > 0 if strict else v >= 0) and v != float("inf")  # NaN fails both comparisons
        if not ok:
            raise argparse.ArgumentTypeError(f"{name} must be a finite number {bound}, got {s!r}")
        return v

    return parse


def _positive_float(name: str) -> Callable[[str], float]:
    return _float_arg(name, strict=True)


def _nonneg_float(name: str) -> Callable[[str], float]:
    return _float_arg(name, strict=False)


class _Parser(argparse.ArgumentParser):
    """Usage errors: one line on stderr (no usage block), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _add_controller_flags(sp: argparse.ArgumentParser) -> None:
    g = sp.add_argument_group("controller (paper defaults)")
    g.add_argument(
        "--p",
        type=_positive_float("--p"),
        default=None,
        help="house-area gain p: small = man-to-man, large = zone (default 2)",
    )
    g.add_argument(
        "--clamp-mode",
        choices=["paper", "qp"],
        default=None,
        help="paper: clamp |u| to 3 m/s after the CBF (paper order, default); "
        "qp: put the speed limit inside the QP",
    )
    g.add_argument(
        "--solver",
        choices=["closed_form", "piqp"],
        default=None,
        help="CBF filter: closed-form one-constraint solution (default, faster) or piqp QP",
    )


def _params_from(args: argparse.Namespace) -> Params:
    from controllers.params import CbfSolver, ClampMode, Params

    kw: dict[str, Any] = {}
    if getattr(args, "p", None) is not None:
        kw["p"] = args.p
    if getattr(args, "clamp_mode", None):
        kw["clamp_mode"] = ClampMode(args.clamp_mode)
    if getattr(args, "solver", None):
        kw["solver"] = CbfSolver(args.solver)
    try:
        return Params(**kw)
    except ValueError as e:
        raise ConfigError(str(e)) from e


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="python -m rink_sim",
        description="Physics-based ice hockey simulator: generates what a well-organised defence "
        "would do against a recorded attack (coverage control + ellipsoidal CBF).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log controller events")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    sp = sub.add_parser("scenes", help="list the built-in scenes")
    sp.set_defaults(func=cmd_scenes)

    sp = sub.add_parser(
        "run",
        help="simulate a scene; write the MP4, the per-frame trace and its sidecar",
        description="Simulate the defence against a scene's recorded attack. Writes "
        "renders/<scene>.mp4, renders/<scene>.trace.csv and renders/<scene>.trace.meta.json "
        "unless told otherwise.",
    )
    sp.add_argument(
        "--scene",
        required=True,
        metavar="NAME|PATH",
        help="a built-in scene name (see `scenes`) or a scene .json file",
    )
    _add_controller_flags(sp)
    sp.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="PATH",
        help="MP4 path (default renders/<scene>.mp4)",
    )
    sp.add_argument(
        "--trace",
        type=Path,
        default=None,
        metavar="PATH",
        help="trace CSV path (default renders/<scene>.trace.csv)",
    )
    sp.add_argument("--no-video", action="store_true", help="skip the MP4 (headless, fastest)")
    sp.add_argument(
        "--snapshot",
        type=_nonneg_float("--snapshot"),
        default=None,
        metavar="T",
        help="also write a PNG of time T seconds (<scene>_tT.png beside the video, or beside "
        "the trace with --no-video)",
    )
    sp.add_argument(
        "--duration",
        type=_positive_float("--duration"),
        default=None,
        metavar="S",
        help="simulate only the first S seconds",
    )
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sp.add_argument(
        "--no-metrics",
        action="store_true",
        help="skip the evaluation metrics written beside the trace",
    )
    sp.set_defaults(func=cmd_run)

    _add_compare_parser(sub)
    _add_import_bdc_parser(sub)
    from rink_sim.metrics import add_evaluate_parser
    from rink_sim.stress import add_stress_parser
    from rink_sim.sweep import add_sweep_parser

    add_evaluate_parser(sub)
    add_sweep_parser(sub)
    add_stress_parser(sub)
    return parser


def _add_compare_parser(sub: argparse._SubParsersAction) -> None:
    sp = sub.add_parser(
        "compare",
        help="one MP4 with several runs of a scene stacked top to bottom (e.g. p values)",
        description="Simulate the scene once per p and write one MP4 with the runs stacked top to "
        "bottom, each labelled — the paper's man-to-man / intermediate / zone figure as a video.",
    )
    sp.add_argument(
        "--scene",
        required=True,
        metavar="NAME|PATH",
        help="a built-in scene name (see `scenes`) or a scene .json file",
    )
    sp.add_argument(
        "--p",
        type=_positive_float("--p"),
        nargs="+",
        default=[0.5, 3.0, 10.0],
        metavar="P",
        help="house gains to compare (default: the paper's 0.5 3 10)",
    )
    sp.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="PATH",
        help="MP4 path (default renders/<scene>.compare.mp4)",
    )
    sp.add_argument(
        "--width",
        type=int,
        default=960,
        metavar="PX",
        help="width of each panel in pixels, a multiple of 16 (default 960)",
    )
    sp.add_argument(
        "--duration",
        type=_positive_float("--duration"),
        default=None,
        metavar="S",
        help="simulate only the first S seconds",
    )
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_compare)


def _add_import_bdc_parser(sub: argparse._SubParsersAction) -> None:
    sp = sub.add_parser(
        "import-bdc",
        help="turn a Big Data Cup 2022 power play into a scene file",
        description="Import one power play of the Stathletes Big Data Cup 2022 tracking data "
        "(feet → metres, NHL rink, attacked goal on the left, puck holder from the play-by-play) "
        "into a rink_sim scene. See docs/bdc-import.md. With no TRACKING_CSV but --list DIR, "
        "lists the power plays found under DIR.",
    )
    sp.add_argument(
        "tracking",
        type=Path,
        nargs="?",
        metavar="TRACKING_CSV",
        help="a power play's tracking CSV, e.g. '2022-02-08 ROC at Finland P1 PP1.csv'",
    )
    sp.add_argument(
        "--events",
        type=Path,
        default=None,
        metavar="PXP_CSV",
        help="the play-by-play CSV (default: found beside the game folder)",
    )
    sp.add_argument(
        "--start",
        type=_nonneg_float("--start"),
        default=None,
        metavar="S",
        help="first second of the power play to keep (from the file's first frame)",
    )
    sp.add_argument(
        "--end",
        type=_positive_float("--end"),
        default=None,
        metavar="S",
        help="last second of the power play to keep",
    )
    sp.add_argument(
        "--pp-team",
        default=None,
        metavar="TEAM",
        help="the power-play team, when no play-by-play is available",
    )
    sp.add_argument(
        "-o", "--output", type=Path, default=None, metavar="SCENE", help="the scene .json to write"
    )
    sp.add_argument(
        "--list",
        type=Path,
        default=None,
        metavar="DIR",
        help="list the power plays under DIR (e.g. ../shared/data/bdc2022) and exit",
    )
    sp.set_defaults(func=cmd_import_bdc)


def cmd_scenes(args: argparse.Namespace) -> int:
    from rink_sim.scene import list_scenes

    rows = list_scenes()
    width = max((len(n) for n, _ in rows), default=4)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0


def _default_out(user: Path | None, default: Path) -> Path:
    if user is not None:
        return user
    default.parent.mkdir(parents=True, exist_ok=True)
    return default


def cmd_run(args: argparse.Namespace) -> int:
    from rink_sim.runner import RunOutputs, run_scene
    from rink_sim.scene import load_scene

    scene = load_scene(args.scene)
    params = _params_from(args)
    stem = scene.file_stem
    trace = _default_out(args.trace, DEFAULT_OUT / f"{stem}.trace.csv")
    video = None if args.no_video else _default_out(args.out, DEFAULT_OUT / f"{stem}.mp4")
    snapshot = None
    if args.snapshot is not None:
        base = video.parent if video is not None else trace.parent
        snapshot = base / f"{stem}_t{args.snapshot:g}.png"
    outputs = RunOutputs(trace=trace, video=video, snapshot=snapshot, snapshot_t=args.snapshot)
    res = run_scene(scene, outputs, params=params, duration=args.duration, progress=not args.quiet)
    print(
        f"simulated {res.sim_seconds:.1f} s of '{scene.name}' (p = {params.p:g}) in "
        f"{res.wall_seconds:.1f} s wall ({res.realtime_factor:.1f}x real time)"
    )
    for label, path in (("video", video), ("trace", trace), ("snapshot", snapshot)):
        if path is not None:
            print(f"  {label:<9}{path}")
    c = res.stats
    if c.get("clamp_overrides"):
        print(
            f"  note: the 3 m/s clamp overrode the CBF in {c['clamp_overrides']} defender-frames "
            f"(paper order; --clamp-mode qp keeps the speed limit inside the QP)"
        )
    if c.get("qp_failures"):
        print(f"  note: {c['qp_failures']} CBF solves failed and fell back to u_nom")
    if not args.no_metrics:
        from rink_sim.metrics import evaluate_and_write, format_table

        metrics, written = evaluate_and_write(trace, scene)
        print()
        print(format_table(metrics))
        print("  metrics  " + ", ".join(str(p) for p in written))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from rink_sim.runner import compare_scene
    from rink_sim.scene import load_scene

    scene = load_scene(args.scene)
    if args.width % 16 or not 320 <= args.width <= 3840:
        raise ConfigError(f"--width must be a multiple of 16 in [320, 3840], got {args.width}")
    out = _default_out(args.out, DEFAULT_OUT / f"{scene.file_stem}.compare.mp4")
    base = _params_from(argparse.Namespace(p=None, clamp_mode=None, solver=None))
    res = compare_scene(
        scene,
        args.p,
        out,
        base_params=base,
        width=args.width,
        duration=args.duration,
        progress=not args.quiet,
    )
    print(
        f"compared p = {', '.join(f'{p:g}' for p in args.p)} on '{scene.name}': "
        f"{res.n_frames} frames in {res.wall_seconds:.1f} s wall"
    )
    print(f"  video    {out}")
    return 0


def cmd_import_bdc(args: argparse.Namespace) -> int:
    from rink_sim.bdc import import_bdc_report, list_power_plays
    from rink_sim.scene import save_scene

    if args.list is not None:
        rows = list_power_plays(args.list)
        if not rows:
            raise ConfigError(
                f"--list {str(args.list)!r}: no Big Data Cup tracking files found there"
            )
        for r in rows:
            dur = f"{r.duration:6.1f} s" if r.duration is not None else "     ? s"
            print(f"{r.pp_team or '?':<12} {dur}  {r.path}")
        return 0
    if args.tracking is None or args.output is None:
        raise ConfigError("import-bdc needs TRACKING_CSV and -o SCENE (or --list DIR)")
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise ConfigError(f"--end {args.end:g} must be after --start {args.start:g}")
    scene, report = import_bdc_report(
        args.tracking, args.events, args.start, args.end, pp_team=args.pp_team
    )
    path = save_scene(scene, args.output)
    print(report.summary())
    print(
        f"  scene    {path}  ({scene.n_frames} frames, {scene.duration:.1f} s, "
        f"{len(scene.attacker_ids)} attacker tracks, {scene.n_defenders} defenders)"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args))
    except RinkSimError as e:
        print(f"rink_sim: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rink_sim: interrupted; no partial output was kept", file=sys.stderr)
        return 130
