"""Views of arrays for compiled drivers, without the reference counting numba adds.

numba counts references to an array's memory with atomic instructions every time a view of
it is made or handed to a function; in the compiled whole-flight driver that was a quarter of
a tick's cost (measured with perf, numba 0.68). A driver that holds its arguments for the
whole call can hand its kernels ``unowned`` views instead: same memory, same layout, same
type (so the kernels' compiled code is the same), but no owner to count.
"""

from __future__ import annotations

from numba import types
from numba.extending import intrinsic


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
