"""controllers/ is pure numpy logic: no physics, rendering or rink_sim imports, no file I/O."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import controllers

PACKAGE = Path(controllers.__file__).resolve().parent
SOURCES = sorted(PACKAGE.glob("*.py"))
FORBIDDEN_MODULES = {"pymunk", "imageio", "imageio_ffmpeg", "PIL", "rink_sim", "matplotlib"}
IO_CALLS = {"open", "input"}
IO_METHODS = {
    "write_text", "write_bytes", "read_text", "read_bytes", "mkdir", "unlink", "touch",
    "rename", "replace", "rmdir", "tofile", "fromfile", "savetxt", "loadtxt", "savez",
    "savez_compressed", "save", "load", "genfromtxt", "memmap",
}
IO_MODULES = {"os", "shutil", "pathlib", "io", "tempfile", "pickle", "json", "csv", "sqlite3"}
IR_LOAD = ("simd_jit.py", "builder", "load")
"""simd_jit's call of llvmlite's IR builder (its name there) whose ``load`` emits a machine load,
not a file read: the one call exempt from the file-I/O check."""


def test_sources_found() -> None:
    names = {p.name for p in SOURCES}
    assert {"params.py", "geometry.py", "density.py", "coverage.py", "command.py"} <= names


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.name)
def test_no_forbidden_imports(path: Path) -> None:
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots = {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            roots = {(node.module or "").split(".")[0]}
        else:
            continue
        bad = roots & (FORBIDDEN_MODULES | IO_MODULES)
        assert not bad, f"{path.name}:{node.lineno} imports {sorted(bad)}"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.name)
def test_no_file_io(path: Path) -> None:
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name):
            assert f.id not in IO_CALLS, f"{path.name}:{node.lineno} calls {f.id}()"
        elif isinstance(f, ast.Attribute):
            if isinstance(f.value, ast.Name) and (path.name, f.value.id, f.attr) == IR_LOAD:
                continue
            assert f.attr not in IO_METHODS, f"{path.name}:{node.lineno} calls .{f.attr}()"


def test_importing_controllers_loads_no_physics_or_renderer() -> None:
    roots = sorted(FORBIDDEN_MODULES)
    code = (
        "import sys, controllers.command, controllers.cbf, controllers.passcut\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {roots!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
