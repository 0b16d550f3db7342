"""The ahead-of-time kernels (rink_sim.aot) and the metrics process's start-up without numba.

The build's mechanics are tested with a stand-in builder (no compiler run): the module is kept
where numba keeps its cache, under a name keyed by its sources; a build that fails leaves a
``.failed`` file and no module, and is not tried again; a build under way elsewhere (a fresh
lock) is not waited for, a stale lock is taken over. The real build is the ``ahead_kernel``
fixture (tests/rink_sim/conftest.py), whose results test_frame_kernel compares with numpy's.
The metrics process's set-up is run in a fresh interpreter, to see what it imports.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

import numpy as np
import pytest

from controllers import safety_jit
from rink_sim import aot
from rink_sim.analysis import frame_jit

pytestmark = pytest.mark.skipif(not safety_jit.ENABLED, reason="numba is not installed")

ROOT = Path(__file__).resolve().parents[2]
SPEC = "rink_sim.analysis.frame_jit:AHEAD"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """numba's cache folder (and so the ahead-of-time modules') under tmp_path."""
    import numba

    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path))
    return tmp_path / "rink_sim-aot"


@pytest.fixture
def builds(monkeypatch):
    """Stand in for the builder process: record each build and write a file (or fail)."""
    calls: list[list[str]] = []
    outcome = {"code": 0, "stderr": ""}

    def run(cmd, **kwargs):
        calls.append(cmd)
        if outcome["code"] == 0:
            Path(cmd[-1]).write_bytes(b"module")
        return subprocess.CompletedProcess(cmd, outcome["code"], "", outcome["stderr"])

    monkeypatch.setattr(aot.subprocess, "run", run)
    return calls, outcome


def test_the_module_is_kept_in_numbas_cache_under_a_key_of_its_sources(cache):
    path = aot.module_path(frame_jit.AHEAD)
    assert path is not None and path.parent == cache
    assert path.name.startswith("rink_sim_frame_")
    assert path.name.endswith(sysconfig.get_config_var("EXT_SUFFIX"))
    assert aot.module_path(frame_jit.AHEAD) == path  # stable
    other = dataclasses.replace(frame_jit.AHEAD, sources=("rink_sim.analysis.frame_terms",))
    assert aot.key(other) != aot.key(frame_jit.AHEAD)


def test_a_missing_module_is_built_once_then_found(cache, builds, caplog):
    calls, _ = builds
    path = aot.ensure(frame_jit.AHEAD, SPEC)
    assert path is not None and path.read_bytes() == b"module"
    assert calls == [[sys.executable, "-P", "-m", "rink_sim.aot", SPEC, str(path)]]
    assert "compiling the metrics' grid kernel ahead of time" in caplog.text
    assert aot.ensure(frame_jit.AHEAD, SPEC) == path and len(calls) == 1  # no second build
    assert not list(cache.glob("*.lock"))


def test_a_failed_build_says_why_and_is_tried_again_only_a_day_later(cache, builds, caplog):
    calls, outcome = builds
    outcome.update(code=1, stderr="some detail\nCompileError: no C compiler found\n")
    assert aot.ensure(frame_jit.AHEAD, SPEC) is None
    (failed,) = cache.glob("*.failed")
    assert failed.read_text() == "exit status 1: CompileError: no C compiler found\n"
    assert "numba's JIT kernel is used instead" in caplog.text and str(failed) in caplog.text
    assert not list(cache.glob("*.so")) and not list(cache.glob("*.lock"))
    assert aot.ensure(frame_jit.AHEAD, SPEC) is None and len(calls) == 1
    old = time.time() - aot.RETRY_AFTER_S - 10  # a day later it is tried again, and succeeds
    os.utime(failed, (old, old))
    outcome.update(code=0)
    assert aot.ensure(frame_jit.AHEAD, SPEC) is not None and len(calls) == 2
    assert not failed.exists()


def test_a_build_under_way_elsewhere_is_not_waited_for_and_a_stale_one_is_taken_over(
        cache, builds):
    calls, _ = builds
    path = aot.module_path(frame_jit.AHEAD)
    assert path is not None
    cache.mkdir(parents=True)
    lock = path.with_name(path.name + ".lock")
    lock.write_text("")
    assert aot.ensure(frame_jit.AHEAD, SPEC) is None and calls == []
    old = time.time() - aot.LOCK_STALE_S - 10
    os.utime(lock, (old, old))
    assert aot.ensure(frame_jit.AHEAD, SPEC) == path and len(calls) == 1
    assert not lock.exists()


def test_a_build_that_differs_from_the_jit_is_refused(tmp_path, ahead_kernel):
    class Wrong:
        @staticmethod
        def grid_terms(*args):
            got = ahead_kernel.grid_terms(*args)
            return (got[0] * (1 + 2**-52), *got[1:])  # the last bit of J

    assert frame_jit.check_module(ahead_kernel) is None
    assert "where numba's JIT gives" in (frame_jit.check_module(Wrong) or "")
    # the builder leaves nothing at the path when the check fails
    refused = dataclasses.replace(frame_jit.AHEAD, check=lambda module: "refused")
    target = tmp_path / "refused.so"
    with pytest.raises(RuntimeError, match="refused"):
        aot.build(refused, target)
    assert not target.exists() and list(tmp_path.iterdir()) == []


def test_the_builder_process_reports_a_bad_spec_in_one_line():
    spec = "rink_sim.aot:BUILD_TIMEOUT_S"  # a float, not a Kernels
    done = subprocess.run([sys.executable, "-m", "rink_sim.aot", spec, "/x.so"],
                          capture_output=True, text=True, cwd=ROOT, check=False)
    assert done.returncode == 1
    assert done.stderr.strip() == f"TypeError: {spec} is not a rink_sim.aot.Kernels"


def test_load_refuses_a_file_that_is_not_a_module(tmp_path):
    bad = tmp_path / "rink_sim_frame_0.cpython-311-x86_64-linux-gnu.so"
    bad.write_bytes(b"not an ELF file")
    with pytest.raises(ImportError):
        aot.load(bad)


SETUP_PROBE = r"""
import json, pickle, sys
from rink_sim.runs.metricworker import Meter
setup = pickle.loads(sys.stdin.buffer.read())
meter = Meter(setup)
print(json.dumps({"kernel": type(meter.gp.jit).__name__, "name": meter.gp.jit.__name__,
                  "numba": "numba" in sys.modules, "scipy": "scipy" in sys.modules}))
"""


def meter_setup(kernel: str | None) -> dict:
    from controllers.params import Params
    from rink_sim.sim.scene import load_scene

    return {"scene": load_scene("finland"), "params": json.loads(json.dumps(
        Params().to_dict())), "chart": True, "measure": True, "kernel": kernel}


def probe(setup: dict) -> tuple[dict, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-P", "-c", SETUP_PROBE],
                          input=pickle.dumps(setup), capture_output=True, env=env, check=True)
    return json.loads(done.stdout), done.stderr.decode()


def test_the_metrics_process_sets_up_without_numba_given_the_module(ahead_kernel):
    got, _ = probe(meter_setup(ahead_kernel.__file__))
    assert got == {"kernel": "Checked", "name": ahead_kernel.__name__, "numba": False,
                   "scipy": False}


def test_without_the_module_it_loads_numbas_kernel_without_scipy():
    got, _ = probe(meter_setup(None))
    assert got == {"kernel": "module", "name": "rink_sim.analysis.frame_jit", "numba": True,
                   "scipy": False}


def test_a_module_that_does_not_load_falls_back_to_numbas(tmp_path):
    bad = tmp_path / "rink_sim_frame_0.cpython-311-x86_64-linux-gnu.so"
    bad.write_bytes(b"")
    got, err = probe(meter_setup(str(bad)))
    assert got["name"] == "rink_sim.analysis.frame_jit" and got["numba"]
    assert "does not load" in err and "numba's instead" in err


def test_no_scipy_blocks_scipy_inside_the_block_only():
    code = ("from rink_sim.numbastart import no_scipy\n"
            "try:\n"
            "    with no_scipy():\n"
            "        import scipy.linalg\n"
            "except ModuleNotFoundError as e:\n"
            "    print('blocked', e.name)\n"
            "import scipy.linalg\n"
            "print('then', scipy.linalg.__name__)\n")
    done = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), check=True)
    assert done.stdout.split("\n")[:2] == ["blocked scipy", "then scipy.linalg"]


def test_grid_terms_of_the_module_on_the_run_grid(ahead_kernel, cover):
    # the arrays a run passes (CoverageFrames.grid_terms): the module takes them as they are
    d = np.array([[10.0, 12.0], [20.0, 20.0], [4.0, 27.0]])
    att = np.array([[8.0, 12.0], [14.0, 20.0]])
    vel = np.zeros_like(att)
    cent = d + 0.25
    assert (cover.grid_terms(att, vel, 0, d, None, cent, jit=ahead_kernel)
            == cover.grid_terms(att, vel, 0, d, None, cent, jit=None))


def test_the_module_refuses_arguments_of_another_type(ahead_kernel, cover):
    # pycc's function checks only the item size: float64 phi crashed it, Fortran-order phi gave
    # another J; the wrapper names the argument instead
    d = np.array([[10.0, 12.0], [20.0, 20.0]])
    phi_t = np.ascontiguousarray(np.random.default_rng(1).random((cover.xs.size, cover.ys.size),
                                                                 dtype=np.float32))
    args = [phi_t, cover.xs, cover.ys, cover.area, d, cover._house_runs, 4.0, d + 0.5,
            cover._scratch, cover._hbuf, cover._sbuf]
    assert ahead_kernel.grid_terms(*args) == frame_jit.grid_terms(*args)
    for k, bad in ((0, phi_t.astype(np.float64)), (0, np.asfortranarray(phi_t)),
                   (5, cover._house_runs.astype(np.float64)), (4, d.ravel())):
        wrong = list(args)
        wrong[k] = bad
        with pytest.raises(TypeError, match=f"argument {k} is"):
            ahead_kernel.grid_terms(*wrong)
    with pytest.raises(TypeError, match="10 arguments; allowed 11"):
        ahead_kernel.grid_terms(*args[:-1])


def test_ensure_gives_none_rather_than_an_error(cache, monkeypatch, caplog):
    def broken(*args, **kwargs):
        raise OSError("cannot start a process")

    monkeypatch.setattr(aot.subprocess, "run", broken)
    assert aot.ensure(frame_jit.AHEAD, SPEC) is None
    assert not list(cache.glob("*.lock"))
    monkeypatch.setattr(aot, "module_path", lambda kernels: 1 / 0)
    assert aot.ensure(frame_jit.AHEAD, SPEC) is None


def test_a_killed_builds_folder_is_removed_and_a_finished_build_not_redone(cache, builds):
    calls, _ = builds
    path = aot.module_path(frame_jit.AHEAD)
    assert path is not None
    cache.mkdir(parents=True)
    left = cache / f".{path.name.split('.')[0]}-abc123"  # what a builder killed mid-build leaves
    left.mkdir()
    (left / "part.o").write_bytes(b"x")
    other = cache / ".rink_sim_frame_0000000000000000-abc123"  # another key's: not ours
    other.mkdir()
    assert aot.ensure(frame_jit.AHEAD, SPEC) == path and len(calls) == 1
    assert not left.exists() and other.exists()
    # a build that finished while this process waited for the lock is not built again
    path.unlink()
    real_open = os.open

    def open_then_built(name, *args, **kwargs):
        fd = real_open(name, *args, **kwargs)
        if str(name).endswith(".lock"):
            path.write_bytes(b"module")  # the other process renamed its build into place
        return fd

    monkeypatch = pytest.MonkeyPatch()
    monkeypatch.setattr(aot.os, "open", open_then_built)
    try:
        assert aot.ensure(frame_jit.AHEAD, SPEC) == path and len(calls) == 1
    finally:
        monkeypatch.undo()
