"""``python -m rink_sim``: the command line.

Every user error (bad scene, bad option, unwritable output) is a :class:`RinkSimError`: the CLI prints
it as one line on stderr and exits with status 2. Ctrl-C exits with status 130 and leaves no
half-written output behind.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from rink_sim.errors import ConfigError, RinkSimError

DEFAULT_OUT = Path("renders")

EPILOG = """examples:
  python -m rink_sim scenes
  python -m rink_sim run --scene finland                 # renders/finland.mp4 + trace
  python -m rink_sim run --scene czech --p 10 --no-video
  python -m rink_sim run --scene my_scene.json --snapshot 12
"""


def _positive_float(name: str) -> Callable[[str], float]:
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not v > 0 or v != v or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number > 0, got {s!r}")
        return v

    return parse


def _nonneg_float(name: str) -> Callable[[str], float]:
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {s!r}") from None
        if not v >= 0 or v == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a finite number >= 0, got {s!r}")
        return v

    return parse


class _Parser(argparse.ArgumentParser):
    """argparse exits with status 2 on usage errors already; keep messages on one line."""


def _add_controller_flags(sp: argparse.ArgumentParser) -> None:
    g = sp.add_argument_group("controller (paper defaults)")
    g.add_argument("--p", type=_positive_float("--p"), default=None,
                   help="house-area gain p: small = man-to-man, large = zone (default 2)")
    g.add_argument("--clamp-mode", choices=["paper", "qp"], default=None,
                   help="paper: clamp |u| to 3 m/s after the CBF (paper order, default); "
                        "qp: put the speed limit inside the QP")
    g.add_argument("--solver", choices=["closed_form", "piqp"], default=None,
                   help="CBF filter: closed-form one-constraint solution (default, faster) or piqp QP")


def _params_from(args: argparse.Namespace):  # -> Params
    from controllers.params import CbfSolver, ClampMode, Params

    kw: dict[str, object] = {}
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
        "run", help="simulate a scene; write the MP4, the per-frame trace and its sidecar",
        description="Simulate the defence against a scene's recorded attack. Writes "
        "renders/<scene>.mp4, renders/<scene>.trace.csv and renders/<scene>.trace.meta.json "
        "unless told otherwise.",
    )
    sp.add_argument("--scene", required=True, metavar="NAME|PATH",
                    help="a built-in scene name (see `scenes`) or a scene .json file")
    _add_controller_flags(sp)
    sp.add_argument("--out", type=Path, default=None, metavar="PATH",
                    help="MP4 path (default renders/<scene>.mp4)")
    sp.add_argument("--trace", type=Path, default=None, metavar="PATH",
                    help="trace CSV path (default renders/<scene>.trace.csv)")
    sp.add_argument("--no-video", action="store_true", help="skip the MP4 (headless, fastest)")
    sp.add_argument("--snapshot", type=_nonneg_float("--snapshot"), default=None, metavar="T",
                    help="also write a PNG of time T seconds (renders/<scene>_tT.png)")
    sp.add_argument("--duration", type=_positive_float("--duration"), default=None, metavar="S",
                    help="simulate only the first S seconds")
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    sp.set_defaults(func=cmd_run)
    return parser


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
    stem = scene.name
    trace = _default_out(args.trace, DEFAULT_OUT / f"{stem}.trace.csv")
    video = None if args.no_video else _default_out(args.out, DEFAULT_OUT / f"{stem}.mp4")
    snapshot = None
    if args.snapshot is not None:
        base = (video.parent if video is not None else trace.parent)
        snapshot = base / f"{stem}_t{args.snapshot:g}.png"
    outputs = RunOutputs(trace=trace, video=video, snapshot=snapshot, snapshot_t=args.snapshot)
    res = run_scene(scene, outputs, params=params, duration=args.duration, progress=not args.quiet)
    print(f"simulated {res.sim_seconds:.1f} s of '{scene.name}' (p = {params.p:g}) in "
          f"{res.wall_seconds:.1f} s wall ({res.realtime_factor:.1f}x real time)")
    for label, path in (("video", video), ("trace", trace), ("snapshot", snapshot)):
        if path is not None:
            print(f"  {label:<9}{path}")
    c = res.stats
    if c.get("clamp_overrides"):
        print(f"  note: the 3 m/s clamp overrode the CBF in {c['clamp_overrides']} defender-frames "
              f"(paper order; --clamp-mode qp keeps the speed limit inside the QP)")
    if c.get("qp_failures"):
        print(f"  note: {c['qp_failures']} CBF solves failed and fell back to u_nom")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except RinkSimError as e:
        print(f"rink_sim: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rink_sim: interrupted; no partial output was kept", file=sys.stderr)
        return 130
