"""The hardening rows of the README's "Bad input" table (rows 60 on), run by test_bad_input.py.

Each row is one class of input that used to give a traceback, a hang or a destroyed file: outputs
naming inputs, devices and FIFOs, names too long for their temporary file, numbers too large,
unsafe text, malformed CSV rows and sidecars, exceptions that are not ours, and signals.
"""

from __future__ import annotations

import errno
import json
import os
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest


def rows() -> list[Any]:
    """The rows; called by test_bad_input.py once its helpers exist (it is imported by name)."""
    import test_bad_input as t

    Row, good_run, run_argv, write = t.Row, t.good_run, t.run_argv, t.write
    out_dir, scene_text, scene_with, bdc_csv = t.out_dir, t.scene_text, t.scene_with, t.bdc_csv
    header = t.BDC_HEADER
    good = "1,1,1,1,USA,10,50.0,40.0\n2,1,1,1,USA,10,51.0,40.0\n"

    def set_trace(path: Callable[[Path], Path], *extra: str) -> Any:
        def setup(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
            argv = good_run(*extra)(tmp, mp)
            argv[argv.index("--trace") + 1] = str(path(tmp))
            return argv
        return setup

    def trace_is_scene(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
        argv = good_run()(tmp, mp)
        argv[argv.index("--trace") + 1] = argv[argv.index("--scene") + 1]
        return argv

    def video_is_trace(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
        argv = good_run()(tmp, mp)
        argv.remove("--no-video")
        return [*argv, "--out", argv[argv.index("--trace") + 1]]

    def fifo(tmp: Path) -> Path:
        (tmp / "dev").mkdir(exist_ok=True)
        os.mkfifo(tmp / "dev" / "pipe")
        return tmp / "dev" / "pipe"

    def scene_fifo(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
        return run_argv(str(fifo(tmp)), tmp)

    def bdc_self(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
        argv = bdc_csv(header + "\n" + good)(tmp, mp)
        return [*argv[:2], "-o", argv[1]]

    def bdc_data(tracking: str, pp_info: str | None = None, listing: bool = False) -> Any:
        def setup(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
            argv = bdc_csv(header + "\n" + tracking)(tmp, mp)
            if pp_info is not None:
                (tmp / "in" / "pp_info.csv").write_text(pp_info, encoding="utf-8")
            return ["import-bdc", "--list", str(tmp / "in")] if listing else argv
        return setup

    pp_header = ("game_name,penalty_number,start_video_clock_seconds,end_video_clock_seconds,"
                 "start_period,end_period,start_game_clock_seconds,end_game_clock_seconds\n")

    def permission_denied(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
        argv = good_run()(tmp, mp)
        scene = argv[argv.index("--scene") + 1]
        real = os.stat

        def stat(path: Any, *a: Any, **k: Any) -> Any:
            if os.fspath(path) == scene:
                raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), scene)
            return real(path, *a, **k)

        mp.setattr(os, "stat", stat)
        return argv

    def in_physics(make: Callable[[], BaseException | None]) -> Any:
        """Run the good scene; on the third physics frame ``make()`` is raised (or just called)."""
        def setup(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
            from rink_sim.sim import world

            real, calls = world.World.step_frame, [0]

            def step(self: Any, *a: Any, **k: Any) -> None:
                calls[0] += 1
                if calls[0] == 3:
                    exc = make()
                    if exc is not None:
                        raise exc
                real(self, *a, **k)

            mp.setattr(world.World, "step_frame", step)
            return good_run("--no-metrics")(tmp, mp)
        return setup

    def kill_self(sig: int) -> Callable[[], None]:
        return lambda: os.kill(os.getpid(), sig)

    def numpy_warning() -> None:
        import numpy as np

        np.float64(1e308) * np.float64(10.0)  # overflow: a RuntimeWarning

    def ctrl_c_metrics(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
        from rink_sim.analysis import metrics

        def stop(*a: Any, **k: Any) -> Any:
            raise KeyboardInterrupt

        mp.setattr(metrics, "evaluate", stop)
        return good_run()(tmp, mp)

    def sweep_ctrl_c(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
        from rink_sim.runs import tasks

        real, calls = tasks.run_scene, [0]

        def run(*a: Any, **k: Any) -> Any:
            calls[0] += 1
            if calls[0] == 2:
                raise KeyboardInterrupt
            return real(*a, **k)

        mp.setattr(tasks, "run_scene", run)
        scene = write(tmp, json.dumps(t.good_scene()))
        return ["sweep", "--scene", str(scene), "--p", "1", "2", "--jobs", "1", "-q",
                "--out", str(out_dir(tmp))]

    def trace_file(text: str | bytes, meta: str | None = None) -> Any:
        def setup(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
            p = write(tmp, text, "run.trace.csv")
            if meta is not None:
                write(tmp, meta, "run.trace.meta.json")
            return ["evaluate", str(p), "--no-write"]
        return setup

    def real_trace_bad_meta(meta: str, with_scene: bool = False) -> Any:
        def setup(tmp: Path, mp: pytest.MonkeyPatch) -> list[str]:
            from rink_sim import cli

            scene = write(tmp, json.dumps(t.good_scene()))
            trace = tmp / "in" / "run.trace.csv"
            assert cli.main(["run", "--scene", str(scene), "--no-video", "--no-metrics", "-q",
                             "--trace", str(trace)]) == 0
            (tmp / "in" / "run.trace.meta.json").write_text(meta, encoding="utf-8")
            return ["evaluate", str(trace), "--no-write", *(["--scene", str(scene)]
                                                            if with_scene else [])]
        return setup

    cols = ",".join(("frame", "t", "team", "player_id", "x", "y", "vx", "vy", "has_puck",
                     "cmd_vx", "cmd_vy", "nom_vx", "nom_vy", "cent_x", "cent_y",
                     "passcut_target", "cbf_h"))
    long_name = "r" * 236 + ".trace.csv"  # 246 bytes: fits NAME_MAX, its temporary does not
    huge = "1" + "0" * 400

    return [
        Row("trace-is-the-scene", trace_is_scene,
            ("scene.json", "same file as the input scene", "never overwrites")),
        Row("video-is-the-trace", video_is_trace, ("run.trace.csv", "same file", "different")),
        Row("trace-is-a-fifo", set_trace(fifo), ("pipe", "FIFO", "never writes to devices")),
        Row("bdc-output-is-input", bdc_self, ("PP1.csv", "same file as the tracking file"),
            subcommand="import-bdc"),
        Row("scene-is-a-fifo", scene_fifo, ("pipe", "FIFO", "not a regular file")),
        Row("scene-is-dev-zero", lambda tmp, mp: run_argv("/dev/zero", tmp),
            ("/dev/zero", "character device", "not a regular file")),
        Row("trace-name-too-long", set_trace(lambda tmp: out_dir(tmp) / long_name),
            ("file name of 246 bytes is too long", "temporary")),
        Row("scene-path-too-long", lambda tmp, mp: run_argv(str(tmp / ("s" * 300 + ".json")),
                                                            tmp),
            ("name too long", "255 bytes")),
        Row("scene-permission-denied", permission_denied, ("scene.json", "permission denied")),
        Row("duration-huge", good_run("--duration", "1e308"), ("--duration", "1e308", "<= 86400")),
        Row("p-huge", good_run("--p", "1e39"), ("--p", "1e39", "<= 1e+06")),
        Row("stress-seeds-huge", lambda tmp, mp: ["stress", "--seeds", "1000000000"],
            ("--seeds", "1000000000", "1..10000"), subcommand="stress"),
        Row("compare-too-many-p", lambda tmp, mp: ["compare", "--scene", "finland", "--p",
                                                   *"1 2 3 4 5 6 7".split()],
            ("--p", "7 values", "at most 6"), subcommand="compare"),
        Row("time-huge", scene_with(t._set(t._att(0, "t", 5), 1e308)),
            ("scene.json", "attackers[0].t[5]", "out of range", "1e+06")),
        Row("integer-400-digits", scene_text(json.dumps(t.good_scene()).replace(
            '"x": [20.0', f'"x": [{huge}')), ("attackers[0].x[0]", "out of range", "1e+06")),
        Row("n-frames-400-digits", scene_with(t._set(["n_frames"], int(huge))),
            ("n_frames", "out of range", "1..1000000")),
        Row("json-nested-too-deeply", scene_text("[" * 100_000 + "]" * 100_000),
            ("scene.json", "nested too deeply")),
        Row("sidecar-huge-number", real_trace_bad_meta('{"params": {"p": ' + huge + "}}", True),
            ("run.trace.csv", "sidecar", "'params' is invalid"), subcommand="evaluate"),
        Row("name-newline", scene_with(t._set(["name"], "two\nlines")),
            ("scene.json", "name", "control character U+000A")),
        Row("name-huge", scene_with(t._set(["name"], "x" * 300_000)),
            ("scene.json", "name", "too long (300000 characters)", "at most 200")),
        Row("id-lone-surrogate", scene_text(json.dumps(t.good_scene()).replace(
            '"id": "A2"', '"id": "A\\ud800"')), ("attackers[1].id", "lone surrogate U+D800")),
        Row("id-huge", scene_with(t._set(t._att(1, "id"), "A" * 200_000)),
            ("attackers[1].id", "too long", "at most 64")),
        Row("evaluate-binary-file", trace_file(bytes(range(256)) * 4),
            ("run.trace.csv", "not UTF-8"), subcommand="evaluate"),
        Row("evaluate-csv-error", trace_file(cols + "\n" + "0," * 16 + "x" * 200_000 + "\n"),
            ("run.trace.csv", "malformed CSV", "field larger than field limit"),
            subcommand="evaluate"),
        Row("evaluate-bad-sidecar", real_trace_bad_meta('{"scene": '),
            ("run.trace.meta.json", "malformed JSON", "sidecar"), subcommand="evaluate"),
        Row("evaluate-sidecar-not-object", real_trace_bad_meta('{"scene": [1, 2]}'),
            ("run.trace.meta.json", "'scene' must be an object"), subcommand="evaluate"),
        Row("bdc-missing-cell", bdc_csv(header + "\n" + good + "3,1,1\n"),
            ("PP1.csv", "row 4", "not numeric"), subcommand="import-bdc"),
        Row("bdc-pp-info-missing-cell",
            bdc_data(good, pp_header + "2022-02-08 Canada at USA,1,1200\n"),
            ("pp_info.csv", "not numeric"), subcommand="import-bdc"),
        Row("bdc-list-missing-cell",
            bdc_data(good, pp_header + "2022-02-08 Canada at USA\n", listing=True),
            ("pp_info.csv", "no row for game"), subcommand="import-bdc"),
        Row("bdc-frame-span", bdc_csv(header + "\n1,1,1,1,USA,10,50.0,40.0\n"
                                      "99999999,1,1,1,USA,10,51.0,40.0\n"),
            ("PP1.csv", "spans 99999999 frames", "at most 108000"), subcommand="import-bdc"),
        Row("bdc-huge-integer", bdc_csv(header + "\n" + "1" + "0" * 30
                                        + ",1,1,1,USA,10,50.0,40.0\n"),
            ("PP1.csv", "row 2", "frame_id", "an integer in"), subcommand="import-bdc"),
        Row("internal-error", in_physics(lambda: ValueError("boom")),
            ("internal error", "ValueError: boom", "report", "--debug"), code=70),
        Row("numpy-warning", in_physics(lambda: numpy_warning()),
            ("internal error", "RuntimeWarning", "overflow"), code=70),
        Row("unforeseen-os-error", in_physics(lambda: OSError(errno.EIO, "I/O error", "x.bin")),
            ("x.bin", "I/O error")),
        Row("out-of-memory", in_physics(lambda: MemoryError()), ("out of memory",)),
        Row("ctrl-c-during-metrics", ctrl_c_metrics, ("interrupted", "no partial output"),
            code=130),
        Row("sigterm", in_physics(lambda: kill_self(signal.SIGTERM)()),
            ("stopped by SIGTERM", "no partial output"), code=143),
        Row("sighup", in_physics(lambda: kill_self(signal.SIGHUP)()),
            ("stopped by SIGHUP", "no partial output"), code=129),
        Row("sweep-ctrl-c", sweep_ctrl_c, ("interrupted", "no partial output"), code=130,
            subcommand="sweep"),
    ]
