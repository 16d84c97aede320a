"""The one numba signature of each kind of generated kernel, as the text the generators print and as numba types.

Every generated kernel of a kind has the same signature, so the compiled
marchers take it as a first-class function (`types.FunctionType`) and are
compiled once per machine, not once per equation. `runtime_array` builds the
`p` they all read: parameter values, then the offsets of the data blocks
(fourier() terms, tables of monomials), then the blocks.
"""

from __future__ import annotations

import numpy as np
from numba import types

from fsurf.errors import FsurfError

# surface(x, y, z, p) -> (F, dF/dx, dF/dy, dF/dz)
SURFACE_SIGNATURE = "UniTuple(float64, 4)(float64, float64, float64, float64[::1])"
# interval(xlo, xhi, ylo, yhi, zlo, zhi, p) -> bounds of F, dF/dx, dF/dy, dF/dz over the box
INTERVAL_SIGNATURE = "UniTuple(float64, 8)(float64, float64, float64, float64, float64, float64, float64[::1])"
# surface_packet(xs, ys, zs, p, f, fx, fy, fz): F, dF/dx, dF/dy, dF/dz at every point of a packet, written into f, ...
PACKET_SIGNATURE = "void(" + ", ".join(["float64[::1]"] * 8) + ")"
# along_ray(bx, by, bz, dx, dy, dz, p, c) -> sum of |terms|; c[k] = coefficient of s^k of F(b + s d)
ALONG_SIGNATURE = "float64(float64, float64, float64, float64, float64, float64, float64[::1], float64[::1])"

surface_type = types.FunctionType(
    types.UniTuple(types.float64, 4)(types.float64, types.float64, types.float64, types.float64[::1])
)
interval_type = types.FunctionType(types.UniTuple(types.float64, 8)(*([types.float64] * 6), types.float64[::1]))
along_type = types.FunctionType(types.float64(*([types.float64] * 6), types.float64[::1], types.float64[::1]))
packet_signature = types.void(*[types.float64[::1]] * 8)
packet_type = types.FunctionType(packet_signature)


def runtime_array(parameters: tuple[str, ...], values: dict[str, float], blocks: list) -> np.ndarray:
    """A kernel's `p`: the parameters' values in its order, then each data block's offset, then the blocks."""
    missing = [name for name in parameters if name not in values]
    if missing:
        raise FsurfError(f"parameter '{missing[0]}' has no value")
    scalars = [float(values[n]) for n in parameters]
    if not blocks:
        return np.array(scalars or [0.0], dtype=np.float64)
    offsets = len(scalars) + len(blocks) + np.cumsum([0] + [len(b) for b in blocks[:-1]])
    return np.concatenate([np.array(scalars, dtype=np.float64), offsets.astype(np.float64), *blocks])


class FunctionPointer:
    """A compiled kernel as a first-class function argument, its numba type and machine address found once.

    Handed a dispatcher where a compiled function takes a FunctionType, numba
    converts it on every call, in Python: about 50 µs a kernel, and the
    certified marcher makes a hundred calls an image, each with three or four
    kernels, all holding the GIL. numba reads this object's `_numba_type_`
    and `__wrapper_address__` (the kernel's C wrapper, the address its own
    conversion finds) as they are, for the same call.
    """

    def __init__(self, dispatcher, function_type: types.FunctionType):
        compiled = dispatcher.overloads[function_type.signature.args]
        self._address = compiled.library.get_pointer_to_function(compiled.fndesc.llvm_cfunc_wrapper_name)
        self._numba_type_ = function_type
        self.dispatcher = dispatcher  # holds the machine code the address points into

    def __wrapper_address__(self) -> int:
        return self._address

    def signature(self):
        return self._numba_type_.signature


def pointer(function, function_type: types.FunctionType):
    """`function` (a dispatcher compiled for `function_type`'s signature) as a FunctionPointer; None stays None,
    and anything numba cannot address that way is handed on as it is (numba converts it, slowly)."""
    if function is None or isinstance(function, FunctionPointer):
        return function
    try:
        made = FunctionPointer(function, function_type)
    except (AttributeError, KeyError, TypeError):
        return function
    return made if made._address else function
