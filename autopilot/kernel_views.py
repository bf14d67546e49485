"""Views of arrays for compiled drivers, without the reference counting numba adds.

numba counts references to an array's memory with atomic instructions every time a view of
it is made or handed to a function; in the compiled whole-flight driver that was a quarter of
a tick's cost (measured with perf, numba 0.68). A driver that holds its arguments for the
whole call can hand its kernels ``unowned`` views instead: same memory, same layout, same
type (so the kernels' compiled code is the same), but no owner to count. ``matrix`` makes
the 2-D views of the kernels' blocks without numba's general reshape.
"""

from __future__ import annotations

from numba import types
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic
from numba.np.arrayobj import populate_array


@intrinsic
def unowned(typingctx, arr):  # noqa: ANN001, ANN201 (a numba intrinsic)
    """``arr`` without its owner (meminfo): views of it and calls with it count nothing.
    Only for arrays that the caller keeps alive for as long as the view is used."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        src = context.make_array(arr)(context, builder, value=args[0])
        view = context.make_array(arr)(context, builder)
        for name in ("nitems", "itemsize", "data", "shape", "strides", "parent"):
            setattr(view, name, getattr(src, name))
        view.meminfo = context.get_constant_null(types.MemInfoPointer(arr.dtype))
        return view._getvalue()

    return arr(arr), codegen


@intrinsic(prefer_literal=True)
def matrix(typingctx, flat, rows, cols):  # noqa: ANN001, ANN201 (a numba intrinsic)
    """``flat.reshape((rows, cols))`` for a contiguous 1-D ``flat`` of rows * cols items and
    literal ``rows``, ``cols``: the same view (same type, same owner), made in place, where
    numba's reshape calls a C helper for every view (~20 ns; a tick makes seven)."""
    if not (isinstance(flat, types.Array) and flat.ndim == 1 and flat.layout == "C"
            and isinstance(rows, types.IntegerLiteral) and isinstance(cols, types.IntegerLiteral)):
        return None
    shape = (rows.literal_value, cols.literal_value)
    result = types.Array(flat.dtype, 2, "C")

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        src = context.make_array(flat)(context, builder, value=args[0])
        view = context.make_array(result)(context, builder)
        itemsize = context.get_abi_sizeof(context.get_data_type(flat.dtype))
        intp = lambda v: context.get_constant(types.intp, v)  # noqa: E731
        populate_array(view, data=src.data, shape=[intp(shape[0]), intp(shape[1])],
                       strides=[intp(shape[1] * itemsize), intp(itemsize)],
                       itemsize=src.itemsize, meminfo=src.meminfo, parent=src.parent)
        return impl_ret_borrowed(context, builder, result, view._getvalue())

    return result(flat, rows, cols), codegen
