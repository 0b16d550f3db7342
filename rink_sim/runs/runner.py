"""Run a scene end to end: simulate, write the trace + sidecar, and (optionally) the MP4 / a PNG.

This is what ``python -m rink_sim run`` calls; :func:`run_scene` is also the library entry point for
notebooks and parameter sweeps. All outputs are written atomically: an error or Ctrl-C leaves no
half-written file behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import platform
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.params import Params
from rink_sim import gcstart
from rink_sim._version import __version__
from rink_sim.analysis.facing import FacingCounter
from rink_sim.defences import DefenceSpec, defence_world, make_defence
from rink_sim.errors import ConfigError
from rink_sim.progress import Progress
from rink_sim.sim.defence import Defence
from rink_sim.sim.frames import TraceFrame
from rink_sim.sim.scene import Scene
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.skater_world import SkaterWorld
from rink_sim.sim.trace import TraceWriter, meta_path_for, write_meta
from rink_sim.sim.world import WorldParams

if TYPE_CHECKING:
    from rink_sim.render.drawspawn import DrawChild


@dataclass(frozen=True)
class RunOutputs:
    """Where a run writes. ``None`` skips that output."""

    trace: Path | None
    video: Path | None = None
    snapshot: Path | None = None
    snapshot_t: float | None = None


@dataclass(frozen=True)
class RunResult:
    scene: str
    n_frames: int
    sim_seconds: float
    wall_seconds: float
    outputs: RunOutputs
    stats: dict[str, int]
    defence: str = "paper"
    """The defence's name (``paper+safety`` behind the safety QP)."""

    @property
    def realtime_factor(self) -> float:
        return self.sim_seconds / self.wall_seconds if self.wall_seconds > 0 else float("inf")


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version(), "rink_sim": __version__}
    for name in (
        "numpy",
        "scipy",
        "pymunk",
        "qpsolvers",
        "piqp",
        "imageio",
        "imageio-ffmpeg",
        "pillow",
    ):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def run_meta(sim: Simulation, stats: dict[str, int],
             facing: FacingCounter | None = None) -> dict[str, Any]:
    """The JSON sidecar: scene, every parameter, rink geometry, timing, counters, versions
    (and the defenders' "facing the play" share when ``facing`` counted it)."""
    scene, rink = sim.scene, sim.scene.rink
    wp = sim.world_params
    return {
        "format": "rink_sim.trace/1",
        "scene": {
            "name": scene.name,
            "description": scene.description,
            "provenance": scene.provenance,
            "source_path": scene.source_path,
            "n_frames_simulated": sim.n_frames,
            "n_frames_in_scene": scene.n_frames,
            "n_defenders": scene.n_defenders,
            "attacker_ids": list(scene.attacker_ids),
            "has_real_defenders": scene.defenders_real is not None,
        },
        "fps": scene.fps,
        "defence": sim.defence.describe(),
        "params": sim.params.to_dict(),
        "world": _asdict(wp),
        "physics": {
            "skater": sim.skater.value,
            "timestep_s": wp.physics_dt(scene.fps),
            "substeps_per_frame": wp.substeps(scene.fps),
            **({"skating_mode_seconds": sim.world.mode_seconds(wp.physics_dt(scene.fps))}
               if isinstance(sim.world, SkaterWorld) else {}),
        },
        "rink": {
            "preset": rink.preset.value,
            "length_m": rink.length,
            "width_m": rink.width,
            "corner_radius_m": rink.corner_radius,
            "goal_line_m": rink.goal_line,
            "blue_line_m": rink.blue_line,
            "density_goal_point": list(rink.goal_point),
        },
        "counters": stats,
        **({"facing_play": facing.as_dict()} if facing is not None else {}),
        "versions": package_versions(),
    }


def _asdict(obj: Any) -> dict[str, Any]:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: (_asdict(v) if dataclasses.is_dataclass(v) else v)
                for f in dataclasses.fields(obj) for v in [getattr(obj, f.name)]}
    return dict(obj)


def run_scene(
    scene: Scene,
    outputs: RunOutputs,
    params: Params | None = None,
    world_params: WorldParams | None = None,
    duration: float | None = None,
    progress: bool = True,
    render_options: Any = None,
    defence: str | DefenceSpec | Defence | None = None,
    meanwhile: Callable[[], Sequence[Path]] | None = None,
    draw_process: bool | None = None,
    observe: Callable[[TraceFrame], None] | None = None,
    trace_writer: Callable[[Path], TraceWriter] | None = None,
    drawing_child: DrawChild | None = None,
) -> RunResult:
    """Simulate ``scene`` and write the requested outputs.

    ``defence``: a registered name (:mod:`rink_sim.defences`), a spec or a built defence;
    None is the paper's.

    ``meanwhile``: called once the trace and its sidecar are written, while the video is still
    being drawn and encoded (e.g. the metrics, which read the trace); it returns the files it
    wrote, which are removed with the run's other outputs if the video then fails. An exception
    it raises is raised once the video is finished, and the run's outputs are kept.

    ``draw_process``: draw the video in a second process (:mod:`rink_sim.render.drawproc`)
    while this one simulates; None (the default) does so where the platform allows. The frames,
    and so the MP4, are the same either way.

    ``observe``: called with every frame after it is written to the trace (e.g.
    :meth:`rink_sim.runs.metricproc.MetricsProcess.send`).

    ``trace_writer``: makes the trace's writer from its path (default
    :class:`~rink_sim.sim.trace.TraceWriter`; e.g.
    :meth:`rink_sim.runs.metricproc.MetricsProcess.trace_writer`, whose child writes the rows).

    ``drawing_child``: a drawing process the caller started early
    (:func:`rink_sim.render.drawspawn.start_early`, loading while the caller read the scene),
    which draws this run's video in a second process; the caller closes it (killing it if this
    run never took it).
    """
    want_frames = outputs.video is not None or outputs.snapshot is not None
    prm = params if params is not None else Params()
    if outputs.video is not None and drawing_child is not None:
        draw_process = True
    elif outputs.video is not None and draw_process is None:
        from rink_sim.render.drawspawn import supported

        draw_process = supported()
    snapshot: dict[str, np.ndarray] = {}
    written: list[Path] = []  # this run's published files: removed if a later step fails
    failed: Exception | None = None  # raised by ``meanwhile``: re-raised once the video is done
    try:
        with contextlib.ExitStack() as video:
            # first, so the drawing process starts (imports, static layers) while the defence
            # is built
            drawing = (_start_drawing(video, scene, prm, outputs, render_options, drawing_child)
                       if outputs.video is not None and draw_process else None)
            world_params = defence_world(defence, world_params)
            built = make_defence(defence, scene, prm, world_params)
            sim = Simulation(scene, prm, world_params, duration=duration, keep_phi=want_frames,
                             defence=built)
            if outputs.snapshot_t is not None:
                t_max = (sim.n_frames - 1) / scene.fps
                if not 0 <= outputs.snapshot_t <= t_max:
                    raise ConfigError(
                        f"--snapshot {outputs.snapshot_t} s is outside the run [0, {t_max:.2f}] s"
                    )
            gcstart.resume()  # the CLI's start-up is over (rink_sim.gcstart; else nothing)
            start = time.perf_counter()
            with contextlib.ExitStack() as stack:
                writer = trace_writer if trace_writer is not None else TraceWriter
                trace = stack.enter_context(writer(outputs.trace)) if outputs.trace else None
                sink: Callable[[TraceFrame], None] | None = None
                if drawing is not None:
                    sink = drawing.send
                elif want_frames:
                    sink = stack.enter_context(_visual_sink(sim, outputs, render_options,
                                                            snapshot))
                bar = stack.enter_context(Progress(sim.n_frames, f"{scene.name}",
                                                   enabled=progress))
                facing = FacingCounter()
                for fr in sim:
                    facing.add(fr)
                    if trace is not None:
                        trace.write(fr)
                    if sink is not None:
                        sink(fr)
                    if observe is not None:
                        observe(fr)
                    bar.update()
                stats = sim.stats.as_dict()
                counters = getattr(built, "counters", None)
                if callable(counters):  # e.g. the safety QP's solves and failures
                    stats.update(counters())
            if drawing is not None:
                drawing.end()  # the child finishes the video while the rest is written
            if outputs.video is not None and drawing is None:
                written.append(outputs.video)
            # the trace is complete; the sidecar, the snapshot and the caller's files come
            # after it, and a failure there removes what this run wrote, so no run ever leaves
            # a partial set of outputs
            if outputs.trace is not None:
                written.append(outputs.trace)
                write_meta(meta_path_for(outputs.trace), run_meta(sim, stats, facing))
                written.append(meta_path_for(outputs.trace))
            if outputs.snapshot is not None and "image" in snapshot:
                from rink_sim.render.video import write_png

                write_png(outputs.snapshot, snapshot["image"])
                written.append(outputs.snapshot)
            if meanwhile is not None:
                try:
                    written.extend(meanwhile())
                except Exception as e:  # the run's own outputs are complete: keep them
                    failed = e
            if drawing is not None:
                drawing.finish()
        if drawing is not None:  # published when the block closed
            written.extend(p for p in (outputs.video, outputs.snapshot) if p is not None)
    except BaseException:
        for path in written:
            with contextlib.suppress(OSError):
                Path(path).unlink()
        raise
    if failed is not None:
        raise failed
    wall = time.perf_counter() - start
    return RunResult(scene.name, sim.n_frames, (sim.n_frames - 1) / scene.fps, wall, outputs, stats,
                     sim.defence.name)


def renderer_args(scene: Scene, params: Params, options: Any = None) -> dict[str, Any]:
    """The keyword arguments of the :class:`~rink_sim.render.renderer.Renderer` of a run of
    ``scene`` under ``params`` (picklable, for the drawing process)."""
    from rink_sim.render.options import RenderOptions

    return {
        "rink": scene.rink,
        "options": options if options is not None else RenderOptions(),
        "scene_name": scene.name,
        "p": params.p,
        "geometry": scene.rink.density_geometry(params),
        "grid": params.grid,
        "cbf_d": params.d,
        "real_ids": tuple(scene.defender_ids),
    }


def make_renderer(scene: Scene, params: Params, options: Any = None) -> Any:
    """The :class:`~rink_sim.render.renderer.Renderer` of a run of ``scene`` under ``params``."""
    from rink_sim.render.renderer import Renderer

    return Renderer(**renderer_args(scene, params, options))


def _start_drawing(stack: contextlib.ExitStack, scene: Scene, params: Params,
                   outputs: RunOutputs, render_options: Any, child: DrawChild | None = None
                   ) -> Any:
    """Open the MP4 (ffmpeg) and the drawing process feeding it (``child``, one started early,
    else a new one), inside ``stack``; the snapshot frame, if any, goes to a temporary PNG
    renamed once the MP4 is published."""
    from rink_sim.atomic import forget_temp, make_temp, publish
    from rink_sim.render.drawproc import DrawProcess
    from rink_sim.render.geometry import view_layout
    from rink_sim.render.video import Mp4Writer

    assert outputs.video is not None
    args = renderer_args(scene, params, render_options)
    opts = args["options"]
    layout = view_layout(scene.rink, opts.view, opts.width)
    size = (layout.width, layout.height)
    snap = None
    if outputs.snapshot is not None and outputs.snapshot_t is not None:
        dest, tmp = outputs.snapshot, make_temp(outputs.snapshot, suffix=".tmp.png")
        snap = (int(round(outputs.snapshot_t * scene.fps)), tmp)

        def snapshot_exit(exc_type: Any, exc: Any, tb: Any) -> None:
            if exc_type is None and tmp.stat().st_size > 0:
                publish(tmp, dest)
                return
            forget_temp(tmp)
            with contextlib.suppress(OSError):
                tmp.unlink()

        stack.push(snapshot_exit)  # runs after the MP4 is published (or discarded)
    stdin = child.take_video_input() if child is not None else None
    writer = stack.enter_context(Mp4Writer(outputs.video, scene.fps * opts.speed, size,
                                           stdin=stdin))
    return stack.enter_context(DrawProcess(writer, args, size, scene.fps, snap, child))


def render_frames(scene: Scene, params: Params, frames: Sequence[TraceFrame],
                  video: str | Path, options: Any = None, progress: bool = False) -> Path:
    """Encode already simulated frames as an MP4 (atomically); returns its path."""
    from rink_sim.render.video import Mp4Writer

    renderer = make_renderer(scene, params, options)
    history = renderer.trail_history(scene.fps)
    with Mp4Writer(Path(video), scene.fps * renderer.options.speed, renderer.size) as writer, \
            Progress(len(frames), f"render {scene.name}", enabled=progress) as bar:
        for fr in frames:
            writer.append(renderer.render_image(fr, history))
            history.append(fr)
            bar.update()
    return Path(video)


@contextlib.contextmanager
def _visual_sink(
    sim: Simulation, outputs: RunOutputs, render_options: Any, snapshot: dict[str, np.ndarray]
) -> Iterator[Any]:
    """A callable taking each frame: renders it into the MP4 and keeps the snapshot frame's
    image in ``snapshot["image"]`` (written by the caller once the run has succeeded)."""
    from rink_sim.render.video import Mp4Writer

    renderer = make_renderer(sim.scene, sim.params, render_options)
    snap_frame = (
        None if outputs.snapshot_t is None else int(round(outputs.snapshot_t * sim.scene.fps))
    )
    history = renderer.trail_history(sim.scene.fps)
    with contextlib.ExitStack() as stack:
        writer = None
        if outputs.video is not None:
            writer = stack.enter_context(
                Mp4Writer(outputs.video, sim.scene.fps * renderer.options.speed, renderer.size))

        def sink(fr: TraceFrame) -> None:
            snap = snap_frame is not None and fr.frame == snap_frame
            if writer is not None or snap:  # a snapshot alone renders one frame, not the run
                image = renderer.render_image(fr, history)
                if writer is not None:
                    writer.append(image)
                if snap:
                    snapshot["image"] = np.asarray(image)
            history.append(fr)

        yield sink


from rink_sim.runs.compare import CompareResult, Variant, compare_runs, compare_scene  # noqa: E402

__all__ = ["CompareResult", "RunOutputs", "RunResult", "Variant", "compare_runs", "compare_scene",
           "run_scene"]
