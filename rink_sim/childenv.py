"""The environment a worker process of ours starts with: this very ``rink_sim`` first on its path.

The drawing process (:mod:`rink_sim.render.drawspawn`), the metrics process
(:mod:`rink_sim.runs.metricproc`) and the ahead-of-time builder (:mod:`rink_sim.aot`) run as
``python -P -m ...``: ``-P`` keeps the folder the run started in off the path, and
:data:`ROOT` goes first instead, so a child imports the ``rink_sim`` and ``controllers`` its
parent runs, whatever folder that is and whatever else ``PYTHONPATH`` holds.
"""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The folder holding ``rink_sim`` and ``controllers``: first on a child's import path."""

BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""The variables that size a BLAS or OpenMP thread pool."""


def child_env(one_blas_thread: bool = True) -> dict[str, str]:
    """This process's environment with :data:`ROOT` first on ``PYTHONPATH``; with
    ``one_blas_thread``, one BLAS thread unless the user set otherwise (a child has one core,
    or calls no BLAS at all: no idle thread pool)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    if one_blas_thread:
        for var in BLAS_VARS:
            env.setdefault(var, "1")
    return env
