"""Fixtures shared by the metrics' tests."""

from __future__ import annotations

import pytest

from controllers.density import DensityGrid
from controllers.params import Params
from rink_sim.analysis.frame_terms import CoverageFrames
from rink_sim.sim.rink import Rink


@pytest.fixture(scope="module")
def cover() -> CoverageFrames:
    """The metrics' grid terms on the paper rink at the paper's parameters."""
    prm = Params()
    rink = Rink.from_preset("paper")
    geom = rink.density_geometry(prm)
    return CoverageFrames(DensityGrid(rink.outline, prm, geom), geom)


def has_c_compiler() -> bool:
    """Whether numba's pycc can build here (it compiles a small C wrapper)."""
    import shutil
    import sysconfig

    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return any(shutil.which(c) for c in (cc, "cc", "gcc", "clang"))


@pytest.fixture(scope="session")
def ahead_kernel():
    """The grid kernel compiled ahead of time (rink_sim.aot), loaded as the metrics process
    loads it: built once into numba's cache folder (the suite's, under .venv) when missing."""
    from controllers import safety_jit
    from rink_sim.analysis import frame_aot
    from rink_sim.analysis.frame_terms import ahead_of_time

    if not safety_jit.ENABLED:
        pytest.skip("numba is not installed: no ahead-of-time kernel")
    if not has_c_compiler():
        pytest.skip("no C compiler: the metrics process uses numba's JIT kernel instead")
    path = ahead_of_time()
    assert path is not None, "the ahead-of-time build failed: see its .failed file"
    return frame_aot.load(path)


@pytest.fixture(scope="session")
def ahead_or_none(request):
    """:func:`ahead_kernel`, or None where there is none to build (no numba's JIT, no C
    compiler): the tests that compare it too still check numba's kernel there."""
    from controllers import safety_jit

    if not (safety_jit.ENABLED and has_c_compiler()):
        return None
    return request.getfixturevalue("ahead_kernel")
