"""``scenes``, ``run`` and ``compare``: simulate a scene, write its video, trace and metrics."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rink_sim.cli.common import (
    DEFAULT_OUT,
    add_controller_flags,
    add_defence_flag,
    count_check,
    default_out,
    defence_spec,
    int_arg,
    nonneg_float,
    p_value,
    positive_float,
    settings_from,
)
from rink_sim.cli.guards import check_outputs, scene_input
from rink_sim.errors import ConfigError

if TYPE_CHECKING:
    from rink_sim.render.drawspawn import DrawChild

MAX_PANELS = 6
"""Most runs one compare video stacks."""


def metrics_outputs(trace: Path) -> list[tuple[str, Path]]:
    """The metrics files written beside ``trace`` (the matched PNG only for real defenders,
    checked anyway: it must not clash either)."""
    from rink_sim.analysis.metrics_io import metrics_stem

    stem = metrics_stem(trace)
    return [("metrics", stem.with_name(stem.name + s))
            for s in (".metrics.json", ".metrics.csv", ".matched.png", ".matched.svg",
                      ".deviation.csv")]


def add_parsers(sub: Any) -> None:
    """Register ``scenes``, ``run`` and ``compare``."""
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
    add_defence_flag(sp)
    add_controller_flags(sp)
    sp.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="PATH",
        help="MP4 path (default renders/<scene>.mp4); the trace, sidecar, metrics and snapshot "
        "go beside it unless named",
    )
    sp.add_argument(
        "--trace",
        type=Path,
        default=None,
        metavar="PATH",
        help="trace CSV path (default beside --out as <name>.trace.csv, else "
        "renders/<scene>.trace.csv)",
    )
    sp.add_argument("--no-video", action="store_true", help="skip the MP4 (headless, fastest)")
    sp.add_argument("--one-process", action="store_true",
                    help="draw the video (headless: write the trace's rows and compute the "
                    "metrics) in this process instead of a second one (the same files; the "
                    "second process is faster on idle cores, this on a machine whose cores are "
                    "busy with other work)")
    sp.add_argument(
        "--snapshot",
        type=nonneg_float("--snapshot"),
        default=None,
        metavar="T",
        help="also write a PNG of time T seconds (<scene>_tT.png beside the video, or beside "
        "the trace with --no-video)",
    )
    _add_duration_and_quiet(sp)
    sp.add_argument(
        "--no-metrics",
        action="store_true",
        help="skip the evaluation metrics written beside the trace",
    )
    add_view_flags(sp)
    sp.set_defaults(func=cmd_run, gc_resumes_itself=True)  # run_scene resumes it (gcstart)
    _add_compare_parser(sub)


def add_view_flags(sp: argparse.ArgumentParser) -> None:
    """``--view`` and ``--speed``, shared by ``run``, ``compare`` and ``report``."""
    sp.add_argument(
        "--view",
        choices=["zone", "full"],
        default=None,
        help="zone: the defensive zone and 3 m beyond its blue line, players ~2.4x larger "
        "(default for scenes with recorded penalty killers); full: the whole rink (default "
        "otherwise)",
    )
    sp.add_argument(
        "--speed",
        type=positive_float("--speed"),
        default=1.0,
        metavar="F",
        help="playback speed of the video, e.g. 0.5 for slow motion (default 1; the simulation "
        "is unchanged)",
    )


def view_for(args: argparse.Namespace, scene: Any) -> str:
    """The ``--view`` asked for, else zone for scenes with recorded defenders, else full."""
    if args.view is not None:
        return str(args.view)
    return "zone" if scene.defenders_real is not None else "full"


def _add_duration_and_quiet(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--duration",
        type=positive_float("--duration"),
        default=None,
        metavar="S",
        help="simulate only the first S seconds",
    )
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _add_compare_parser(sub: argparse._SubParsersAction) -> None:
    sp = sub.add_parser(
        "compare",
        help="one MP4 with several runs of a scene stacked top to bottom (p values, defences)",
        description="Simulate the scene once per defence and p and write one MP4 with the runs "
        "stacked top to bottom, each labelled — the paper's man-to-man / intermediate / zone "
        "figure as a video, or defences side by side (--defence paper shadow).",
    )
    sp.add_argument(
        "--scene",
        required=True,
        metavar="NAME|PATH",
        help="a built-in scene name (see `scenes`) or a scene .json file",
    )
    sp.add_argument(
        "--p",
        type=p_value(),
        nargs="+",
        default=None,
        metavar="P",
        help="house gains to compare (default: the paper's 0.5 3 10 for one defence, else the "
        "p of --params or 2)",
    )
    add_defence_flag(sp, several=True)
    add_controller_flags(sp, p_flag=False)
    sp.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="PATH",
        help="MP4 path (default renders/<scene>.compare.mp4)",
    )
    sp.add_argument(
        "--width",
        type=int_arg("--width", 320, 3840),
        default=None,
        metavar="PX",
        help="width of each panel in pixels, a multiple of 16 (default 960; 640 in the zone "
        "view, where panels sit side by side)",
    )
    _add_duration_and_quiet(sp)
    add_view_flags(sp)
    sp.set_defaults(func=cmd_compare)


def cmd_scenes(args: argparse.Namespace) -> int:
    from rink_sim.sim.scene import list_scenes

    rows = list_scenes()
    width = max((len(n) for n, _ in rows), default=4)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    if args.no_video or args.one_process:  # headless runs never import drawing code
        return _run(args, None)
    from rink_sim.render.drawspawn import start_early

    # the drawing process loads (numba, its kernels: ~0.8 s of CPU) while this one reads the
    # scene and builds the defence; it is killed if the run never takes it
    with start_early(True) as child:
        return _run(args, child)


def _run(args: argparse.Namespace, child: DrawChild | None) -> int:
    from rink_sim.runs.runner import RunOutputs, run_scene
    from rink_sim.sim.scene import load_scene
    from rink_sim.sim.trace import meta_path_for

    scene = load_scene(args.scene)
    settings = settings_from(args)
    params = settings.params
    defence = args.defence or "paper"
    stem = scene.file_stem
    if args.out is not None and args.trace is None:  # one run's files stay together
        trace = args.out.with_name(f"{args.out.stem}.trace.csv")
    else:
        trace = default_out(args.trace, DEFAULT_OUT / f"{stem}.trace.csv")
    video = None if args.no_video else default_out(args.out, DEFAULT_OUT / f"{stem}.mp4")
    snapshot = None
    if args.snapshot is not None:
        base = video.parent if video is not None else trace.parent
        snapshot = base / f"{stem}_t{args.snapshot:g}.png"
    inputs = [scene_input(scene), ("the parameters file", args.params)]
    check_outputs(inputs, [("trace", trace), ("video", video)])  # names first
    metric_files = [] if args.no_metrics else metrics_outputs(trace)
    check_outputs(inputs,
                  [("trace", trace), ("trace sidecar", meta_path_for(trace)), ("video", video),
                   ("snapshot", snapshot), *metric_files])
    outputs = RunOutputs(trace=trace, video=video, snapshot=snapshot, snapshot_t=args.snapshot)
    opts = None
    if video is not None or snapshot is not None:  # headless runs never import the renderer
        from rink_sim.render.options import RenderOptions

        opts = RenderOptions(view=view_for(args, scene), speed=args.speed)
    evaluated: dict[str, Any] = {}

    def metrics(proc: Any = None) -> list[Path]:
        """The metrics of the trace (written while the video is finished, if there is one);
        ``proc``: the :class:`~rink_sim.runs.metricproc.MetricsProcess` that measured every
        frame while the run simulated and draws the matched chart meanwhile."""
        from rink_sim.analysis.metrics_io import metrics_stem, write_metrics

        pre = proc.finish() if proc is not None else None
        if pre is not None:  # the child measured every frame: only the files are left
            from rink_sim.runs.metricproc import metrics_for, write_answer
            from rink_sim.sim.trace import read_meta

            m = metrics_for(pre, proc.sent, trace, scene, read_meta(trace))
            if m is not None:
                evaluated["metrics"] = m
                written, evaluated["deviation"] = write_answer(m, pre, proc, trace, scene)
                evaluated["written"] = written
                return list(written)
        # no child, or its answer is not this trace's (warned): all of it here
        from rink_sim.analysis.deviation import write_deviation
        from rink_sim.analysis.metrics import evaluate
        from rink_sim.sim.trace import read_trace

        tr = read_trace(trace)  # once, for the metrics and the deviation table
        m = evaluated["metrics"] = evaluate(tr, scene)
        written = write_metrics(m, metrics_stem(trace))
        dev = evaluated["deviation"] = write_deviation(trace, scene, tr)
        if dev is not None:
            written.append(dev[0])
        evaluated["written"] = written
        return list(written)

    run = dict(params=params, world_params=settings.world, duration=args.duration,
               progress=not args.quiet, defence=defence_spec(args, defence),
               render_options=opts,
               meanwhile=metrics if video is not None and not args.no_metrics else None,
               draw_process=False if args.one_process else None,
               drawing_child=child)
    with contextlib.ExitStack() as stack:
        proc = None
        if video is None and not args.one_process:
            from rink_sim.runs.metricproc import MetricsProcess, blas_threads, worthwhile
            from rink_sim.sim.simulation import frames_of

            # the trace's rows and the metrics in a second process while it simulates
            frames = frames_of(scene, args.duration)
            if worthwhile(frames):
                proc = stack.enter_context(MetricsProcess(scene, params, frames=frames,
                                                          measure=not args.no_metrics))
        with blas_threads(1) if proc is not None else contextlib.nullcontext():
            # the child measures every frame and writes the trace's rows
            res = run_scene(scene, outputs,
                            trace_writer=proc.trace_writer if proc is not None else None, **run)
        if not args.no_metrics and not evaluated:  # headless: after the run, out of its wall
            metrics(proc)  # time
    print(
        f"simulated {res.sim_seconds:.1f} s of '{scene.name}' (defence {res.defence}, "
        f"p = {params.p:g}) in "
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
    if "safety_solves" in c:
        print(f"  safety QP: solved in {c['safety_solves']} of {c['safety_frames']} frames "
              f"(the others were already safe), {c['safety_failures']} failures")
    elif c.get("qp_failures"):
        print(f"  note: {c['qp_failures']} CBF solves failed and fell back to u_nom")
    if not args.no_metrics:
        from rink_sim.analysis.deviation import deviation_table
        from rink_sim.analysis.metrics_io import format_table

        print()
        print(format_table(evaluated["metrics"]))
        dev = evaluated["deviation"]
        if dev is not None:
            print("where the real killers deviated most from the simulated defence:")
            print(deviation_table(dev[1]))
        print("  metrics  " + ", ".join(str(p) for p in evaluated["written"]))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from rink_sim.runs.compare import compare_scene
    from rink_sim.sim.scene import load_scene

    scene = load_scene(args.scene)
    view = view_for(args, scene)
    width = args.width if args.width is not None else (640 if view == "zone" else 960)
    if width % 16 or not 320 <= width <= 3840:
        raise ConfigError(f"--width must be a multiple of 16 in [320, 3840], got {width}")
    count_check("--p", args.p or [], MAX_PANELS)
    count_check("--defence", args.defence or [], MAX_PANELS)
    out = default_out(args.out, DEFAULT_OUT / f"{scene.file_stem}.compare.mp4")
    check_outputs([scene_input(scene), ("the parameters file", args.params)],
                  [("video", out)])
    settings = settings_from(args)
    defences = args.defence or ["paper"]
    ps = args.p if args.p is not None else (
        [0.5, 3.0, 10.0] if len(defences) == 1 and args.params is None else [settings.params.p])
    res = compare_scene(
        scene,
        ps,
        out,
        base_params=settings.params,
        width=width,
        duration=args.duration,
        progress=not args.quiet,
        defences=[defence_spec(args, d) for d in defences],
        world_params=settings.world,
        view=view,
        speed=args.speed,
    )
    what = f"p = {', '.join(f'{p:g}' for p in ps)}"
    if len(defences) > 1:
        what = f"defences {', '.join(defences)} ({what})"
    print(f"compared {what} on '{scene.name}' ({view} view): {res.n_frames} frames in "
          f"{res.wall_seconds:.1f} s wall")
    print(f"  video    {out}")
    return 0

