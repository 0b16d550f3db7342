"""numba kernels compiled ahead of time, for a worker process that should not import numba.

A process that loads a kernel from numba's on-disk cache still imports numba and sets up its
compiler's target first: ~0.9 s of CPU in the metrics process (:mod:`rink_sim.runs.metricworker`),
about a third of its work on the long power play and on the run's critical path. numba's
``pycc`` compiles the very same Python function through the same numba pipeline and LLVM, for
this machine's CPU, into an extension module: it imports in about a millisecond and needs
neither numba nor llvmlite (it links only the C library). The arithmetic is the same
instructions in the same order (numba forms no fused multiply-add without ``fastmath``, in
either mode), so the results are the very bits of the JIT kernel; each build is checked
against it before it is used, and the tests compare the two as well.

:class:`Kernels` describes such a module: the functions it exports with their signatures, the
modules it is built from, and the check it must pass. In a process that has numba loaded (the
parent of a run), :func:`ensure` gives the module's path, building it first when it is missing:
~10 s of CPU once per installation and kernel source, with a warning, in a separate process
(``python -m rink_sim.aot NAME PATH``), which also runs the check there, so that code for a CPU
feature the machine lacks kills that process and not a run. The file is renamed into place only
after the check passed. Its name is keyed by the sources, numba's and llvmlite's versions,
Python's ABI and the host CPU's name and features; it lives where numba caches the kernel
(``NUMBA_CACHE_DIR``, or beside the module). A build that fails leaves a ``.failed`` file
saying why, so later runs use the JIT kernel without trying again for a day; so does a machine
without a C compiler (pycc compiles a small C wrapper). The worker then loads the file by path with
:func:`load`, without numba.

``numba.pycc`` is pending deprecation (since numba 0.57, a replacement announced): should it go,
the build fails once, says so in its ``.failed`` file, and every run uses the JIT kernels as
before.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import shutil
import subprocess
import sys
import sysconfig
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from rink_sim.childenv import child_env

logger = logging.getLogger(__name__)

BUILD_TIMEOUT_S = 180.0
"""How long :func:`ensure` waits for a build (~10 s as a rule) before it gives up and the run
uses the JIT kernel."""

RETRY_AFTER_S = 86400.0
"""A failed build is tried again this long after it failed (a compiler installed meanwhile, a
build that ran out of time on a busy machine); deleting its ``.failed`` file retries at once."""

LOCK_STALE_S = 900.0
"""A build lock older than this is a builder that died: the next run builds again."""


@dataclass(frozen=True)
class Kernels:
    """An ahead-of-time module: ``name`` (a Python identifier), ``what`` (what it is, in the
    warnings), ``exports`` (called in the builder, with numba: ``[(exported name, the numba
    dispatcher, its signature), ...]``), ``sources`` (the modules whose source files key the
    build) and ``check`` (called in the builder with the new module: ``None`` when it gives the
    JIT kernels' very results, else what differs)."""

    name: str
    what: str
    exports: Callable[[], list[tuple[str, Any, Any]]]
    sources: tuple[str, ...]
    check: Callable[[ModuleType], str | None]


def _host_cpu() -> str:
    import llvmlite.binding as llvm

    return f"{llvm.get_host_cpu_name()} {llvm.get_host_cpu_features().flatten()}"


def key(kernels: Kernels) -> str:
    """16 hex digits of the sources (this module's and the kernels'), numba's, llvmlite's and
    numpy's versions (the module's C wrapper is built against numpy's ABI), Python's ABI and
    installation, and the host CPU (needs numba)."""
    import llvmlite
    import numba
    import numpy

    h = hashlib.sha256()
    for mod in (__name__, *kernels.sources):  # this builder's code, then the kernels'
        mod = "rink_sim.aot" if mod == "__main__" else mod
        spec = importlib.util.find_spec(mod)
        if spec is None or spec.origin is None:
            raise ImportError(f"no source for {mod}")
        h.update(mod.encode() + b"\0" + Path(spec.origin).read_bytes() + b"\0")
    h.update(f"{numba.__version__} {llvmlite.__version__} {numpy.__version__} {sys.version} "
             f"{sys.prefix} {sysconfig.get_config_var('EXT_SUFFIX')} {_host_cpu()}".encode())
    return h.hexdigest()[:16]


def cache_dir(kernels: Kernels) -> Path | None:
    """Where numba caches the first exported kernel (``NUMBA_CACHE_DIR`` when set); None when
    numba's layout does not say."""
    import numba

    folder = getattr(numba.config, "CACHE_DIR", "")  # NUMBA_CACHE_DIR as numba read it
    if folder:
        return Path(folder) / "rink_sim-aot"
    try:
        _, dispatcher, _ = kernels.exports()[0]
        return Path(dispatcher._cache._cache_path)
    except Exception:  # another numba layout
        return None


def module_name(kernels: Kernels, k: str) -> str:
    """The extension module's name (its file's stem): ``<name>_<key>``."""
    return f"{kernels.name}_{k}"


def module_path(kernels: Kernels) -> Path | None:
    """The module's file for this machine and these sources (it may not exist yet); None
    without numba's JIT or a cache folder."""
    from controllers.safety_jit import ENABLED

    if not ENABLED:
        return None
    folder = cache_dir(kernels)
    if folder is None:
        return None
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    return folder / f"{module_name(kernels, key(kernels))}{suffix}"


def ensure(kernels: Kernels, spec: str) -> Path | None:
    """The module's path, built first when it is missing (a warning says so); None when it
    cannot be had: no numba JIT, a build that failed now or before (its ``.failed`` file says
    why), another process building it right now, or any error on the way (an unreadable
    source or folder, a builder that cannot start): the caller then uses the JIT kernel.
    ``spec`` is ``"module:attribute"`` naming ``kernels``, for the builder process. Only an
    interrupt (Ctrl-C) passes through."""
    try:
        return _ensure(kernels, spec)
    except Exception as e:
        logger.debug("no ahead-of-time %s: %s", kernels.name, e)
        return None


def _ensure(kernels: Kernels, spec: str) -> Path | None:
    path = module_path(kernels)
    if path is None:
        return None
    if path.exists():
        return path
    failed = path.with_name(path.name + ".failed")
    try:
        if time.time() - failed.stat().st_mtime < RETRY_AFTER_S:
            return None
    except OSError:  # none: never failed
        pass
    lock = path.with_name(path.name + ".lock")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if lock.exists() and time.time() - lock.stat().st_mtime > LOCK_STALE_S:
            lock.unlink(missing_ok=True)
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except OSError:  # another process builds it (or the folder is read-only): the JIT now
        return None
    try:
        if path.exists():  # built by another process meanwhile
            return path
        for work in path.parent.glob(f".{_stem(path)}-*"):
            shutil.rmtree(work, ignore_errors=True)  # a builder killed mid-build left it
        logger.warning("compiling %s ahead of time with numba: once per installation, ~10 s; "
                       "later runs' worker processes start without numba", kernels.what)
        try:
            # -P and child_env: this very rink_sim, whatever folder the run started in
            done = subprocess.run([sys.executable, "-P", "-m", "rink_sim.aot", spec, str(path)],
                                  stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                  errors="replace", timeout=BUILD_TIMEOUT_S,
                                  env=child_env(one_blas_thread=False))
            why = (None if done.returncode == 0 and path.exists() else
                   f"exit status {done.returncode}: {_last_line(done.stderr)}")
        except subprocess.TimeoutExpired:
            why = f"no result after {BUILD_TIMEOUT_S:.0f} s"
        if why is not None:
            logger.warning("%s: the ahead-of-time build failed (%s); numba's JIT kernel is used "
                           "instead; %s says why (a day later, or once it is deleted, the next "
                           "run tries again)", kernels.what, why, failed)
            _write(failed, why + "\n")
            return None
        failed.unlink(missing_ok=True)
        return path
    finally:
        lock.unlink(missing_ok=True)


def _last_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1] if lines else "no message"


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)


def _stem(path: Path) -> str:
    """An extension module's name: its file's name up to the first dot."""
    return path.name.split(".", 1)[0]


def load(path: str | os.PathLike[str]) -> ModuleType:
    """Import the extension module at ``path`` (without numba). Raises ImportError."""
    path = Path(path)
    name = _stem(path)
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    if spec is None:
        raise ImportError(f"{path}: not an extension module")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def build(kernels: Kernels, path: Path) -> None:
    """Compile ``kernels`` into ``path``, check the result (in this process) and only then
    rename it into place. Raises on any failure, leaving nothing at ``path``."""
    import tempfile
    import warnings

    with warnings.catch_warnings():  # pycc's pending deprecation: see the module docstring
        warnings.simplefilter("ignore")
        from numba.pycc import CC

    name = _stem(path)
    work = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=path.parent))
    try:
        cc = CC(name)
        cc.output_dir = str(work)
        cc.target_cpu = "host"
        for export, dispatcher, signature in kernels.exports():
            cc.export(export, signature)(dispatcher.py_func)
        cc.compile()
        (built,) = work.glob(f"{name}*")
        problem = kernels.check(load(built))
        if problem is not None:
            raise RuntimeError(f"the compiled module differs from numba's JIT: {problem}")
        os.replace(built, path)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _resolve(spec: str) -> Kernels:
    mod, _, attr = spec.partition(":")
    found = getattr(importlib.import_module(mod), attr)
    if not isinstance(found, Kernels):
        raise TypeError(f"{spec} is not a rink_sim.aot.Kernels")
    return found


def main(argv: list[str]) -> int:
    """``python -m rink_sim.aot MODULE:KERNELS PATH``: :func:`build` (the builder process)."""
    if len(argv) != 2:
        print("usage: python -m rink_sim.aot MODULE:KERNELS PATH", file=sys.stderr)
        return 2
    try:
        build(_resolve(argv[0]), Path(argv[1]))
    except Exception as e:
        print(f"{type(e).__name__}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # run as rink_sim.aot, so that Kernels is the class the specs use
    from rink_sim.aot import main as _main

    raise SystemExit(_main(sys.argv[1:]))
