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
