"""The metrics' grid kernel compiled ahead of time, as the metrics process loads it: no numba.

:data:`rink_sim.analysis.frame_jit.AHEAD` describes the build (:mod:`rink_sim.aot`); this
module, which imports neither numba nor :mod:`~rink_sim.analysis.frame_jit`, loads the built
file (:func:`load`) and wraps it (:class:`Checked`) so that its ``grid_terms`` refuses
arguments of another type or layout.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

import numpy as np

GRID_TERMS_ARGS = ((np.float32, 2), (np.float64, 1), (np.float64, 1), None, (np.float64, 2),
                   (np.int64, 2), None, (np.float64, 2), (np.float64, 1), (np.float64, 1),
                   (np.float64, 1))
""":func:`rink_sim.analysis.frame_jit.grid_terms`' arguments as compiled ahead of time: the
(dtype, dimensions) of each C-contiguous array, None for a float."""


class Checked:
    """``module`` (the ahead-of-time build) with its ``grid_terms`` refusing arguments of other
    types: pycc's compiled function checks only each array's item size, so an array of another
    type or layout would be read as the wrong numbers (or crash), where numba's JIT compiles
    another version. A TypeError names the argument instead (~1 us a call)."""

    def __init__(self, module: ModuleType) -> None:
        self.module = module
        self.__name__ = module.__name__
        self.__file__ = getattr(module, "__file__", None)

    def grid_terms(self, *args: Any) -> tuple[float, float, float, float]:
        if len(args) != len(GRID_TERMS_ARGS):
            raise TypeError(f"grid_terms: {len(args)} arguments; allowed "
                            f"{len(GRID_TERMS_ARGS)}")
        for i, (a, want) in enumerate(zip(args, GRID_TERMS_ARGS, strict=True)):
            if want is None:
                continue
            if not (isinstance(a, np.ndarray) and a.dtype == want[0] and a.ndim == want[1]
                    and a.flags.c_contiguous):
                raise TypeError(f"grid_terms: argument {i} is "
                                f"{getattr(a, 'dtype', type(a).__name__)} "
                                f"{getattr(a, 'shape', '')}; allowed a C-contiguous "
                                f"{np.dtype(want[0])} array of {want[1]} dimensions")
        return self.module.grid_terms(*args)  # type: ignore[no-any-return]


def load(path: str | os.PathLike[str]) -> Checked:
    """The module at ``path`` (:func:`rink_sim.aot.load`), checked. Raises ImportError."""
    from rink_sim import aot

    return Checked(aot.load(path))
