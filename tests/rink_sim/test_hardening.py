"""Hardening beyond the table: real signals from outside, Ctrl-C while Python is still importing,
a sweep's worker processes, the ffmpeg start, built-in names not shadowed, guards that never
raise, and ``--debug``.

The subprocess tests run ``python -m rink_sim`` exactly as a user does and wait for the run to be
writing (its temporary file appears) before they send the signal, so they do not depend on timing.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from scene_fixtures import tiny_scene

from rink_sim import atomic, cli
from rink_sim.errors import OutputError, RinkSimError
from rink_sim.guards import check_input_file, is_file, stat_or_none

ROOT = Path(__file__).resolve().parents[2]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")


CONSOLE = [sys.executable, "-c", "from rink_sim.__main__ import console; console()"]
"""What the installed ``rink-sim`` script runs (its entry point, checked below)."""


def _start(argv: list[str], cwd: Path,
           launcher: tuple[str, ...] = (sys.executable, "-m", "rink_sim")
           ) -> subprocess.Popen[str]:
    return subprocess.Popen([*launcher, *argv], cwd=cwd, env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _wait_for_python(proc: subprocess.Popen[str]) -> None:
    """Wait until the child has spent the CPU time of a bare interpreter start-up (about 10 ms
    here), so that a loaded machine does not move the signal into CPython's own start-up."""
    import psutil  # a dependency of dask.distributed

    child = psutil.Process(proc.pid)
    end = time.monotonic() + 30
    while sum(child.cpu_times()[:2]) < 0.012 and time.monotonic() < end:
        assert proc.poll() is None, proc.communicate()[1]
        time.sleep(0.002)


def _wait_for(cond: Any, proc: subprocess.Popen[str], limit: float = 60.0) -> None:
    end = time.monotonic() + limit
    while not cond():
        assert proc.poll() is None, f"the command ended first: {proc.communicate()[1]}"
        assert time.monotonic() < end, "the command never started writing"
        time.sleep(0.02)


def _long_scene(tmp: Path, seconds: float = 20.0) -> Path:
    """A scene long enough that a run is still going when the signal comes."""
    fps, n = 10, int(seconds * 10) + 1
    t = [k / fps for k in range(n)]
    d = tiny_scene(n_frames=n, puck_holder=["A1"] * n, attackers=[
        {"id": "A1", "t": t, "x": [20.0 + 5 * ((k // 50) % 2) for k in range(n)],
         "y": [10.0] * n},
        {"id": "A2", "t": t, "x": [12.0] * n, "y": [20.0 - 0.01 * k for k in range(n)]}])
    p = tmp / "long.json"
    p.write_text(json.dumps(d), encoding="utf-8")
    return p


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("sig, code, video", [(signal.SIGTERM, 143, False),
                                              (signal.SIGHUP, 129, True),
                                              (signal.SIGINT, 130, True)])
def test_a_signal_from_outside_keeps_nothing(tmp_path: Path, sig: int, code: int,
                                             video: bool) -> None:
    out = tmp_path / "out"
    out.mkdir()
    argv = ["run", "--scene", str(_long_scene(tmp_path)), "-q", "--trace",
            str(out / "r.trace.csv"), *(["--out", str(out / "r.mp4")] if video else
                                        ["--no-video"])]
    proc = _start(argv, tmp_path)
    _wait_for(lambda: any(p.name.endswith((".tmp", ".tmp.mp4")) for p in out.iterdir()), proc)
    os.killpg(proc.pid, sig) if sig == signal.SIGINT else proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "no partial output was kept" in _one_line(err)
    assert list(out.iterdir()) == []


def test_the_console_script_enters_where_python_m_does() -> None:
    from importlib.metadata import entry_points

    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "rink-sim"]
    assert script.value == "rink_sim.__main__:console"


def test_ctrl_c_through_the_console_script_keeps_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    proc = _start(["run", "--scene", str(_long_scene(tmp_path)), "-q", "--out", str(out / "r.mp4"),
                   "--trace", str(out / "r.trace.csv")], tmp_path, launcher=tuple(CONSOLE))
    _wait_for(lambda: any(p.name.endswith((".tmp", ".tmp.mp4")) for p in out.iterdir()), proc)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert _one_line(err) == "rink_sim: interrupted; no partial output was kept"
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("delay", [0.1, 0.3, 0.5])
def test_ctrl_c_in_the_first_half_second_is_one_line(tmp_path: Path, delay: float) -> None:
    proc = _start(["run", "--scene", "finland", "--no-video", "-q", "--trace",
                   str(tmp_path / "f.trace.csv")], tmp_path)
    _wait_for_python(proc)  # the interpreter's own start-up is not ours: time from its end
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert _one_line(err) == "rink_sim: interrupted; no partial output was kept"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_in_a_parallel_sweep_stops_the_workers_and_keeps_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    import psutil  # a dependency of dask.distributed

    scratch = tmp_path / "scratch"  # each run works in a temporary folder of its worker
    scratch.mkdir()
    argv = ["sweep", "--scene", str(_long_scene(tmp_path, 30.0)), "--p", "1", "2", "3",
            "--jobs", "2", "--out", str(out), "-q"]
    proc = subprocess.Popen([sys.executable, "-m", "rink_sim", *argv], cwd=tmp_path,
                            env={**_env(), "TMPDIR": str(scratch)}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    parent = psutil.Process(proc.pid)
    _wait_for(lambda: any(p.name.startswith("rink_sim_task_") for p in scratch.iterdir()), proc)
    workers = parent.children(recursive=True)
    os.killpg(proc.pid, signal.SIGINT)  # the terminal sends it to the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in _one_line(err)
    assert list(out.iterdir()) == []
    _, alive = psutil.wait_procs(workers, timeout=20)
    assert not alive, f"workers still running: {alive}"


def test_a_folder_named_like_a_builtin_does_not_hide_it(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "finland").mkdir()
    trace = tmp_path / "f.trace.csv"
    assert cli.main(["run", "--scene", "finland", "--duration", "0.2", "--no-video",
                     "--no-metrics", "-q", "--trace", str(trace)]) == 0
    assert is_file(trace)


def test_the_scene_is_unchanged_when_the_trace_names_it(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps(tiny_scene()), encoding="utf-8")
    before = scene.read_bytes()
    assert cli.main(["run", "--scene", str(scene), "--no-video", "-q", "--trace",
                     str(scene)]) == 2
    assert scene.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]


def test_hard_links_count_as_the_same_file(tmp_path: Path) -> None:
    from rink_sim.cli.guards import check_outputs

    a = tmp_path / "a.csv"
    a.write_text("x")
    os.link(a, tmp_path / "b.csv")
    with pytest.raises(RinkSimError, match="same file as the input"):
        check_outputs([("the input", a)], [("trace", tmp_path / "b.csv")])


def test_devices_are_never_outputs() -> None:
    # check_output_path only looks; it never opens the path, so /dev/null is safe to ask about
    with pytest.raises(OutputError, match="character device"):
        atomic.check_output_path("/dev/null", "trace")


def test_guards_answer_instead_of_raising(tmp_path: Path) -> None:
    long = tmp_path / ("x" * 300)
    assert stat_or_none(tmp_path / "missing", "scene") is None
    assert not is_file(long) and not is_file(tmp_path / "a\x00b")
    with pytest.raises(RinkSimError, match="name too long"):
        stat_or_none(long, "scene")
    with pytest.raises(RinkSimError, match="NUL byte"):
        stat_or_none(tmp_path / "a\x00b", "scene")
    big = tmp_path / "big.csv"
    big.write_bytes(b"0" * 2048)
    with pytest.raises(RinkSimError, match="at most 0 MB"):
        check_input_file(big, "trace", 1024)


def test_debug_prints_the_traceback_and_the_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from rink_sim.sim import world

    def boom(self: Any, *a: Any, **k: Any) -> None:
        raise ZeroDivisionError("deep inside")

    monkeypatch.setattr(world.World, "step_frame", boom)
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps(tiny_scene()), encoding="utf-8")
    argv = ["run", "--scene", str(scene), "--no-video", "-q", "--trace",
            str(tmp_path / "r.trace.csv")]
    assert cli.main(["--debug", *argv]) == 70
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError: deep inside" in err
    assert err.strip().splitlines()[-1].startswith("rink_sim: internal error (ZeroDivisionError")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]


def test_ffmpeg_starts_on_the_calling_thread_without_fork(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """The deadlock's cause: imageio forked ffmpeg (preexec_fn) from the feeder thread on the first
    frame. The writer must start it in ``__enter__``, on this thread, with no preexec_fn (so
    CPython uses vfork/posix_spawn, which run no atfork handlers) and in its own process group."""
    import numpy as np

    from rink_sim.render import video

    calls: list[tuple[threading.Thread, dict[str, Any]]] = []
    real = subprocess.Popen

    def popen(*a: Any, **k: Any) -> Any:
        if k.get("stdin") == subprocess.PIPE:  # the encoder (not `ffmpeg -version`)
            calls.append((threading.current_thread(), k))
        return real(*a, **k)

    monkeypatch.setattr(video.subprocess, "Popen", popen)
    forks: list[int] = []
    os.register_at_fork(before=lambda: forks.append(1))  # runs only on a Python-level fork
    w = video.Mp4Writer(tmp_path / "v.mp4", 10, (64, 48))
    with w:
        assert len(calls) == 1, "ffmpeg must be running before the first frame"
        thread, kw = calls[0]
        assert thread is threading.current_thread()
        assert kw.get("preexec_fn") is None and kw.get("process_group") == 0
        assert kw.get("close_fds", True) is True
        for _ in range(3):
            w.append(np.zeros((48, 64, 3), np.uint8))
    assert forks == []
    assert (tmp_path / "v.mp4").stat().st_size > 0
