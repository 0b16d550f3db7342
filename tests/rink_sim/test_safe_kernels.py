"""The safe defence says when a run must first compile the safety QP's kernels."""

from __future__ import annotations

import pytest

from controllers import safety_jit
from controllers.params import Params
from rink_sim.defences import safe
from rink_sim.sim.defence import PaperDefence
from rink_sim.sim.rink import Rink, RinkPreset

pytestmark = pytest.mark.skipif(not safety_jit.ENABLED, reason="numba is not installed")


@pytest.mark.parametrize("cached", [False, True])
def test_a_run_says_when_it_compiles_the_kernels(monkeypatch, caplog, cached):
    from controllers import safety_frame

    index = {("sig",): "entry"} if cached else {}
    monkeypatch.setattr(safety_frame.frame._cache._cache_file, "_load_index", lambda: index)
    assert safe.kernels_cached() is cached
    rink = Rink.from_preset(RinkPreset.PAPER)
    with caplog.at_level("WARNING", logger="rink_sim.defences.safe"):
        safe.SafeDefence(PaperDefence(rink, Params()), rink, Params())
    assert ("compiling the safety QP's kernels" in caplog.text) is not cached
