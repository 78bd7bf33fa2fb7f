"""A view of part of a buffer as a C-contiguous array, for the kernels: ``carve(buf, offset, shape)``.

The kernels take the store as a few flat buffers (each array argument of a
compiled call costs numba ~60-85 ns of checks) and cut their arrays out of
them at every call.  Cut by numba's own slice and ``reshape``, each array cost
~17 ns (the reshape checks the size and walks a generic path), and carried a
reference to its buffer: every view, every row of one taken in a kernel
(``bi[0]``) and every array passed to a helper then raised and dropped the
buffer's reference count, an atomic instruction each.  At N = 1 those atomics
(``NRT_incref``/``NRT_decref``) were two thirds of a step's compiled time.

``carve`` only fills in the array's data pointer, shape and C strides, and
borrows the buffer: the view holds no reference (numba skips the counting of
an array without one), so it is valid only while its buffer is, which within
one kernel call it is (the buffer is an argument).  It checks nothing either:
:func:`~.fast._cut` checks the bounds.  A carved array must never be returned
to Python (it would not keep its buffer alive): Python cuts its own views
(:func:`~.fast._cut_all`).
"""

from __future__ import annotations

from typing import Any

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import populate_array


@intrinsic
def carve(typingctx: Any, buf: Any, offset: Any, shape: Any) -> Any:
    """``buf[offset : offset + prod(shape)].reshape(shape)``, borrowed and unchecked; ``buf`` a 1-d
    C-contiguous array, ``offset`` in its items, ``shape`` a tuple of integers."""
    if not isinstance(buf, types.Array) or buf.ndim != 1 or buf.layout != "C":
        return None
    nd = len(shape)
    retty = types.Array(buf.dtype, nd, "C")
    sig = retty(buf, offset, shape)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        bufty, offty, shapety = signature.args
        src = context.make_array(bufty)(context, builder, args[0])
        dims = [context.cast(builder, d, t, types.intp)
                for d, t in zip(cgutils.unpack_tuple(builder, args[2], nd), shapety)]
        start = context.cast(builder, args[1], offty, types.intp)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(bufty.dtype)))
        strides = [itemsize] * nd
        for k in range(nd - 2, -1, -1):  # C order: each stride the next one times the next extent
            strides[k] = builder.mul(strides[k + 1], dims[k + 1])
        out = context.make_array(retty)(context, builder)
        populate_array(out, data=builder.gep(src.data, [start]), shape=dims, strides=strides, itemsize=itemsize,
                       meminfo=None)  # borrowed: no reference to count
        return out._getvalue()

    return sig, codegen


@intrinsic
def borrow(typingctx: Any, arr: Any) -> Any:
    """``arr`` itself, borrowed as :func:`carve`'s views are (no reference to count): for the arrays a
    kernel takes as arguments and hands on to its helpers."""
    if not isinstance(arr, types.Array):
        return None
    sig = arr(arr)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        src = context.make_array(arr)(context, builder, args[0])
        out = context.make_array(arr)(context, builder)
        populate_array(out, data=src.data, shape=src.shape, strides=src.strides, itemsize=src.itemsize,
                       meminfo=None)
        return out._getvalue()

    return sig, codegen
