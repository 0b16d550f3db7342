"""tools/floor.py's pieces against hand-computed cases: the speed clip, the causal chaser and the
speed-constrained smoothing."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_SPEC = importlib.util.spec_from_file_location(
    "floor_tool", Path(__file__).resolve().parents[2] / "tools" / "floor.py")
assert _SPEC is not None and _SPEC.loader is not None
floor = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(floor)


def test_feasible_clips_each_step_and_pins_the_start() -> None:
    x = np.array([[[9.0, 9.0]], [[3.0, 4.0]], [[3.0, 4.0]], [[3.0, 4.5]]])
    out = floor._feasible(x, np.zeros((1, 2)), 2.0)
    # from the origin towards (3, 4) (length 5): 2, then 4 along (0.6, 0.8), then the last
    # point, 1.43 m away, reached
    np.testing.assert_allclose(out[:, 0], [[0, 0], [1.2, 1.6], [2.4, 3.2], [3.0, 4.5]])
    assert np.hypot(*np.diff(out[:, 0], axis=0).T).max() <= 2.0 + 1e-12


def test_chaser_steps_straight_at_the_killer_then_sits_on_it() -> None:
    real = np.full((7, 1, 2), [[1.0, 0.0]])
    x = floor.chaser(real, np.zeros((1, 2)), 0.25)
    np.testing.assert_allclose(x[:, 0, 0], [0, 0.25, 0.5, 0.75, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(floor._score(x, real), [1, 0.75, 0.5, 0.25, 0, 0, 0], atol=1e-12)


def test_chaser_takes_the_nearer_killer_and_holds_the_spare_defender() -> None:
    real = np.array([[[0.0, 1.0], [np.nan, np.nan]]] * 3)
    x0 = np.array([[0.0, 0.0], [5.0, 5.0]])
    x = floor.chaser(real, x0, 10.0)
    np.testing.assert_allclose(x[1:], [[[0.0, 1.0], [5.0, 5.0]]] * 2)


@pytest.mark.parametrize("step", [0.1, 0.25])
def test_smooth_reaches_a_far_target_at_full_speed(step: float) -> None:
    # one defender, the target 1 m away from frame 1 on: the best path runs straight at it at the
    # speed limit (each frame as near as the limit allows), then stays on it
    k_n = 30
    target = np.full((k_n, 2), [1.0, 0.0])
    w = np.ones(k_n)
    x = floor._smooth(target, w, np.zeros(2), step, np.zeros((k_n, 2)), iters=600)
    x = floor._feasible(x[:, None], np.zeros((1, 2)), step)[:, 0]
    want = np.minimum(np.arange(k_n) * step, 1.0)
    np.testing.assert_allclose(x[:, 0], want, atol=0.02)
    np.testing.assert_allclose(x[:, 1], 0.0, atol=0.02)


def test_smooth_leaves_a_slow_target_alone() -> None:
    # a target moving at half the limit is followed exactly
    k_n = 40
    target = np.stack([np.arange(k_n) * 0.05, np.zeros(k_n)], axis=1)
    x = floor._smooth(target, np.ones(k_n), np.zeros(2), 0.1, np.zeros((k_n, 2)), iters=400)
    np.testing.assert_allclose(x, target, atol=1e-3)
