"""The metrics process (rink_sim.runs.metricproc) changes no number and never breaks a run.

* :func:`numbers_values` reads from a frame's trace numbers exactly what the trace file will
  hold (compared with the trace read back, -0.0, absent attackers and the puck holder
  included);
* ``run`` headless with the metrics process writes the very bytes ``--one-process`` writes
  (the trace, whose rows the child writes, metrics JSON but its trace path, metrics CSV,
  deviation CSV, the matched chart, the printed table), and those are what ``evaluate`` of the
  trace file gives afterwards;
* a child that cannot start, fails at once, is killed mid-run, fails writing the trace or says
  it wrote other than it did costs one warning, and the trace and the metrics are written by
  this process, the same bytes; Ctrl-C kills the child and leaves no file.
"""

from __future__ import annotations

import json
import logging
import os
import signal
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from real_data import REAL, require_real

from controllers.params import Params
from rink_sim.analysis import deviation as deviation_mod
from rink_sim.analysis import metrics as metrics_mod
from rink_sim.analysis.metrics import _frames, evaluate_trace
from rink_sim.analysis.metrics_io import format_table
from rink_sim.cli.main import main
from rink_sim.runs import metricproc
from rink_sim.runs.metricproc import MetricsProcess, numbers_values
from rink_sim.runs.runner import RunOutputs, run_scene
from rink_sim.sim.scene import load_scene
from rink_sim.sim.simulation import Simulation
from rink_sim.sim.trace import TraceWriter, read_trace, trace_from_frames
from rink_sim.sim.trace_rows import frame_numbers

pytestmark = pytest.mark.skipif(not metricproc.supported(), reason="POSIX only")

LONG_PP = "2022-02-12 Switzerland at ROC/2022-02-12 Switzerland at ROC P3 PP3.csv"


@pytest.fixture(autouse=True)
def short_runs_too(monkeypatch):
    """The suite's runs are short: let them start the metrics process all the same."""
    monkeypatch.setattr(metricproc, "MIN_FRAMES", 0)


def kill_child_at(monkeypatch, frame: int = 10) -> None:
    """SIGKILL the metrics process as frame ``frame``'s numbers are handed to it."""
    real_send = MetricsProcess.send_numbers

    def send(self, num, n):
        if num.frame == frame and self.pid is not None:
            os.kill(self.pid, signal.SIGKILL)
        return real_send(self, num, n)

    monkeypatch.setattr(MetricsProcess, "send_numbers", send)


def test_short_runs_stay_in_one_process(tmp_path, monkeypatch):
    monkeypatch.setattr(metricproc, "MIN_FRAMES", 100)

    def no_child(self):
        raise AssertionError("a 31-frame run started the metrics process")

    monkeypatch.setattr(MetricsProcess, "__enter__", no_child)
    assert main(["run", "--scene", "finland", "--no-video", "-q", "--duration", "1",
                 "--trace", str(tmp_path / "t.trace.csv")]) == 0
    assert (tmp_path / "t.metrics.json").exists()


def test_numbers_values_are_the_trace_numbers():
    scene = load_scene("finland")
    frames = list(Simulation(scene, duration=1.0))
    # an absent attacker, a -0.0 and a half-known attacker in one frame
    fr = frames[3]
    att, pos, cent = fr.att_pos.copy(), fr.def_pos.copy(), fr.command.cent.copy()
    att[1] = np.nan
    att[2, 0] = np.nan
    pos[0, 1] = -0.0
    cent[1, 0] = -0.0
    frames[3] = replace(fr, att_pos=att, def_pos=pos, command=replace(fr.command, cent=cent))
    ids = tuple(scene.attacker_ids)
    got = [(frame_numbers(f), len(f.defender_ids)) for f in frames]
    fr_ = _frames(trace_from_frames(frames), scene)
    for k, (num, n) in enumerate(got):
        holder, t, att, d, puck, cent = numbers_values(num, ids, n)
        assert num.frame == fr_.frames[k] and holder == fr_.holder[k]
        for a, b in ((t, fr_.t[k]), (att, fr_.att[k]), (d, fr_.defenders[k]),
                     (puck, fr_.puck[k]), (cent, fr_.cent[k])):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    assert fr_.holder.max() >= 0  # the holder was exercised


def run(tmp: Path, scene: str, *extra: str, capsys) -> dict[str, bytes]:
    tmp.mkdir()
    code = main(["run", "--scene", scene, "--no-video", "-q", "--trace", str(tmp / "t.trace.csv"),
                 *extra])
    assert code == 0
    out = capsys.readouterr().out
    files = {p.name: p.read_bytes() for p in sorted(tmp.iterdir())
             if "trace" not in p.name or p.name == "t.trace.csv"}
    doc = json.loads(files["t.metrics.json"])
    doc.pop("trace")
    files["t.metrics.json"] = json.dumps(doc, sort_keys=True).encode()
    files["stdout"] = "\n".join(line for line in out.splitlines() if not line.startswith(
        ("simulated ", "  trace", "  metrics"))).encode()
    return files


def same_as_one_process(tmp_path: Path, scene: str, capsys, duration: str = "2") -> None:
    two = run(tmp_path / "two", scene, "--duration", duration, capsys=capsys)
    one = run(tmp_path / "one", scene, "--duration", duration, "--one-process", capsys=capsys)
    assert two.keys() == one.keys()
    for name in two:
        assert two[name] == one[name], name
    m = evaluate_trace(tmp_path / "two" / "t.trace.csv", load_scene(scene))
    table = format_table(m).replace(f"metrics of {m.trace_path.name}", "")
    assert table.encode() in two["stdout"].replace(b"metrics of t.trace.csv", b"")


def test_same_bytes_as_one_process_finland(tmp_path, capsys):
    same_as_one_process(tmp_path, "finland", capsys)


def test_same_bytes_as_one_process_power_play(tmp_path, capsys):
    require_real()
    from rink_sim.data.bdc import import_bdc
    from rink_sim.sim.scene import save_scene

    path = tmp_path / "pp.json"
    save_scene(import_bdc(REAL / LONG_PP, start=30.0, end=34.0), path)
    same_as_one_process(tmp_path, str(path), capsys, duration="4")
    assert (tmp_path / "two" / "t.matched.png").exists()  # drawn by the child, same bytes


def test_the_metrics_process_did_the_grid_terms_and_the_trace(tmp_path, monkeypatch):
    """Not a silent fallback: the run's grid terms and the trace's rows come from the child."""
    got = {}
    real_finish = MetricsProcess.finish

    def finish(self):
        got["pre"] = pre = real_finish(self)
        return pre

    def no_evaluate(*args, **kwargs):
        raise AssertionError("the parent evaluated the trace")

    monkeypatch.setattr(MetricsProcess, "finish", finish)
    monkeypatch.setattr(metrics_mod, "evaluate", no_evaluate)
    monkeypatch.setattr(deviation_mod, "write_deviation", no_evaluate)

    def no_rows(*args, **kwargs):
        raise AssertionError("the parent wrote trace rows")

    monkeypatch.setattr(TraceWriter, "write_numbers", no_rows)
    monkeypatch.setattr(metricproc, "BATCH", 8)  # 31 frames: three batches and a remainder
    assert main(["run", "--scene", "finland", "--no-video", "-q", "--duration", "1",
                 "--trace", str(tmp_path / "t.trace.csv")]) == 0
    rows = read_trace(tmp_path / "t.trace.csv").columns["frame"]
    assert len(rows) == 31 * 10 and np.array_equal(np.unique(rows), np.arange(31))  # 5 + 5 a frame
    pre = got["pre"]
    assert pre is not None and len(pre.grid.frames) == 31
    assert np.array_equal(pre.per_frame["frame"], np.arange(31.0))
    assert pre.csv_rows.count("\n") == 31 and pre.deviation is None


@pytest.mark.parametrize("how", ["no start", "fails at once", "killed mid-run",
                                 "killed between batches", "fails at the end",
                                 "trace not writable", "trace miscounted", "trace short"])
def test_a_failing_child_falls_back(tmp_path, capsys, caplog, monkeypatch, how):
    if how == "no start":
        def refuse(*args, **kwargs):
            raise OSError("no processes left")

        monkeypatch.setattr(metricproc.subprocess, "Popen", refuse)
    elif how == "fails at once":
        monkeypatch.setattr(MetricsProcess, "WORKER", "rink_sim.no_such_module")
    elif how == "fails at the end":  # an answer for other frames: not used
        real_send = MetricsProcess.send_numbers

        def send(self, num, n):
            ok = real_send(self, num, n)
            if num.frame == 3:
                self._sent.append(-1)
            return ok

        monkeypatch.setattr(MetricsProcess, "send_numbers", send)
    elif how == "trace not writable":  # the child cannot open the file it is told to append to
        real_write = MetricsProcess.write_trace
        monkeypatch.setattr(MetricsProcess, "write_trace",
                            lambda self, tmp, ids: real_write(self, tmp_path / "gone", ids))
    elif how in ("trace miscounted", "trace short"):  # it says it wrote other than the file holds
        real_end = MetricsProcess.end

        def end(self):
            done = real_end(self)
            if done is None:
                return None
            if how == "trace short":
                return metricproc.TraceDone(done.frames, done.size - 1)
            return metricproc.TraceDone(done.frames - 1, done.size)

        monkeypatch.setattr(MetricsProcess, "end", end)
    else:
        if how == "killed between batches":
            monkeypatch.setattr(metricproc, "BATCH", 4)
        kill_child_at(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="rink_sim.runs.metricproc"):
        two = run(tmp_path / "two", "finland", "--duration", "1", capsys=capsys)
    warned = [r.getMessage() for r in caplog.records if r.name == "rink_sim.runs.metricproc"]
    assert len(warned) == 1 and "computing the metrics in this process" in warned[0]
    one = run(tmp_path / "one", "finland", "--duration", "1", "--one-process", capsys=capsys)
    assert two == one
    assert not (tmp_path / "gone").exists()


@pytest.mark.parametrize("child_trace", [False, True], ids=["trace here", "trace in the child"])
def test_ctrl_c_kills_the_child(tmp_path, child_trace):
    scene = load_scene("finland")
    pids = []

    def observe(fr):
        if not child_trace:
            mp.send(fr)
        if fr.frame == 5:
            pids.append(mp.pid)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), MetricsProcess(scene, Params()) as mp:
        run_scene(scene, RunOutputs(trace=tmp_path / "t.trace.csv"), duration=1.0,
                  progress=False, observe=observe,
                  trace_writer=mp.trace_writer if child_trace else None)
    assert pids and pids[0] is not None
    with pytest.raises(ChildProcessError):  # reaped: not running, not a zombie
        os.waitpid(pids[0], os.WNOHANG)
    assert list(tmp_path.iterdir()) == []


def test_a_failing_child_trace_leaves_no_file(tmp_path, monkeypatch):
    """The child fails mid-run and this process, writing the rows again, finds the disk full:
    the run fails and leaves neither the trace nor its temporary file."""
    from rink_sim.errors import OutputError

    scene = load_scene("finland")

    def full(self, *args, **kwargs):
        raise OutputError("trace 't.trace.csv': the disk is full")

    kill_child_at(monkeypatch)
    monkeypatch.setattr(TraceWriter, "write_numbers", full)
    with pytest.raises(OutputError), MetricsProcess(scene, Params()) as mp:
        run_scene(scene, RunOutputs(trace=tmp_path / "t.trace.csv"), duration=1.0,
                  progress=False, trace_writer=mp.trace_writer)
    assert list(tmp_path.iterdir()) == []


def test_answers_for_other_frames_are_not_used(tmp_path):
    scene = load_scene("finland")
    with MetricsProcess(scene, Params()) as mp:
        frames = list(Simulation(scene, duration=0.5))
        for fr in frames[:-1]:  # one frame short of the trace
            mp.send(fr)
        pre = mp.finish()
        assert mp.chart() is None  # finland has no real defenders
    meta = {"params": Params().to_dict()}
    every = np.array([fr.frame for fr in frames])
    assert pre is not None
    assert metricproc.metrics_for(pre, every, tmp_path / "t.csv", scene, meta) is None
    m = metricproc.metrics_for(pre, every[:-1], tmp_path / "t.csv", scene, meta)
    assert m is not None and np.array_equal(m.per_frame["frame"], every[:-1])
    other = {"params": Params(p=5.0).to_dict()}
    assert metricproc.metrics_for(pre, every[:-1], tmp_path / "t.csv", scene, other) is None


def test_a_failed_write_leaves_no_metrics_file(tmp_path, monkeypatch):
    """The child's answer is written all or nothing: the deviation CSV (written first) goes
    when the metrics files cannot be written (``write_answer`` removes it, and the command's
    scope discards what it wrote)."""
    require_real()
    from rink_sim.analysis import metrics_io
    from rink_sim.data.bdc import import_bdc
    from rink_sim.errors import OutputError
    from rink_sim.sim.scene import save_scene

    path = tmp_path / "pp.json"
    save_scene(import_bdc(REAL / LONG_PP, start=30.0, end=31.0), path)
    used = []

    def full_disk(*args, **kwargs):
        used.append(args[3] if len(args) > 3 else kwargs.get("csv_rows"))
        raise OutputError("metrics 'x': the disk is full")

    monkeypatch.setattr(metrics_io, "write_metrics", full_disk)
    out = tmp_path / "out"
    out.mkdir()
    assert main(["run", "--scene", str(path), "--no-video", "-q",
                 "--trace", str(out / "t.trace.csv")]) != 0
    assert used and used[0] is not None  # the child's answer was being written
    assert sorted(p.name for p in out.iterdir() if "trace" not in p.name) == []


def test_blas_threads_limits_the_blas_inside_the_block_only():
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from rink_sim.runs.metricproc import blas_threads

    def counts() -> list[int]:
        return [i["num_threads"] for i in threadpoolctl.threadpool_info()
                if i["user_api"] == "blas"]

    before = counts()
    assert before, "numpy's BLAS is loaded"
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        outer = counts()
        with blas_threads(1):
            assert counts() == [1] * len(outer)
        assert counts() == outer
    assert counts() == before


def test_the_child_writes_ids_that_need_quoting_as_the_csv_module_does(tmp_path):
    """An id with a comma or a quote takes the csv module's writer, in the child as here."""
    scene = load_scene("finland")
    ids = list(scene.attacker_ids)
    ids[0], ids[1] = 'A,"1"', "A\u00e92"
    rename = dict(zip(scene.attacker_ids, ids, strict=True))
    scene = replace(scene, attacker_ids=tuple(ids),
                    puck_holder=[None if h is None else rename[h] for h in scene.puck_holder])
    frames = list(Simulation(scene, duration=0.5))
    with TraceWriter(tmp_path / "here.trace.csv") as w:
        for fr in frames:
            w.write(fr)
    with MetricsProcess(scene, Params()) as mp:
        trace = mp.trace_writer(tmp_path / "child.trace.csv")
        with trace:
            for fr in frames:
                trace.write(fr)
            assert trace.delegated
        assert trace.delegated and mp.failed is None  # the child wrote them, and said so
    assert (tmp_path / "child.trace.csv").read_bytes() == (tmp_path / "here.trace.csv").read_bytes()
    assert b'"A,""1"""' in (tmp_path / "here.trace.csv").read_bytes()


def test_frames_of_other_players_are_written_here(tmp_path, caplog):
    scene = load_scene("finland")
    frames = list(Simulation(scene, duration=0.3))
    other = replace(frames[-1], defender_ids=tuple(f"X{i}" for i in range(5)))
    with TraceWriter(tmp_path / "here.trace.csv") as w:
        for fr in [*frames, other]:
            w.write(fr)
    with caplog.at_level(logging.WARNING, logger="rink_sim.runs.metricproc"), \
            MetricsProcess(scene, Params()) as mp:
        with mp.trace_writer(tmp_path / "child.trace.csv") as trace:
            for fr in [*frames, other]:
                trace.write(fr)
        assert not trace.delegated and mp.failed is not None
    assert "changed players" in caplog.text
    assert (tmp_path / "child.trace.csv").read_bytes() == (tmp_path / "here.trace.csv").read_bytes()


def test_frames_of_attackers_not_the_scenes_are_written_here(tmp_path, caplog):
    # the child writes the rows with the scene's attacker ids: frames of others, from the
    # first, are written here, under their own ids
    scene = load_scene("finland")
    frames = [replace(fr, attacker_ids=tuple(f"Z{i}" for i in range(len(fr.attacker_ids))))
              for fr in Simulation(scene, duration=0.3)]
    with TraceWriter(tmp_path / "here.trace.csv") as w:
        for fr in frames:
            w.write(fr)
    with caplog.at_level(logging.WARNING, logger="rink_sim.runs.metricproc"), \
            MetricsProcess(scene, Params()) as mp:
        with mp.trace_writer(tmp_path / "child.trace.csv") as trace:
            for fr in frames:
                trace.write(fr)
        assert not trace.delegated
    assert "attackers are not the scene's" in caplog.text
    assert (tmp_path / "child.trace.csv").read_bytes() == (tmp_path / "here.trace.csv").read_bytes()


def test_a_no_metrics_run_has_the_child_write_the_trace(tmp_path, monkeypatch):
    """``--no-metrics``: the child only writes the trace's rows (the same bytes), measures
    nothing, and the run writes no metrics file."""
    def no_rows(*args, **kwargs):
        raise AssertionError("the parent wrote trace rows")

    started = []
    real_enter = MetricsProcess.__enter__

    def enter(self):
        started.append(self.measure)
        return real_enter(self)

    monkeypatch.setattr(MetricsProcess, "__enter__", enter)
    with monkeypatch.context() as m:
        m.setattr(TraceWriter, "write_numbers", no_rows)
        assert main(["run", "--scene", "finland", "--no-video", "-q", "--duration", "1",
                     "--no-metrics", "--trace", str(tmp_path / "child.trace.csv")]) == 0
    assert started == [False]
    assert main(["run", "--scene", "finland", "--no-video", "-q", "--duration", "1",
                 "--no-metrics", "--one-process", "--trace", str(tmp_path / "here.trace.csv")]) == 0
    assert started == [False]  # --one-process: no child
    assert (tmp_path / "child.trace.csv").read_bytes() == (tmp_path / "here.trace.csv").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "child.trace.csv", "child.trace.meta.json", "here.trace.csv", "here.trace.meta.json"]


def test_a_no_metrics_child_killed_mid_run_falls_back(tmp_path, caplog, monkeypatch):
    kill_child_at(monkeypatch)
    with caplog.at_level(logging.WARNING, logger="rink_sim.runs.metricproc"):
        assert main(["run", "--scene", "finland", "--no-video", "-q", "--duration", "1",
                     "--no-metrics", "--trace", str(tmp_path / "child.trace.csv")]) == 0
    warned = [r.getMessage() for r in caplog.records if r.name == "rink_sim.runs.metricproc"]
    assert len(warned) == 1 and warned[0].endswith("writing the trace in this process")
    assert main(["run", "--scene", "finland", "--no-video", "-q", "--duration", "1",
                 "--no-metrics", "--one-process", "--trace", str(tmp_path / "here.trace.csv")]) == 0
    assert (tmp_path / "child.trace.csv").read_bytes() == (tmp_path / "here.trace.csv").read_bytes()


def test_a_child_trace_of_no_frames_is_the_header_alone(tmp_path, caplog):
    scene = load_scene("finland")
    with TraceWriter(tmp_path / "here.trace.csv"):
        pass
    with caplog.at_level(logging.WARNING, logger="rink_sim.runs.metricproc"), \
            MetricsProcess(scene, Params()) as mp:
        with mp.trace_writer(tmp_path / "child.trace.csv"):
            pass
        assert mp.failed is None
    assert not caplog.records
    assert (tmp_path / "child.trace.csv").read_bytes() == (tmp_path / "here.trace.csv").read_bytes()


def test_the_last_frames_of_a_run_go_a_few_to_a_message(monkeypatch):
    """The child is at most TAIL frames behind when a run of known length ends, not BATCH."""
    from types import SimpleNamespace

    sizes: list[int] = []

    def flush(self):
        sizes.append(len(self._batch))
        self._batch = []
        return True

    monkeypatch.setattr(MetricsProcess, "_flush", flush)
    assert (metricproc.BATCH, metricproc.TAIL) == (64, 8)
    for frames, want in ((150, [64, 23, 8, 8, 8, 8, 8, 8, 8]), (None, [64, 64])):
        sizes.clear()
        proc = MetricsProcess(load_scene("finland"), Params(), frames=frames)
        for k in range(150):
            proc.send_numbers(SimpleNamespace(frame=k), 5)
        # 150 frames, 64 a message while 64 or more are left to send: at frame 87, 63 are left
        # (frames 64-86 go at once), then 8 at a time; the last 6 wait for end()
        assert sizes == want and len(proc._batch) == 150 - sum(want)
        assert proc.sent.tolist() == list(range(150))


def test_the_child_is_told_what_to_import_before_its_set_up(monkeypatch):
    """measure / chart after the descriptors (metricworker.preload), as the set-up will ask."""
    import subprocess

    seen: list[list[str]] = []

    def popen(cmd, **kwargs):
        seen.append(cmd)
        raise OSError("not started in this test")

    monkeypatch.setattr(subprocess, "Popen", popen)
    finland = load_scene("finland")
    real = replace(finland, defenders_real=finland.attackers.copy(),  # any recorded tracks
                   defender_ids=tuple(f"real{i}" for i in range(finland.attackers.shape[1])))
    for scene, measure, words in ((finland, True, ["measure"]), (real, True, ["measure", "chart"]),
                                  (real, False, []), (finland, False, [])):
        seen.clear()
        with MetricsProcess(scene, Params(), measure=measure) as proc:
            assert proc.failed is not None  # no child: the metrics run in this process
        assert seen[0][2:4] == ["-m", MetricsProcess.WORKER]
        assert all(fd.isdigit() for fd in seen[0][4:7]) and seen[0][7:] == words


def test_the_child_refuses_words_it_does_not_know():
    # in a process of its own: the worker's main ignores SIGINT and takes over stdout
    import subprocess
    import sys

    from rink_sim.childenv import child_env

    done = subprocess.run([sys.executable, "-P", "-m", MetricsProcess.WORKER, "0", "0", "0",
                           "measure", "video"], capture_output=True, text=True, check=False,
                          env=child_env(), stdin=subprocess.DEVNULL)
    assert done.returncode == 1
    assert "unknown words ['video']; allowed ('measure', 'chart')" in done.stderr
