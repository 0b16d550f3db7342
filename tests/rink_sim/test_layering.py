"""The package's import graph: one-way layers, no circles, argparse only in the CLI.

Every ``import`` in every module counts, also those inside functions and ``TYPE_CHECKING`` blocks:
a lazy import still ties two modules together. Layers, lowest first (docs/ARCHITECTURE.md):

0. ``rink_sim._version``, ``errors``, ``atomic``, ``progress``, ``guards``, ``interrupts``,
   ``gcstart``: shared helpers;
1. ``rink_sim.sim``: rink, scene, world, simulation loop, trace; ``rink_sim.dist``: the task
   engine (in-process, local or remote Dask cluster) that ``stress`` and ``runs`` hand runs to;
2. ``data``, ``defences``, ``render``, ``analysis``, ``stress``: each uses ``sim``, none another;
3. ``rink_sim.runs``: runs that write files (run, compare, sweep, batch);
4. ``rink_sim.report``: the game report (runs every power play, writes the HTML page);
5. ``rink_sim.cli``: the command line;
6. ``rink_sim`` itself (the public API facade) and ``rink_sim.__main__``.

A module may import its own package and any lower layer. ``controllers`` is below them all and
imports none of them (tests/controllers/test_controllers_purity.py).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import rink_sim

ROOT = Path(rink_sim.__file__).resolve().parent
CORE = {"rink_sim._version", "rink_sim.errors", "rink_sim.atomic", "rink_sim.progress",
        "rink_sim.guards", "rink_sim.interrupts", "rink_sim.gcstart", "rink_sim.aot",
        "rink_sim.numbastart", "rink_sim.childenv"}
LAYERS: dict[str, int] = {
    "core": 0,
    "rink_sim.sim": 1, "rink_sim.dist": 1,
    "rink_sim.data": 2, "rink_sim.defences": 2, "rink_sim.render": 2, "rink_sim.analysis": 2,
    "rink_sim.stress": 2,
    "rink_sim.runs": 3, "rink_sim.calibrate": 3,
    "rink_sim.report": 4,
    "rink_sim.cli": 5,
    "rink_sim": 6, "rink_sim.__main__": 6,
}
SIDEWAYS: set[tuple[str, str]] = {
    # layer-2 packages that may use another layer-2 package, and why
    ("rink_sim.stress", "rink_sim.defences"),  # stress runs the defence behind the safety QP
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def unit(module: str) -> str:
    """The layer unit a module belongs to: its top-level sub-package, or itself."""
    if module in CORE:
        return "core"
    if module == "rink_sim.api":  # the facade's implementation
        return "rink_sim"
    parts = module.split(".")
    return ".".join(parts[:2])


def imports_of(module: str) -> set[str]:
    """The rink_sim modules ``module`` imports (resolved to entries of MODULES)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            # ``from pkg import mod`` depends on pkg.mod; ``from mod import name`` on mod
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES]
            names = subs if len(subs) == len(node.names) else [base, *subs]
        for n in names:
            while n and n not in MODULES:
                n = n.rpartition(".")[0]
            # a module's own ancestor packages run first anyway: not an edge
            if n.startswith("rink_sim") and n != module and not module.startswith(n + "."):
                out.add(n)
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def test_every_module_has_a_layer():
    missing = sorted(m for m in MODULES if unit(m) not in LAYERS)
    assert not missing, f"add these to LAYERS (and docs/ARCHITECTURE.md): {missing}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down(module):
    src = unit(module)
    bad = []
    for dep in sorted(GRAPH[module]):
        dst = unit(dep)
        if dst == src:
            continue
        if LAYERS[dst] < LAYERS[src] or (src, dst) in SIDEWAYS:
            continue
        bad.append(f"{dep} (layer {LAYERS[dst]})")
    assert not bad, f"{module} (layer {LAYERS[src]}) imports {bad}"


def test_no_import_cycles():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(GRAPH[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m)


def test_nothing_inside_imports_the_facade():
    users = sorted(m for m, deps in GRAPH.items()
                   if "rink_sim" in deps and m != "rink_sim.__main__")
    assert not users, f"these modules import the facade rink_sim/__init__.py: {users}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_argparse_only_in_the_cli(module):
    if unit(module) == "rink_sim.cli":
        return
    tree = ast.parse(MODULES[module].read_text())
    found = [n.lineno for n in ast.walk(tree)
             if isinstance(n, ast.Import) and any(a.name == "argparse" for a in n.names)
             or isinstance(n, ast.ImportFrom) and n.module == "argparse"]
    assert not found, f"{module} imports argparse (line {found}); parsing belongs in rink_sim.cli"


def test_the_checker_sees_imports(tmp_path):
    # the graph is not empty by accident: known edges, function-level ones included
    assert "rink_sim.sim.scene" in GRAPH["rink_sim.data.bdc.importer"]
    assert "rink_sim.runs.runner" in GRAPH["rink_sim.cli.run"]  # imported inside cmd_run
    assert "rink_sim.cli.analysis" in GRAPH["rink_sim.cli.main"]
