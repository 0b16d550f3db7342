"""Benchmark: whole ``python -m rink_sim run`` processes, this tree against a baseline revision.

The baseline is the code as it was before this round of speed work (``--baseline REV``, default
:data:`BASELINE_REV`, main at 31ce106; ``--baseline 71dc447`` is the code before any of issue
12), extracted with ``git archive`` into a temporary folder; both trees run the very same
commands as separate processes, interleaved, on the same machine in the same run, with
``PYTHONPATH`` pointing at one tree or the other. Wall seconds and CPU seconds (user + system
of the process and its children, ffmpeg included) are both shown, because the machine is shared
and CPU time moves less with other people's jobs.
Every time is the whole process: interpreter start-up and imports included. Each tree first
runs the long scene once, untimed, as a user's first run would: Python writes the bytecode of
every module (``PYTHONDONTWRITEBYTECODE`` is unset for the runs) and numba compiles its cached
kernels, so the timed runs are the ones a user makes every day after that.

Cases (issue 12):

* ``finland headless``: ``run --scene finland --no-video`` with metrics (24 s of play);
* ``long headless``: a long real power play (default ``2022-02-12 Switzerland at ROC P3 PP3``,
  ~176 s of play), ``run --no-video`` with metrics: goal >= 50x real time;
* ``long no metrics``: the same with ``--no-metrics``; the metrics' share of a run is
  ``1 - t(no metrics) / t(with metrics)``: goal <= 10 %;
* ``finland video``: ``run --scene finland`` end to end (MP4, trace, metrics): goal >= 4x
  (``--no-video-case`` skips it);
* ``scaling``: both trees, the long scene cut to three lengths (``--duration``), headless with
  metrics: the CPU milliseconds per simulated frame should stay flat (cost linear in frames).

Each figure is the best of ``--repeat`` runs, the two trees taking turns run by run.

Every case also compares what both trees wrote, byte for byte: the trace, and the metrics
(``.metrics.json`` without its ``trace`` path, ``.metrics.csv``, ``.deviation.csv``) and the
printed metrics table: the speed work must not change a single number.

Run: ``.venv/bin/python benchmarks/bench_run.py [--repeat 1] [--scene SCENE.json]`` (a few
minutes on 2 cores; the long scene is imported from ``--bdc`` when ``--scene`` is not given).
"""

from __future__ import annotations

import argparse
import filecmp
import functools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from whole import ROOT, Timing, best_in_turns, extract, run_cli  # noqa: E402

BASELINE_REV = "31ce106"
"""main before the second round of speed work (issue 12); 71dc447 is before the first."""
LONG_PP = Path("/work/shared/data/bdc2022/2022-02-12 Switzerland at ROC/"
               "2022-02-12 Switzerland at ROC P3 PP3.csv")


def best_pair(trees: tuple[Path, Path], args: tuple[list[str], list[str]], repeat: int,
              stdouts: tuple[Path | None, Path | None] = (None, None)) -> tuple[Timing, Timing]:
    """The best of ``repeat`` runs of each tree, the two trees taking turns (before, after,
    before, ...), so that a slow spell of a shared machine slows both alike."""
    best = best_in_turns({label: functools.partial(run_cli, trees[i], args[i], stdouts[i])
                          for i, label in enumerate(("before", "after"))}, repeat)
    return best["before"], best["after"]


def same_outputs(a: Path, b: Path) -> bool:
    """Did two runs' folders get the same trace, metrics and printed metrics table?"""
    for name in ("t.trace.csv", "t.metrics.csv", "t.deviation.csv"):
        if (a / name).exists() != (b / name).exists():
            return False
        if (a / name).exists() and not filecmp.cmp(a / name, b / name, shallow=False):
            return False
    if (a / "t.metrics.json").exists() != (b / "t.metrics.json").exists():
        return False
    if (a / "t.metrics.json").exists():
        ja, jb = (json.loads((d / "t.metrics.json").read_text()) for d in (a, b))
        ja.pop("trace", None)
        jb.pop("trace", None)
        if ja != jb:
            return False
    return _table(a / "stdout.txt") == _table(b / "stdout.txt")


def _table(path: Path) -> list[str]:
    """The printed output without the wall-time line and the file paths."""
    lines = path.read_text().splitlines()
    return [line for line in lines if not line.startswith("simulated ")
            and not line.startswith(("  trace    ", "  video    ", "  metrics  "))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default=BASELINE_REV, metavar="REV")
    ap.add_argument("--repeat", type=int, default=1, metavar="N")
    ap.add_argument("--scene", type=Path, default=None, help="the long scene .json")
    ap.add_argument("--bdc", type=Path, default=LONG_PP, help="its tracking CSV (imported)")
    ap.add_argument("--no-video-case", action="store_true", help="skip the finland video case")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_run_") as tmp_:
        tmp = Path(tmp_)
        (tmp / "base").mkdir()
        base = extract(args.baseline, (tmp / "base").resolve())
        scene = args.scene
        if scene is None:
            if not args.bdc.is_file():
                print(f"no long scene: {args.bdc} is missing; pass --scene", file=sys.stderr)
                return 2
            scene = tmp / "long.json"
            subprocess.run([sys.executable, "-m", "rink_sim", "import-bdc", str(args.bdc), "-o",
                            str(scene)], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                           check=True, stdout=subprocess.DEVNULL)
        scene = scene.resolve()
        play, fps = _duration(scene)
        fin_play, _ = _duration(Path("finland"))
        print(f"load average {os.getloadavg()[0]:.1f}; baseline {args.baseline}; "
              f"long scene {scene.name} ({play:.1f} s of play); best of {args.repeat}")
        head = ["run", "--no-video", "-q"]
        for tree in (base, ROOT):  # untimed: bytecode and numba's caches, as after a first run
            run_cli(tree, [*head, "--scene", str(scene), "--trace",
                           str(tmp / "warm.trace.csv")])
        cases = [
            ("finland headless", fin_play, [*head, "--scene", "finland"]),
            ("long headless", play, [*head, "--scene", str(scene)]),
            ("long no metrics", play, [*head, "--scene", str(scene), "--no-metrics"]),
        ]
        if not args.no_video_case:
            cases.append(("finland video", fin_play, ["run", "--scene", "finland", "-q"]))
        print(f"\n{'case':<18}{'before wall':>12}{'after wall':>11}{'speed-up':>9}"
              f"{'before x rt':>12}{'after x rt':>11}{'before cpu':>11}{'after cpu':>10}"
              f"{'cpu x':>7}  outputs")
        results: dict[str, tuple[Timing, Timing]] = {}
        for name, seconds, cmd in cases:
            cmds, stdouts = [], []
            for label in ("before", "after"):
                out = tmp / label / name.replace(" ", "_")
                out.mkdir(parents=True, exist_ok=True)
                extra = ["--trace", str(out / "t.trace.csv")]
                if "video" in name:
                    extra += ["--out", str(out / "v.mp4")]
                cmds.append(cmd + extra)
                stdouts.append(out / "stdout.txt")
            got = best_pair((base, ROOT), (cmds[0], cmds[1]), args.repeat,
                            (stdouts[0], stdouts[1]))
            same = same_outputs(tmp / "before" / name.replace(" ", "_"),
                                tmp / "after" / name.replace(" ", "_"))
            b, a = got
            results[name] = (b, a)
            print(f"{name:<18}{b.wall:>11.2f}s{a.wall:>10.2f}s{b.wall / a.wall:>8.1f}x"
                  f"{seconds / b.wall:>11.1f}x{seconds / a.wall:>10.1f}x{b.cpu:>10.2f}s"
                  f"{a.cpu:>9.2f}s{b.cpu / a.cpu:>6.1f}x  {'identical' if same else 'DIFFER'}")
        print("\nreal-time factor on CPU seconds (play / cpu; what the wall figure would be on an "
              "idle machine):")
        for name, seconds, _ in cases:
            b, a = results[name]
            print(f"  {name:<18} before {seconds / b.cpu:6.1f}x   after {seconds / a.cpu:6.1f}x")
        print("\nmetrics' share of the long headless run (1 - no-metrics / with metrics):")
        for i, label in enumerate(("before", "after")):
            w = results["long headless"][i]
            n = results["long no metrics"][i]
            print(f"  {label:<7} wall {1 - n.wall / w.wall:6.1%}   cpu {1 - n.cpu / w.cpu:6.1%}")
        print("\ncost against frames (long scene headless with metrics; ms/frame: CPU per frame; "
              "marginal: CPU per frame beyond the shortest run, start-up excluded):")
        print(f"  {'play [s]':>9}{'frames':>8}{'before wall':>12}{'before cpu':>11}"
              f"{'ms/frame':>9}{'marginal':>9}{'after wall':>11}{'after cpu':>10}{'ms/frame':>9}"
              f"{'marginal':>9}{'after x rt':>11}")
        first: list[tuple[int, Timing]] = []
        for dur in (play / 4, play / 2, play):
            frames = int(round(dur * fps)) + 1
            scale = [*head, "--scene", str(scene), "--duration", f"{dur:.3f}",
                     "--trace", str(tmp / "scale.trace.csv")]
            row = list(best_pair((base, ROOT), (scale, scale), args.repeat))
            if not first:
                first = [(frames, row[0]), (frames, row[1])]
            marg = ["" if f0 == frames else f"{1000 * (t.cpu - t0.cpu) / (frames - f0):.3f}"
                    for (f0, t0), t in zip(first, row, strict=True)]
            b, a = row
            print(f"  {dur:>9.1f}{frames:>8}{b.wall:>11.2f}s{b.cpu:>10.2f}s"
                  f"{1000 * b.cpu / frames:>9.3f}{marg[0]:>9}{a.wall:>10.2f}s{a.cpu:>9.2f}s"
                  f"{1000 * a.cpu / frames:>9.3f}{marg[1]:>9}{dur / a.wall:>10.1f}x")
    return 0


def _duration(scene: Path) -> tuple[float, float]:
    """The scene's length [s] and frame rate (loaded by this tree)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", "import sys; from rink_sim.sim.scene import "
                          "load_scene; s = load_scene(sys.argv[1]); print(s.duration, s.fps)",
                          str(scene)],
                         env=env, check=True, capture_output=True, text=True).stdout
    play, fps = out.split()
    return float(play), float(fps)


if __name__ == "__main__":
    raise SystemExit(main())
