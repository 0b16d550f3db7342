"""Render + encode throughput and the real-time factor of ``run --scene finland`` with its video:
this tree against a baseline revision, measured in the same run (issue 12: >= 4x real time).

The baseline (``--baseline REV``, default :data:`BASELINE_REV`, main before the render speed
work) is extracted with ``git archive`` into a temporary folder. Every measurement runs as a
separate process with ``PYTHONPATH`` pointing at one tree or the other, the two trees interleaved:

* **render + encode**: a synthetic 30 fps scene (``--seconds``; five attackers, five defenders,
  recorded "ghost" defenders, a goalie, a puck, two pass-cut pairs, the density φ from the real
  ``controllers.density.DensityGrid``; seeded smooth random motion, so the figures do not depend
  on the physics) drawn and encoded into an MP4 as ``run`` does (ffmpeg in its own process), in
  the full view (1280 px) and the zone view, and drawn without encoding;
* **end to end**: ``python -m rink_sim run --scene finland`` (24 s of play: simulation, trace,
  MP4, metrics; the whole process), in the full view (finland's default) and with
  ``--view zone``; the issue's goal is >= 4x real time. Each tree first runs it once, untimed,
  as a user's first run would (Python writes the bytecode, numba compiles its cached kernels:
  the baseline's extracted tree has none yet), as ``bench_run.py`` does.

Each row gives wall-clock frames/s (or the real-time factor), the CPU time of the Python process
and of ffmpeg, and what that CPU cost allows on 2 idle cores: the machine is shared, so wall-clock
figures move with other people's jobs and CPU time moves less. The benchmark also checks that
nothing visible changed: the rendered frames of both trees (a SHA-1 per frame), the finland
traces (the simulation must not change) and the finland MP4 files are compared byte for byte, and
where the bytes differ (other encoder settings, another conversion to yuv420p) frame by frame
after decoding, with how far apart the decoded pictures are (mean and largest difference of the
samples, PSNR).

Run: ``.venv/bin/python benchmarks/bench_render.py`` (a few minutes on 2 cores;
``--seconds 10`` for a quicker look, ``--repeat 3`` for the best of three).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from whole import ROOT, Timing, best_in_turns, extract, run_cli, tree_env  # noqa: E402

BASELINE_REV = "31ce106"
"""main before the render speed work."""
FPS = 30.0
FINLAND_PLAY = 24.0
"""Seconds of play in the built-in finland scene (721 frames at 30 fps)."""


def smooth_paths(rng: np.random.Generator, n: int, frames: int, lo: np.ndarray, hi: np.ndarray,
                 fps: float) -> tuple[np.ndarray, np.ndarray]:
    """``n`` smooth paths inside the box [lo, hi] (sums of three random sinusoids per axis).

    Returns positions (frames, n, 2) [m] and their exact time derivatives (frames, n, 2) [m/s].
    """
    t = np.arange(frames) / fps
    pos = np.zeros((frames, n, 2))
    vel = np.zeros((frames, n, 2))
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    for i in range(n):
        for k in range(2):
            amp = rng.uniform(0.1, 0.35, 3) * half[k]
            omega = rng.uniform(0.15, 0.6, 3)
            phase = rng.uniform(0, 2 * np.pi, 3)
            pos[:, i, k] = centre[k] + np.sin(np.outer(t, omega) + phase) @ amp
            vel[:, i, k] = (np.cos(np.outer(t, omega) + phase) * omega) @ amp
    return pos, vel


def synthetic_frames(rink: Any, seconds: float, seed: int = 7) -> Iterator[Any]:
    """Frames of a synthetic attack in the left zone with defenders trailing goal-side."""
    from controllers.command import Command
    from controllers.density import DensityGrid
    from controllers.params import Params
    from rink_sim.sim.frames import TraceFrame

    rng = np.random.default_rng(seed)
    n_frames = int(round(seconds * FPS))
    grid = DensityGrid(rink.outline, Params(), rink.density_geometry())
    att, att_vel = smooth_paths(rng, 5, n_frames, np.array([3.0, 4.0]),
                                np.array([rink.half_x - 2, rink.width - 4]), FPS)
    goal = np.array(rink.goal_point)
    dfd = att + 0.35 * (goal - att)  # goal-side of each attacker
    dfd_vel = 0.65 * att_vel
    att_ids = tuple(f"A{i + 1}" for i in range(5))
    def_ids = tuple(f"D{i + 1}" for i in range(5))
    for k in range(n_frames):
        holder = (k // 90) % 5  # the puck moves every 3 s
        phi = grid.phi(att[k], att_vel[k], holder)
        others = [j for j in range(5) if j != holder]
        target = np.array([others[0], -1, others[1], -1, -1])
        n = 5
        cmd = Command(u=dfd_vel[k], u_nom=dfd_vel[k], cent=dfd[k], mass=np.ones(n),
                      target=target, h=np.where(target >= 0, 0.2, np.nan),
                      clamp_overrode=np.zeros(n, dtype=bool), qp_failed=np.zeros(n, dtype=bool))
        yield TraceFrame(
            frame=k, t=k / FPS, defender_ids=def_ids, def_pos=dfd[k], def_vel=dfd_vel[k],
            attacker_ids=att_ids, att_pos=att[k], att_vel=att_vel[k], puck_holder=att_ids[holder],
            command=cmd,
            passcut_target=tuple(att_ids[j] if j >= 0 else None for j in target),
            real_def_pos=dfd[k] + np.array([1.2, -0.8]), puck=att[k, holder] + 0.5, phi=phi,
            goalie=np.array([rink.goal_line + 1.0, rink.width / 2]),
        )


# --------------------------------------------------------------------------- worker (one tree)
def _render_pass(renderer: Any, frames: list[Any], out: Path | None) -> dict[str, Any]:
    """Render (and encode when ``out`` is given) ``frames`` with trails, as ``run`` does."""
    from rink_sim.render.video import Mp4Writer

    draw = getattr(renderer, "render_image", renderer.render)  # the baseline has only render()
    history = renderer.trail_history(FPS)
    hashes = []
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu0, start = time.process_time(), time.perf_counter()
    with contextlib.ExitStack() as stack:
        writer = stack.enter_context(Mp4Writer(out, FPS, renderer.size)) if out else None
        for fr in frames:
            image = draw(fr, history)
            if writer is not None:
                writer.append(image)
            else:
                hashes.append(hashlib.sha1(np.asarray(image).tobytes()).hexdigest())
            history.append(fr)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    ffmpeg = (children1.ru_utime + children1.ru_stime) - (children0.ru_utime + children0.ru_stime)
    n = len(frames)
    return {"fps": n / wall, "cpu_ms": cpu / n * 1e3, "ffmpeg_ms": ffmpeg / n * 1e3,
            "hashes": hashes}


def worker(seconds: float, width: int) -> None:
    """Measure this interpreter's tree (``PYTHONPATH``); print the results as one JSON line."""
    from rink_sim.render.renderer import Renderer, RenderOptions
    from rink_sim.sim.rink import Rink

    rink = Rink.from_preset("paper")
    frames = list(synthetic_frames(rink, seconds))
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        for view in ("full", "zone"):
            t0 = time.perf_counter()
            renderer = Renderer(rink, RenderOptions(width=width, view=view),
                                scene_name="synthetic", p=2.0, geometry=rink.density_geometry(),
                                real_ids=("FIN-4", "FIN-12", "FIN-88", "FIN-track7", "FIN-21"))
            setup = time.perf_counter() - t0
            renderer.render(frames[0], [])  # not timed: lazy imports and per-renderer caches
            enc = _render_pass(renderer, frames, Path(tmp) / f"{view}.mp4")
            only = _render_pass(renderer, frames, None)
            out[view] = {"setup_s": setup, "size": list(renderer.size), "encode": enc,
                         "render": only}
    print(json.dumps(out))


# --------------------------------------------------------------------------- driver
def measure_tree(tree: Path, seconds: float, width: int) -> dict[str, Any]:
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--worker",
                          "--seconds", str(seconds), "--width", str(width)],
                         env=tree_env(tree), cwd=tree, check=True, capture_output=True, text=True)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def run_finland(tree: Path, out: Path, view: str) -> Timing:
    """One whole ``python -m rink_sim run --scene finland`` process (MP4, trace, metrics)."""
    return run_cli(tree, ["run", "--scene", "finland", "-q", "--out", str(out), "--view", view])


def idle_fps(row: dict[str, Any], cores: int = 2) -> float:
    """Frames/s this CPU cost allows on ``cores`` idle cores (the drawing runs on one core)."""
    cpu, ff = row["cpu_ms"], row["ffmpeg_ms"]
    return 1e3 / max(cpu, (cpu + ff) / cores)


def same(a: Path, b: Path) -> str:
    if a.read_bytes() == b.read_bytes():
        return "identical"
    if a.suffix == ".mp4":  # encoder settings may change the bytes: are the pictures the same?
        da, db = decoded(a), decoded(b)
        if da == db:
            return f"bytes differ, decoded frames identical ({len(da)} compared)"
        return f"DIFFER in {sum(x != y for x, y in zip(da, db, strict=False))} decoded frames" \
            + (f", {len(da)} against {len(db)} frames" if len(da) != len(db) else "") \
            + f" ({picture_change(a, b)})"
    return "DIFFER"


def picture_change(a: Path, b: Path) -> str:
    """How far the decoded pictures of two MP4s of one size are apart: the mean and largest
    difference of their yuv420p samples and the PSNR, over the frames both have."""
    import imageio_ffmpeg

    def frames(mp4: Path) -> subprocess.Popen[bytes]:
        return subprocess.Popen([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(mp4),
                                 "-f", "rawvideo", "-pix_fmt", "yuv420p", "-"],
                                stdout=subprocess.PIPE)

    w, h = _size(a)
    n = w * h * 3 // 2
    pa, pb = frames(a), frames(b)
    assert pa.stdout is not None and pb.stdout is not None
    total = sq = 0.0
    largest, count = 0, 0
    while True:
        fa, fb = pa.stdout.read(n), pb.stdout.read(n)
        if len(fa) < n or len(fb) < n:
            break
        d = np.frombuffer(fa, np.uint8).astype(np.int16) - np.frombuffer(fb, np.uint8)
        total += float(np.abs(d).sum())
        sq += float((d.astype(np.int32) ** 2).sum())
        largest = max(largest, int(np.abs(d).max()))
        count += 1
    for proc in (pa, pb):
        proc.kill()
        proc.wait()
    if not count:
        return "no frame decoded"
    mse = sq / (count * n)
    psnr = "inf" if mse == 0 else f"{10 * np.log10(255.0 ** 2 / mse):.1f}"
    return (f"decoded samples differ by {total / (count * n):.3f} levels on average, at most "
            f"{largest}; PSNR {psnr} dB over {count} frames")


def _size(mp4: Path) -> tuple[int, int]:
    """The frame size of ``mp4`` (what ffmpeg says of its video stream)."""
    import re

    import imageio_ffmpeg

    said = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(mp4)],
                          capture_output=True, text=True, check=False).stderr
    found = re.search(r"Video: .*?, (\d+)x(\d+)", said)
    if found is None:
        raise RuntimeError(f"{mp4}: no video stream size in ffmpeg's description")
    return int(found.group(1)), int(found.group(2))


def decoded(mp4: Path) -> list[str]:
    """The MD5 of every decoded frame of ``mp4`` (ffmpeg's framemd5)."""
    import imageio_ffmpeg

    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(mp4), "-f",
                          "framemd5", "-"], check=True, capture_output=True, text=True).stdout
    return [line.rsplit(",", 1)[1].strip() for line in out.splitlines()
            if line and not line.startswith("#")]


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--baseline", default=BASELINE_REV, metavar="REV")
    ap.add_argument("--seconds", type=float, default=20.0,
                    help="synthetic scene length [s] (default 20)")
    ap.add_argument("--width", type=int, default=1280, help="frame width [px] (default 1280)")
    ap.add_argument("--repeat", type=int, default=1, metavar="N",
                    help="best of N end-to-end runs per tree and view (default 1)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args.seconds, args.width)
        return 0
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp_:
        tmp = Path(tmp_)
        (tmp / "base").mkdir()
        trees = {"before": extract(args.baseline, (tmp / "base").resolve()), "after": ROOT}
        print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start "
              f"(other processes share the cores: wall-clock figures move with them)")
        print(f"before = {args.baseline} (git archive), after = this tree; synthetic scene "
              f"{args.seconds:g} s at {FPS:g} fps ({int(round(args.seconds * FPS))} frames)\n")
        res = {label: measure_tree(tree, args.seconds, args.width)
               for label, tree in trees.items()}
        print(f"{'render (synthetic scene)':34s} {'':6s} {'frames/s':>8s} {'x real':>7s} "
              f"{'py ms/f':>8s} {'ffmpeg ms/f':>11s} {'x real idle':>11s}")
        for view in ("full", "zone"):
            w, h = res["after"][view]["size"]
            for kind, label in (("encode", "render + encode"), ("render", "render only")):
                for tree in ("before", "after"):
                    r = res[tree][view][kind]
                    print(f"{f'{view} {w}x{h}, {label}':34s} {tree:6s} {r['fps']:8.1f} "
                          f"{r['fps'] / FPS:7.2f} {r['cpu_ms']:8.2f} {r['ffmpeg_ms']:11.2f} "
                          f"{idle_fps(r) / FPS:11.2f}")
            b, a = res["before"][view], res["after"][view]
            hb, ha = b["render"]["hashes"], a["render"]["hashes"]
            diff = sum(x != y for x, y in zip(hb, ha, strict=True))
            print(f"  {view}: render + encode {a['encode']['fps'] / b['encode']['fps']:.2f}x the "
                  f"frames/s, drawing CPU {b['encode']['cpu_ms'] / a['encode']['cpu_ms']:.2f}x "
                  f"less; renderer set-up {b['setup_s']:.2f} s -> {a['setup_s']:.2f} s; frames "
                  f"{'identical' if diff == 0 else f'DIFFER in {diff}'} ({len(ha)} compared)")
        print(f"\n{'run --scene finland (24 s of play)':34s} {'':6s} {'wall s':>8s} {'x real':>7s} "
              f"{'cpu s':>8s}  (best of {args.repeat}; the whole process, ffmpeg included)")
        for label, tree in trees.items():  # untimed: the bytecode and numba's cache written
            (tmp / label).mkdir(exist_ok=True)
            run_finland(tree, tmp / label / "warm.mp4", "full")
        for view in ("full", "zone"):
            best = best_in_turns(
                {label: functools.partial(run_finland, tree,
                                          tmp / label / f"finland_{view}.mp4", view)
                 for label, tree in trees.items()}, args.repeat)
            for label in trees:
                t = best[label]
                print(f"{f'{view} view, with video':34s} {label:6s} {t.wall:8.2f} "
                      f"{FINLAND_PLAY / t.wall:7.2f} {t.cpu:8.2f}")
            b, a = (tmp / "before" / f"finland_{view}", tmp / "after" / f"finland_{view}")
            print(f"  {view}: {best['before'].wall / best['after'].wall:.2f}x faster wall, "
                  f"{best['before'].cpu / best['after'].cpu:.2f}x less CPU; trace "
                  f"{same(b.with_suffix('.trace.csv'), a.with_suffix('.trace.csv'))}, MP4 "
                  f"{same(b.with_suffix('.mp4'), a.with_suffix('.mp4'))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
