"""rink_sim.gcstart: collection off while a command starts, then on with the start-up frozen."""

from __future__ import annotations

import gc
import subprocess
import sys

import pytest

from rink_sim import gcstart


@pytest.fixture
def fresh(monkeypatch):
    monkeypatch.setattr(gcstart, "_paused", False)
    was = gc.isenabled()
    yield
    gc.enable() if was else gc.disable()


def test_pause_then_resume_freezes_what_is_alive(fresh):
    gc.enable()
    gcstart.pause()
    assert not gc.isenabled() and gcstart.paused()
    alive = [object() for _ in range(10)]
    before = gc.get_freeze_count()
    gcstart.resume()
    try:
        assert gc.isenabled() and not gcstart.paused()
        assert gc.get_freeze_count() >= before + len(alive)
        gcstart.resume()  # once only
        assert gc.isenabled()
    finally:
        gc.unfreeze()


def test_resume_without_pause_leaves_the_collector_alone(fresh):
    gc.disable()  # a program's own choice
    before = gc.get_freeze_count()
    gcstart.resume()
    assert not gc.isenabled() and gc.get_freeze_count() == before


def test_pause_keeps_a_disabled_collector_disabled(fresh):
    gc.disable()
    gcstart.pause()
    assert not gcstart.paused()
    gcstart.resume()
    assert not gc.isenabled()


@pytest.mark.parametrize("argv, frame", [
    (["run", "--scene", "finland", "--no-video", "--no-metrics", "--duration", "0.2"], True),
    (["scenes"], False),
])
def test_the_cli_collects_again_once_started(tmp_path, argv, frame):
    # the collector is off while the command starts and on when its work begins: by run's
    # first frame (still off while run builds its defence), by any other command's body (the
    # parser binds the command functions when main() builds it, after the probe's patches)
    probe = f"""
import gc, sys
import rink_sim.__main__ as m
from rink_sim.sim import simulation
from rink_sim.cli import run
seen = []
orig_iter = simulation.Simulation.__iter__
def it(self):
    seen.append(("frame", gc.isenabled()))
    return orig_iter(self)
simulation.Simulation.__iter__ = it
from rink_sim.runs import runner
orig_defence = runner.make_defence
def defence(*a, **k):
    seen.append(("defence", gc.isenabled()))
    return orig_defence(*a, **k)
runner.make_defence = defence
orig_scenes = run.cmd_scenes
def scenes(args):
    seen.append(("command", gc.isenabled()))
    return orig_scenes(args)
run.cmd_scenes = scenes
sys.argv = ["rink_sim"] + {argv!r} + (["--out", {str(tmp_path / "r")!r}] if {frame} else [])
try:
    m.console()
except SystemExit as e:
    print("SEEN", seen, gc.isenabled(), file=sys.stderr)
    raise
"""
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    line = [ln for ln in out.stderr.splitlines() if ln.startswith("SEEN")][-1]
    want = "frame" if frame else "command"
    assert f"('{want}', True)" in line, line
    if frame:  # not resumed before run_scene's set-up is done
        assert "('defence', False)" in line, line
