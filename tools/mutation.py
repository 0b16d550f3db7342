"""Mutation testing with mutmut 3: per package, a targeted test subset, a deterministic sample.

    python tools/mutation.py controllers            # every mutant of controllers/
    python tools/mutation.py sim --sample 3         # 3 in 10 mutants of the loop and world
    python tools/mutation.py all --sample 2 --report mutation.md

Each package is mutated in its own scratch copy of the tree (``--work``, default
``/tmp/rink_sim-mutation``) with its own ``[tool.mutmut]`` table, so the working tree never sees
a ``mutants/`` folder and each package runs only the tests that exercise it. mutmut records which
of those tests reach each mutated function and runs just them, each mutant in a forked worker
under a CPU-time limit (``timeout_multiplier``). ``--sample N`` keeps the mutants whose number
ends in one of N fixed digits (``*__mutmut_*[1470258369][:N]``): the same mutants every run,
spread over every function. The score is killed / (killed + survived + no tests); a timeout
counts as killed (mutmut's convention). Not in CI: ``make mutation``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTMUT = Path(sys.executable).with_name("mutmut")

PACKAGES: dict[str, dict[str, list[str]]] = {
    "controllers": {
        "source_paths": ["controllers/"],
        "tests": ["tests/controllers"],
    },
    "sim": {
        "source_paths": ["rink_sim/sim/simulation.py", "rink_sim/sim/world.py",
                         "rink_sim/sim/physics.py", "rink_sim/sim/skater.py",
                         "rink_sim/sim/skater_world.py"],
        "tests": ["tests/rink_sim/test_world.py", "tests/rink_sim/test_simulation.py",
                  "tests/rink_sim/test_physics_params.py", "tests/rink_sim/test_world_params.py",
                  "tests/rink_sim/test_absent_attackers.py",
                  "tests/rink_sim/test_simulation_loop.py", "tests/rink_sim/test_skater.py",
                  "tests/rink_sim/test_skating_params.py", "tests/rink_sim/test_skater_runs.py"],
    },
}
DIGITS = "1470258369"
COPY = ["controllers", "rink_sim", "scenes", "tests", "tools", "pyproject.toml"]
# mutmut 3's exit codes -> status (mutmut.__main__.status_by_exit_code, summarised)
KILLED = {1, 3, -24, 24, 36, -11, -9, 152, 255}  # a test failed, the CPU limit was hit, or a crash
SURVIVED = {0}
NO_TESTS = {5, 33}
SKIPPED = {34, 37}


def toml_list(items: list[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def prepare(package: str, source: Path, work: Path) -> Path:
    spec = PACKAGES[package]
    tree = work / package
    if tree.exists():
        shutil.rmtree(tree)
    tree.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "mutants")
    for name in COPY:
        src = source / name
        if src.is_dir():
            shutil.copytree(src, tree / name, ignore=ignore)
        elif src.is_file():
            shutil.copy2(src, tree / name)
    tests = [t for t in spec["tests"] if (tree / t).exists()]
    text = (tree / "pyproject.toml").read_text(encoding="utf-8")
    text = text.split("\n[tool.mutmut]")[0].rstrip() + "\n"
    text += (
        "\n[tool.mutmut]\n"
        f"source_paths = {toml_list(spec['source_paths'])}\n"
        f"also_copy = {toml_list(['controllers/', 'rink_sim/', 'scenes/'])}\n"
        f"pytest_add_cli_args_test_selection = {toml_list(tests)}\n"
        'pytest_add_cli_args = ["-q", "-x", "-p", "no:cacheprovider"]\n'
        "timeout_multiplier = 5.0\n"
        # fork workers from a server that has only collected the tests: module-level caches
        # (coverage._PAIRS, ...) are empty, so a mutant in a cached builder really runs
        'process_isolation = "forkserver"\n'
        'forkserver_warmup = "collect"\n'
        "use_git_change_detection = false\n"
    )
    (tree / "pyproject.toml").write_text(text, encoding="utf-8")
    return tree


def tally(tree: Path) -> tuple[Counter[str], list[str], dict[str, Counter[str]]]:
    """Counts over the package, its survivors, and the counts per mutated module."""
    counts: Counter[str] = Counter()
    survivors: list[str] = []
    modules: dict[str, Counter[str]] = {}
    root = tree / "mutants"
    for meta in sorted(root.rglob("*.meta")):
        data = json.loads(meta.read_text(encoding="utf-8"))
        module = modules.setdefault(meta.relative_to(root).as_posix().removesuffix(".meta"),
                                    Counter())
        for name, code in sorted(data.get("exit_code_by_key", {}).items()):
            if code is None:
                continue  # outside the sample
            if code in KILLED:
                key = "killed"
            elif code in SURVIVED or code in NO_TESTS:
                key = "survived" if code in SURVIVED else "no tests"
                survivors.append(name)
            elif code in SKIPPED:
                key = "skipped"
            else:
                key = f"other ({code})"
            counts[key] += 1
            module[key] += 1
    return counts, survivors, modules


def score(counts: Counter[str]) -> float:
    tested = counts["killed"] + counts["survived"] + counts["no tests"]
    return 100.0 * counts["killed"] / tested if tested else float("nan")


def run(package: str, args: argparse.Namespace
        ) -> tuple[Counter[str], list[str], dict[str, Counter[str]], Path]:
    if not MUTMUT.is_file():
        raise SystemExit(f"mutmut not found at {MUTMUT}; install the extra: "
                         "pip install -e '.[mutation]'")
    tree = prepare(package, Path(args.source).resolve(), Path(args.work))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    names = [f"*__mutmut_*[{DIGITS[: args.sample]}]"] if args.sample < 10 else []
    cmd = [str(MUTMUT), "run", "--max-children", str(args.max_children), *names]
    print(f"[{package}] {' '.join(cmd)}  (in {tree})", flush=True)
    with open(tree / "mutmut.log", "w", encoding="utf-8") as log:
        proc = subprocess.run(cmd, cwd=tree, env=env, stdout=log, stderr=subprocess.STDOUT,
                              check=False)
    if proc.returncode != 0:
        raise SystemExit(f"[{package}] mutmut exited {proc.returncode}; see {tree / 'mutmut.log'}")
    counts, survivors, modules = tally(tree)
    return counts, survivors, modules, tree


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("package", choices=[*PACKAGES, "all"])
    ap.add_argument("--sample", type=int, default=10, choices=range(1, 11), metavar="1..10",
                    help="keep N in 10 mutants (by their number's last digit); 10 = all")
    ap.add_argument("--max-children", type=int, default=1, help="parallel mutant workers")
    ap.add_argument("--source", default=str(ROOT), help="tree to mutate (default: this one)")
    ap.add_argument("--work", default="/tmp/rink_sim-mutation", help="scratch folder")
    ap.add_argument("--report", help="also write the results as JSON here")
    args = ap.parse_args(argv)
    packages = list(PACKAGES) if args.package == "all" else [args.package]
    report = {}
    for pkg in packages:
        counts, survivors, modules, tree = run(pkg, args)
        line = ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
        print(f"[{pkg}] score {score(counts):.1f} % ({line}); sample {args.sample}/10")
        for module, c in sorted(modules.items()):
            tested = c["killed"] + c["survived"] + c["no tests"]
            if tested:
                print(f"    {module}: {c['killed']}/{tested} = {score(c):.1f} %")
        for name in survivors:
            print(f"    survived: {name}   (mutmut show {name}, in {tree})")
        report[pkg] = {"score": score(counts), "counts": dict(counts), "survivors": survivors,
                       "modules": {m: dict(c) for m, c in sorted(modules.items())},
                       "sample": f"{args.sample}/10"}
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
