"""Eight-lane sums for the compiled pairwise sums (numba intrinsics), the very bits of eight
scalar accumulators.

numpy's pairwise sum of a block (``pairwise_sum`` in ``loops_utils.h.src``) keeps eight
accumulators: accumulator ``j`` starts at element ``j`` and adds elements ``j + 8``,
``j + 16``, ... in turn, and the eight are then added as ``((r0 + r1) + (r2 + r3)) + ((r4 + r5)
+ (r6 + r7))``. Written as eight scalars, LLVM keeps them in eight scalar registers (numba's
code has no vector type to ask for more). Each accumulator is one lane of a vector here: one
vector load and one vector addition per eight elements, each lane's additions the same IEEE
operations in the same order, so every lane ends with its scalar accumulator's bits. No
fused multiply-add is formed: the product and the addition are separate instructions, as in the
scalar code.

Used by :func:`controllers.coverage_jit._block2` (float32 cells and their y moments) and
:func:`rink_sim.analysis.frame_jit._block` (float64). numba's on-disk cache checks only the
source file of the function it caches, so a change here must be followed by a change to those
two modules (or a cleared cache); the tests compare both kernels with numpy on every run.
"""

from __future__ import annotations

from typing import Any

from controllers.safety_jit import ENABLED

__all__ = ["ENABLED", "lanes8", "lanes8_products"]

LANES = 8
"""numpy's accumulators per block."""


def _contiguous(arr: Any, dtype: Any) -> bool:
    from numba import types

    return (isinstance(arr, types.Array) and arr.ndim == 1 and arr.layout == "C"
            and arr.dtype == dtype)


def _codegen(products: bool) -> Any:
    """The intrinsic's code: the lane sums of ``a[lo:lo + m]`` (``m`` a positive multiple of
    8), and with ``products`` those of ``a[lo + k] · y[ylo + k]``, as a flat tuple."""
    from llvmlite import ir
    from numba.core import cgutils

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        a_ty = signature.args[0]
        i64 = ir.IntType(64)
        i32 = ir.IntType(32)

        def as64(v: Any) -> Any:
            return builder.sext(v, i64) if v.type.width < 64 else v

        base = [builder.gep(context.make_array(a_ty)(context, builder, args[0]).data,
                            [as64(args[1])])]
        m = as64(args[2])
        if products:
            y_ty = signature.args[3]
            base.append(builder.gep(context.make_array(y_ty)(context, builder, args[3]).data,
                                    [as64(args[4])]))
        vec = ir.VectorType(context.get_value_type(a_ty.dtype), LANES)

        def load(ptr: Any, at: Any) -> Any:
            got = builder.load(builder.bitcast(builder.gep(ptr, [at]), vec.as_pointer()))
            got.align = a_ty.dtype.bitwidth // 8  # the array's own alignment, no more
            return got

        first = [load(p, ir.Constant(i64, 0)) for p in base]
        acc = [cgutils.alloca_once_value(builder, first[0])]
        if products:
            acc.append(cgutils.alloca_once_value(builder, builder.fmul(first[0], first[1])))
        step = ir.Constant(i64, LANES)
        with cgutils.for_range_slice(builder, step, m, step, inc=True) as (at, _):
            v = [load(p, at) for p in base]
            builder.store(builder.fadd(builder.load(acc[0]), v[0]), acc[0])
            if products:
                builder.store(builder.fadd(builder.load(acc[1]), builder.fmul(v[0], v[1])),
                              acc[1])
        out = cgutils.get_null_value(context.get_value_type(signature.return_type))
        for s, a in enumerate(acc):
            lanes = builder.load(a)
            for j in range(LANES):
                out = builder.insert_value(
                    out, builder.extract_element(lanes, ir.Constant(i32, j)), s * LANES + j)
        return out

    return codegen


def _lanes8(typingctx: Any, a: Any, lo: Any, m: Any) -> Any:
    """``lanes8(a, lo, m)``: numpy's eight block accumulators of ``a[lo:lo + m]``, a
    C-contiguous float32 or float64 array and ``m`` a positive multiple of 8 (not checked: the
    caller's), as an 8-tuple."""
    from numba import types

    if not any(_contiguous(a, t) for t in (types.float32, types.float64)):
        return None
    return types.UniTuple(a.dtype, LANES)(a, lo, m), _codegen(False)


def _lanes8_products(typingctx: Any, a: Any, lo: Any, m: Any, y: Any, ylo: Any) -> Any:
    """``lanes8_products(a, lo, m, y, ylo)``: :func:`lanes8` of ``a`` and, in the same pass, of
    the products ``a[lo + k] · y[ylo + k]`` (formed in ``a``'s type, rounded before they are
    added), as a 16-tuple: the eight sums, then the eight product sums."""
    from numba import types

    if not any(_contiguous(a, t) and _contiguous(y, t) for t in (types.float32, types.float64)):
        return None
    return types.UniTuple(a.dtype, 2 * LANES)(a, lo, m, y, ylo), _codegen(True)


def _unavailable(*args: Any) -> Any:  # pragma: no cover - without numba nothing calls it
    raise RuntimeError("the eight-lane sums need numba")


lanes8: Any = _unavailable
"""The intrinsic of :func:`_lanes8` (compiled code only)."""
lanes8_products: Any = _unavailable
"""The intrinsic of :func:`_lanes8_products` (compiled code only)."""
if ENABLED:
    from numba.extending import intrinsic

    lanes8 = intrinsic(_lanes8)
    lanes8_products = intrinsic(_lanes8_products)
