"""A software prefetch the kernels can call: LLVM's ``llvm.prefetch`` as a numba intrinsic.

At N = 100 000 the held rows are scattered over tens of megabytes, and each
parent is a chain of dependent reads (its header names the robot's vertex,
the row's chunk table names that vertex's chunk, the chunk its ports): every
link a cache miss the processor cannot start before the one before it has
arrived.  A loop over parents can instead ask for the links of parents a few
iterations ahead (each stage reading what the stage before it fetched), so the
misses of many parents are in flight at once.  A prefetch is a hint: it
changes no value and cannot fault, so the results are the same bit for bit.
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def prefetch(typingctx: Any, arr: Any, i: Any, j: Any) -> Any:
    """Ask for the cache line of ``arr[i, j]`` (a 2-d array), for reading, kept in all cache levels."""
    sig = types.void(arr, i, j)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        idx = [context.cast(builder, args[k], signature.args[k], types.intp) for k in (1, 2)]
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, idx, wraparound=False, boundscheck=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                            "llvm.prefetch.p0")
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return sig, codegen
