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
