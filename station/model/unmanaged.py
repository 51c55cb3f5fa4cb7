"""Arrays without a reference count, for the compiled kernels' inner loops.

Every numba array carries a pointer to its memory's reference count (a "meminfo"), and numba
counts up and down with an atomic instruction wherever an array is bound to a name, taken from a
tuple, sliced or passed to a function: ~100 times per evaluation of the exact dynamics
(station.model.exact). Measured with perf on 2026-12-22's machine, NRT_incref and NRT_decref took
43 % of that evaluation's time, and in the threaded kernels (station.model.propagate,
station.model.forcing) both cores count on the same shared arrays' counters, a cache line that
moves between them at every count.

An array made by numba.carray from a raw address has no meminfo: counting it is a test of a null
pointer. `borrow` gives such a view of an array for as long as its owner lives, and `view` carves
one out of a buffer. The rule that keeps this safe: a borrowed array never outlives its owner and
never leaves the kernel that borrowed it. A kernel borrows its own arguments (its caller holds
them for the whole call) and the work arrays of station.model.exact._work, whose tuple holds their
buffer; a function that owns such a tuple passes it on, and reads its arrays through it (numba
frees a variable after its last use, so a view kept past the tuple's last use would dangle).

No arithmetic changes: the results are the same, bit for bit (tests/test_exact.py).
"""
from __future__ import annotations

import numba
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload


@intrinsic
def _pointer(typingctx, address):
    """The void pointer at an integer address (numba.carray's first argument)."""
    if not isinstance(address, types.Integer):
        return None
    sig = types.voidptr(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return sig, codegen


def borrow(a):
    """A view of the array a without a reference count (compiled code; in Python, a itself)."""
    return a


@overload(borrow)
def _borrow(a):
    if isinstance(a, types.Array) and a.layout == "C":
        def impl(a):
            return numba.carray(_pointer(a.ctypes.data), a.shape, a.dtype)
        return impl
    return lambda a: a   # not C-contiguous: the array itself, counted


@numba.njit(cache=True)
def view(buf, offset, shape):
    """The C-contiguous array of `shape` at element `offset` of the 1-D C-contiguous buffer buf,
    without a reference count (buf must outlive it; no bounds check beyond the caller's)."""
    return numba.carray(_pointer(buf.ctypes.data + offset * buf.itemsize), shape, buf.dtype)


__all__ = ["borrow", "view"]
