"""numba's start-up in a worker process: its kernels loaded without importing scipy.

numba's first kernel of a process sets up its compiler's target, and on the way imports
``scipy.linalg`` to see whether its ``np.dot`` may call a BLAS: ~0.15 s of start-up (scipy,
its linear algebra and their shared libraries). The drawing process
(:mod:`rink_sim.render.drawworker`) and the metrics process (:mod:`rink_sim.runs.metricworker`)
load kernels that call no BLAS, on a run's critical path. Inside :func:`no_scipy`, scipy
cannot be imported, so numba finds no BLAS at once; afterwards scipy imports as usual (the
ghosts' matching and the metrics' near-tie assignment use ``scipy.optimize``).

numba remembers that it found no BLAS: a kernel *compiled* later in the same process could not
use ``np.dot``. Only processes whose kernels call no BLAS may load them this way.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any


class NoScipy:
    """An import finder that says scipy is not there (:func:`no_scipy`)."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> None:
        if name == "scipy" or name.startswith("scipy."):
            raise ModuleNotFoundError(f"no scipy while the kernels load: {name}", name=name)


@contextlib.contextmanager
def no_scipy() -> Iterator[None]:
    """Inside the block scipy cannot be imported (a module already imported stays usable)."""
    finder = NoScipy()
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)
