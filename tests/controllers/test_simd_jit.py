"""controllers.simd_jit's lanes are numpy's eight block accumulators, bit for bit.

The reference is the definition written out in scalars (numpy float32 / float64 scalar
arithmetic is one IEEE operation per ``+`` and ``*``): accumulator ``j`` starts at element
``j`` and adds ``j + 8``, ``j + 16``, ... in turn; the products are rounded to the array's type
before they are added. Values span ~10 orders of magnitude, so any other order or a fused
multiply-add changes the last bits.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import simd_jit

pytestmark = pytest.mark.skipif(not simd_jit.ENABLED, reason="numba is not installed")


def reference(a: np.ndarray, lo: int, m: int, y: np.ndarray | None = None, ylo: int = 0
              ) -> tuple:
    r = [a[lo + j] for j in range(8)]
    q = [a[lo + j] * y[ylo + j] for j in range(8)] if y is not None else []
    for k in range(8, m, 8):
        for j in range(8):
            r[j] = r[j] + a[lo + k + j]
            if y is not None:
                q[j] = q[j] + a[lo + k + j] * y[ylo + k + j]
    return tuple(r + q)


@pytest.fixture(scope="module")
def kernels():
    from controllers.safety_jit import njit

    @njit
    def lanes(a, lo, m):
        return simd_jit.lanes8(a, lo, m)

    @njit
    def products(a, lo, m, y, ylo):
        return simd_jit.lanes8_products(a, lo, m, y, ylo)

    return lanes, products


def wide(rng: np.random.Generator, n: int, dtype) -> np.ndarray:
    return (rng.random(n) * 10.0 ** rng.uniform(-5, 5, n)).astype(dtype)


def bits(values: tuple) -> bytes:
    """Exact: a float32 widens to float64 without rounding."""
    return np.array(values, dtype=np.float64).tobytes()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_every_length_and_offset_of_a_block(kernels, dtype):
    lanes, products = kernels
    rng = np.random.default_rng(11)
    a, y = wide(rng, 300, dtype), rng.uniform(-30, 30, 300).astype(dtype)
    for m in range(8, 137, 8):
        for lo in range(0, 11):
            got = lanes(a, lo, m)
            assert bits(got) == bits(reference(a, lo, m)), (m, lo)
            ylo = (lo * 7) % 13
            assert bits(products(a, lo, m, y, ylo)) == bits(reference(a, lo, m, y, ylo))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(0, 20), st.integers(0, 20), st.integers(0, 2**32 - 1),
       st.sampled_from([np.float32, np.float64]))
def test_lanes_hypothesis(kernels, blocks, lo, ylo, seed, dtype):
    lanes, products = kernels
    rng = np.random.default_rng(seed)
    m = 8 * blocks
    a = wide(rng, lo + m + 3, dtype)
    y = rng.uniform(-30, 30, ylo + m + 3).astype(dtype)
    assert bits(lanes(a, lo, m)) == bits(reference(a, lo, m))
    assert bits(products(a, lo, m, y, ylo)) == bits(reference(a, lo, m, y, ylo))


def test_arrays_it_cannot_load_are_a_typing_error(kernels):
    from numba.core.errors import TypingError

    lanes, products = kernels
    with pytest.raises(TypingError):
        lanes(np.zeros(16, np.int64), 0, 8)  # not a float array
    with pytest.raises(TypingError):
        lanes(np.zeros(32)[::2], 0, 8)  # not contiguous
    with pytest.raises(TypingError):
        products(np.zeros(16, np.float32), 0, 8, np.zeros(16), 0)  # mixed types
