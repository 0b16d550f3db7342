"""Does the suite notice when the code ignores a parameter? One pytest run per field.

For each :class:`~controllers.params.Params`, :class:`~rink_sim.sim.world.WorldParams` and
:class:`~rink_sim.sim.skater.SkaterParams` (``physics.skating.NAME``) field,
run the chosen tests with :mod:`tools.param_fault` making the code read that field's default
whatever it was given, and report whether the tests caught it (some test failed) or missed it.

    python tools/param_faults.py                         # every field, the wiring tests
    python tools/param_faults.py k sigma2 physics.tau    # some fields
    python tools/param_faults.py physics.skating.a_edge  # a skater-model field
    python tools/param_faults.py --tests tests           # against the whole suite (slow)

Exit status 1 if any fault was missed. Not part of CI: `make faults` runs it.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from controllers.params import Params  # noqa: E402
from rink_sim.sim.skater import SkaterParams  # noqa: E402
from rink_sim.sim.world import WorldParams  # noqa: E402

WIRING_TESTS = [
    "tests/controllers/test_params_wiring.py",
    "tests/controllers/test_params_wiring_alg4.py",
    "tests/rink_sim/test_physics_params.py",
    "tests/rink_sim/test_params_runs.py",
    "tests/rink_sim/test_skating_params.py",
    "tests/rink_sim/test_skater_runs.py",
]


def all_fields() -> list[str]:
    return ([f.name for f in dataclasses.fields(Params)]
            + [f"physics.{f.name}" for f in dataclasses.fields(WorldParams)]
            + [f"physics.skating.{f.name}" for f in dataclasses.fields(SkaterParams)])


def run_one(field: str, tests: list[str]) -> tuple[bool, float]:
    env = dict(os.environ, RINK_SIM_IGNORE=field, PYTHONPATH=str(ROOT),
               PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
         "-p", "tools.param_fault", *tests],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False,
    )
    if proc.returncode not in (0, 1):
        raise SystemExit(f"pytest exited {proc.returncode} for {field} (not a test failure)")
    return proc.returncode == 1, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fields", nargs="*",
                    help="fields to ignore (default: all; physics.NAME, physics.skating.NAME)")
    ap.add_argument("--tests", nargs="+", default=WIRING_TESTS, help="test paths to run")
    args = ap.parse_args(argv)
    known = all_fields()
    fields = args.fields or known
    bad = sorted(set(fields) - set(known))
    if bad:
        ap.error(f"unknown field(s) {bad}; allowed {known}")
    missed = []
    for f in fields:
        caught, secs = run_one(f, args.tests)
        print(f"{f:28s} {'caught' if caught else 'MISSED'}  ({secs:.1f} s)", flush=True)
        if not caught:
            missed.append(f)
    print(f"{len(fields) - len(missed)}/{len(fields)} faults caught"
          + (f"; missed: {', '.join(missed)}" if missed else ""))
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
