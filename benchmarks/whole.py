"""What the whole-process benchmarks (``bench_run.py``, ``bench_render.py``) share: a baseline
revision's files, a tree's environment, one timed ``rink_sim`` process and the best of runs taken
in turns."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Timing:
    wall: float
    cpu: float


def extract(rev: str, into: Path) -> Path:
    """The files of ``rev`` (``git archive``) under ``into``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def tree_env(tree: Path) -> dict[str, str]:
    """The environment of a run of ``tree`` (first on the path): bytecode cached, as after a
    user's first run."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def run_cli(tree: Path, args: list[str], stdout: Path | None = None) -> Timing:
    """One ``python -m rink_sim ARGS`` process of ``tree`` (its standard output into ``stdout``
    when given): its wall time and the CPU time of it and its children (ffmpeg, the drawing and
    metrics processes)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    with open(stdout or os.devnull, "w") as out:
        subprocess.run([sys.executable, "-m", "rink_sim", *args], env=tree_env(tree), check=True,
                       stdout=out, cwd=tree)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return Timing(wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))


def best_in_turns(runs: Mapping[str, Callable[[], Timing]], repeat: int) -> dict[str, Timing]:
    """The best wall and the best CPU of ``repeat`` runs of each, the runs taking turns (a, b,
    a, b, ...), so that a slow spell of a shared machine slows them alike."""
    got: dict[str, list[Timing]] = {k: [] for k in runs}
    for _ in range(repeat):
        for k, one in runs.items():
            got[k].append(one())
    return {k: Timing(min(t.wall for t in ts), min(t.cpu for t in ts)) for k, ts in got.items()}
