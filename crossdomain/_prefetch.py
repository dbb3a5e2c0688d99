"""Cache-line prefetch hints for numba kernels (``llvm.prefetch``; no effect on results).

A kernel that walks the points in their file order and reads per-pixel images at each point's
pixel is latency-bound when the order is spatially random: every read is a cache miss, and the
branches between them keep the processor from overlapping them. Asking for the line a few
points ahead overlaps the misses (``crossdomain.geometry._zkernels``,
``crossdomain.transfer._vote_kernels``; measurements in ``benchmarks/transfer.py``).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


def _emit(builder, ptr, write):
    i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
    fn = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]), "llvm.prefetch.p0i8")
    builder.call(fn, [builder.bitcast(ptr, i8p), i32(1 if write else 0), i32(3), i32(1)])


@intrinsic
def prefetch_write(typingctx, array, index):
    """Hint that ``array[index]`` (1-D) is about to be written."""
    sig = types.void(array, index)

    def codegen(context, builder, signature, args):
        arytype = signature.args[0]
        ary = context.make_array(arytype)(context, builder, args[0])
        _emit(builder, cgutils.get_item_pointer(context, builder, arytype, ary, [args[1]], wraparound=False), True)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def prefetch_read(typingctx, array, row, col):
    """Hint that ``array[row, col]`` (the first element there of a 2-D or 3-D array) is about to
    be read."""
    sig = types.void(array, row, col)

    def codegen(context, builder, signature, args):
        arytype = signature.args[0]
        ary = context.make_array(arytype)(context, builder, args[0])
        zero = ir.Constant(ir.IntType(64), 0)
        inds = [context.cast(builder, args[1], signature.args[1], types.intp),
                context.cast(builder, args[2], signature.args[2], types.intp)] + [zero] * (arytype.ndim - 2)
        ptr = cgutils.get_item_pointer2(context, builder, data=ary.data, shape=cgutils.unpack_tuple(builder, ary.shape),
                                        strides=cgutils.unpack_tuple(builder, ary.strides), layout=arytype.layout,
                                        inds=inds, wraparound=False, boundscheck=False)
        _emit(builder, ptr, False)
        return context.get_dummy_value()

    return sig, codegen
