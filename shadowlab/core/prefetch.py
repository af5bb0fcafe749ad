"""A cache-prefetch hint for kernels whose next irregular read is known early.

:func:`prefetch` is a Numba intrinsic that emits LLVM's ``llvm.prefetch`` (x86
``prefetcht0``) for one element of a C-contiguous array: the cache line starts coming
from memory while the kernel works on what it already has. It reads nothing into the
program and cannot fault (a prefetch of any address is only a hint), so it changes no
result, only when a later load finds its line in the cache.
"""
from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def prefetch(typingctx, array, index):
    """Hint that ``array.flat[index]`` (a C-contiguous array of any rank; ``index`` an integer
    flat element index, not checked) will be read soon: a no-op for the program's values."""
    if not isinstance(array, types.Array) or array.layout != "C" or not isinstance(index, types.Integer):
        return None
    sig = types.void(array, index)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        offset = context.cast(builder, args[1], signature.args[1], types.intp)
        # One declaration per module whatever the element type: the address as a byte pointer.
        ptr = builder.bitcast(builder.gep(ary.data, [offset]), ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [ptr.type, i32, i32, i32]),
                                            "llvm.prefetch.p0")
        # (address, 0: read, 3: keep in every cache level, 1: data cache)
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen
