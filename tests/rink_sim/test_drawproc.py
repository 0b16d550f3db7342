"""The video drawn in a second process (rink_sim.render.drawproc, feed, drawworker).

The same bytes as drawing in one process; a child that fails or dies is a clear OutputError,
never a hang, and leaves no file; an interrupted run kills the child.
"""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import numpy as np
import pytest

from controllers.params import Params
from rink_sim import childenv
from rink_sim.errors import OutputError
from rink_sim.render import drawproc, drawspawn
from rink_sim.render.drawproc import DrawProcess
from rink_sim.render.feed import FeedClosed, FrameFeed, read_feed
from rink_sim.render.geometry import view_layout
from rink_sim.render.options import RenderOptions
from rink_sim.render.video import Mp4Writer
from rink_sim.runs.runner import RunOutputs, renderer_args, run_scene
from rink_sim.sim.scene import load_scene
from rink_sim.sim.simulation import Simulation

pytestmark = pytest.mark.skipif(not drawproc.supported(), reason="POSIX only")

SECONDS = 1.0


@pytest.fixture(scope="module")
def finland():
    return load_scene("finland")


@pytest.fixture(scope="module")
def frames(finland):
    return list(Simulation(finland, Params(), duration=0.3, keep_phi=True))


def test_feed_keeps_order_and_bytes_across_wraps():
    feed = FrameFeed(capacity=4096)  # ~5 payloads: the ring wraps dozens of times
    got: list[bytes] = []
    reader = threading.Thread(
        target=lambda: got.extend(read_feed(feed.ring_fd, feed.ctrl_r, feed.ack_w)))
    reader.start()
    rng = np.random.default_rng(3)
    sent = [rng.integers(0, 256, int(n), dtype=np.uint8).tobytes()
            for n in rng.integers(1, 1800, 300)]
    try:
        for payload in sent:
            feed.send_object(payload)
        feed.end()
        reader.join(20)
    finally:
        feed.close()
    assert not reader.is_alive()
    assert got == sent
    assert feed.sent == len(sent)


def test_feed_refuses_a_frame_larger_than_half_the_ring():
    feed = FrameFeed(capacity=4096)
    try:
        with pytest.raises(ValueError, match="3000 bytes; the drawing process takes 1 to 2048"):
            feed.send(b"x" * 3000)
    finally:
        feed.close()


def test_feed_sees_a_reader_that_has_gone():
    feed = FrameFeed(capacity=4096)
    try:
        feed.spawned()  # the reader's ends closed: as if the child had died
        with pytest.raises(FeedClosed):
            feed.send_object(b"frame")
    finally:
        feed.close()


@pytest.mark.parametrize("view", ["full", "zone"])
def test_same_bytes_as_drawing_in_one_process(tmp_path, finland, view):
    for mode in (False, True):
        d = tmp_path / str(mode)
        d.mkdir()
        run_scene(finland, RunOutputs(trace=d / "t.csv", video=d / "v.mp4",
                                      snapshot=d / "s.png", snapshot_t=0.5),
                  duration=SECONDS, progress=False, draw_process=mode,
                  render_options=RenderOptions(view=view))
    names = ["s.png", "t.csv", "t.meta.json", "v.mp4"]
    for mode in ("False", "True"):
        assert sorted(p.name for p in (tmp_path / mode).iterdir()) == names  # no temporaries
    for name in ("s.png", "t.csv", "v.mp4"):
        assert (tmp_path / "True" / name).read_bytes() == \
            (tmp_path / "False" / name).read_bytes(), name
    assert (tmp_path / "True" / "v.mp4").stat().st_size > 10_000


def test_a_child_started_early_draws_the_same_bytes(tmp_path, finland):
    """``run``'s early drawing process (started before the scene is read) makes the very files
    drawing in one process makes, and leaves nothing behind."""
    for early in (False, True):
        d = tmp_path / str(early)
        d.mkdir()
        with drawspawn.start_early(early) as child:
            assert (child is not None) == early
            run_scene(finland, RunOutputs(trace=d / "t.csv", video=d / "v.mp4"),
                      duration=SECONDS, progress=False, draw_process=early,
                      drawing_child=child)
            if child is not None:
                assert child.proc is None  # adopted: the run's DrawProcess owned it
    assert sorted(p.name for p in (tmp_path / "True").iterdir()) == \
        ["t.csv", "t.meta.json", "v.mp4"]
    for name in ("t.csv", "v.mp4"):
        assert (tmp_path / "True" / name).read_bytes() == \
            (tmp_path / "False" / name).read_bytes(), name


def test_an_early_child_nobody_takes_is_killed():
    with drawspawn.start_early(True) as child:
        assert child is not None and child.proc is not None
        proc = child.proc
        assert proc.poll() is None  # loading, or waiting for its set-up
    assert proc.returncode is not None  # reaped
    assert child.proc is None and child.feed is None


def test_an_early_child_that_died_is_one_clear_error_and_leaves_nothing(tmp_path, finland):
    with drawspawn.start_early(True) as child:
        assert child is not None and child.proc is not None
        child.proc.kill()
        child.proc.wait()
        with pytest.raises(OutputError, match=r"the drawing process died \(SIGKILL\)"):
            run_scene(finland, RunOutputs(trace=tmp_path / "t.csv", video=tmp_path / "v.mp4"),
                      duration=SECONDS, progress=False, drawing_child=child)
    assert list(tmp_path.iterdir()) == []


def test_a_run_that_fails_before_drawing_kills_its_early_child(tmp_path, capsys, monkeypatch):
    """A bad scene is found after the drawing process has started: exit status 2, the error,
    and no drawing process left running."""
    from rink_sim.cli.main import main

    started: list = []
    real = drawspawn.DrawChild.__init__

    def spy(self):
        real(self)
        started.append(self.proc)

    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    monkeypatch.setattr(drawspawn.DrawChild, "__init__", spy)
    code = main(["run", "--scene", str(bad), "--out", str(tmp_path / "v.mp4"), "-q"])
    assert code == 2
    assert "bad.json" in capsys.readouterr().err
    assert len(started) == 1 and started[0].returncode is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]


def _writer(tmp_path: Path, scene) -> tuple[Mp4Writer, dict, tuple[int, int]]:
    args = renderer_args(scene, Params(), RenderOptions())
    layout = view_layout(scene.rink, "full", args["options"].width)
    size = (layout.width, layout.height)
    return Mp4Writer(tmp_path / "v.mp4", scene.fps, size), args, size


def test_a_failing_child_is_one_clear_error_and_leaves_nothing(tmp_path, finland, frames):
    writer, args, size = _writer(tmp_path, finland)
    with pytest.raises(OutputError) as err:
        with writer, DrawProcess(writer, args, size, finland.fps) as dp:
            for fr in frames[:3]:
                dp.send(fr)
            dp.send("not a frame")  # the child's renderer raises on it
            dp.finish()
    msg = str(err.value)
    assert "v.mp4" in msg and "the drawing process failed" in msg and "exit status 1" in msg
    assert "AttributeError" in msg and "\n" not in msg
    assert list(tmp_path.iterdir()) == []


def test_a_failing_child_is_the_cause_even_when_ffmpeg_has_failed_first(tmp_path, finland,
                                                                        frames, monkeypatch):
    # the child's error leaves a frame unfinished, so ffmpeg fails on it too, and may have
    # exited by the time the parent looks: the child's error is still the one reported
    writer, args, size = _writer(tmp_path, finland)
    monkeypatch.setattr(writer, "ffmpeg_failed", lambda: "Invalid data found")
    with pytest.raises(OutputError) as err:
        with writer, DrawProcess(writer, args, size, finland.fps) as dp:
            dp.send(frames[0])
            dp.send("not a frame")
            dp.finish()
    assert "the drawing process failed" in str(err.value)
    assert "AttributeError" in str(err.value)


def test_ffmpeg_that_stopped_reading_is_the_cause_named(tmp_path, finland, frames):
    writer, args, size = _writer(tmp_path, finland)
    with pytest.raises(OutputError, match="ffmpeg failed after") as err:
        with writer, DrawProcess(writer, args, size, finland.fps) as dp:
            dp.send(frames[0])
            assert writer._proc is not None
            writer._proc.kill()  # the child's next write into ffmpeg's stdin fails
            writer._proc.wait()
            for fr in frames[1:]:
                dp.send(fr)
            dp.finish()
    assert "\n" not in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_a_killed_child_is_a_clear_error_not_a_hang(tmp_path, finland, frames):
    writer, args, size = _writer(tmp_path, finland)
    with pytest.raises(OutputError, match=r"the drawing process died \(SIGKILL\)"):
        with writer, DrawProcess(writer, args, size, finland.fps) as dp:
            dp.send(frames[0])
            assert dp._proc is not None
            os.kill(dp._proc.pid, signal.SIGKILL)
            dp._proc.wait()
            for fr in frames[1:]:
                dp.send(fr)  # the dead child's closed pipe is seen here or in finish()
            dp.finish()
    assert list(tmp_path.iterdir()) == []


def test_a_child_that_never_started_drawing_is_reported(tmp_path, finland, monkeypatch):
    writer, args, size = _writer(tmp_path, finland)
    with pytest.raises(OutputError, match="frames of .* ffmpeg expects"):
        with writer, DrawProcess(writer, args, (size[0] + 16, size[1]), finland.fps) as dp:
            dp.finish()
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_run_kills_the_child_and_keeps_nothing(tmp_path, finland, monkeypatch):
    seen: list[DrawProcess] = []
    enter = DrawProcess.__enter__

    def recording_enter(self):
        seen.append(self)
        return enter(self)

    monkeypatch.setattr(DrawProcess, "__enter__", recording_enter)

    def ctrl_c() -> list[Path]:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_scene(finland, RunOutputs(trace=tmp_path / "t.csv", video=tmp_path / "v.mp4"),
                  duration=SECONDS, progress=False, draw_process=True, meanwhile=ctrl_c)
    assert len(seen) == 1 and seen[0]._proc is None  # killed and waited for
    assert list(tmp_path.iterdir()) == []


def test_a_failure_while_the_video_finishes_keeps_the_run(tmp_path, finland):
    def broken_metrics() -> list[Path]:
        raise OutputError("metrics: no space left")

    with pytest.raises(OutputError, match="no space left"):
        run_scene(finland, RunOutputs(trace=tmp_path / "t.csv", video=tmp_path / "v.mp4"),
                  duration=SECONDS, progress=False, draw_process=True,
                  meanwhile=broken_metrics)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.meta.json", "v.mp4"]


def test_cli_run_whose_drawing_process_dies_exits_2_with_one_line(tmp_path, monkeypatch,
                                                                   capsys):
    from rink_sim.cli.main import main

    send = DrawProcess.send
    calls = []

    def send_then_kill(self, obj):
        calls.append(obj)
        if len(calls) == 6:  # the set-up and four frames drawn: the child dies
            assert self._proc is not None
            os.kill(self._proc.pid, signal.SIGKILL)
            self._proc.wait()
        send(self, obj)

    monkeypatch.setattr(DrawProcess, "send", send_then_kill)
    out = tmp_path / "out"
    out.mkdir()
    code = main(["run", "--scene", "finland", "--duration", str(SECONDS), "-q",
                 "--out", str(out / "run.mp4"), "--snapshot", "0.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "run.mp4" in err[0] and "drawing process died (SIGKILL)" in err[0]
    assert list(out.iterdir()) == []


def test_a_headless_run_imports_no_drawing_code(tmp_path):
    # (the frames' shared-memory feed, stdlib only, carries frames to the metrics process)
    import subprocess
    import sys

    code = ("import sys\nfrom rink_sim.cli.main import main\n"
            f"main(['run', '--scene', 'finland', '--no-video', '--duration', '0.3', '-q', "
            f"'--trace', {str(tmp_path / 't.csv')!r}])\n"
            "print(sorted(m for m in sys.modules if m.startswith(('rink_sim.render', 'PIL'))\n"
            "             and m not in ('rink_sim.render', 'rink_sim.render.feed')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=dict(os.environ, PYTHONPATH=str(childenv.ROOT)),
                         cwd=tmp_path).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_cli_one_process_draws_in_this_process(tmp_path, monkeypatch):
    """``run --one-process`` never starts the drawing process, and writes the MP4 all the same."""
    from rink_sim.cli.main import main

    def no_child(self):
        raise AssertionError("--one-process started the drawing process")

    monkeypatch.setattr(DrawProcess, "__enter__", no_child)
    out = tmp_path / "run.mp4"
    assert main(["run", "--scene", "finland", "--duration", "0.3", "-q", "--no-metrics",
                 "--one-process", "--out", str(out)]) == 0
    assert out.stat().st_size > 0


class _Recorder:
    """A FramePipe stand-in: records what it was given; fails at frame ``fail_at``."""

    def __init__(self, fail_at: int | None = None) -> None:
        self.got: list[object] = []
        self.flushed = False
        self.fail_at = fail_at

    def write_image(self, image: object) -> None:
        if self.fail_at is not None and len(self.got) == self.fail_at:
            raise BrokenPipeError(32, "Broken pipe")
        self.got.append(image)

    def flush(self) -> None:
        self.flushed = True


def test_the_frame_writer_thread_writes_every_frame_in_order():
    from rink_sim.render.drawworker import FrameWriter

    pipe = _Recorder()
    writer = FrameWriter(pipe)
    writer.start()
    for k in range(50):
        writer.put(k, f"image {k}")
    writer.finish()
    assert pipe.got == [f"image {k}" for k in range(50)] and pipe.flushed
    assert not writer.is_alive()


def test_the_frame_writer_thread_says_ffmpeg_stopped_and_at_which_frame():
    from rink_sim.render.drawworker import FFMPEG_STOPPED, FrameWriter

    writer = FrameWriter(_Recorder(fail_at=7))
    writer.start()
    with pytest.raises(OSError, match=rf"^{FFMPEG_STOPPED} at frame 7 \(Broken pipe\)"):
        for k in range(100):  # the failure shows on a later put, or on finish
            writer.put(k, k)
        writer.finish()
    with pytest.raises(OSError, match=FFMPEG_STOPPED):
        writer.finish()  # and again: it is never lost
