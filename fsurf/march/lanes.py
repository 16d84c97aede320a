"""A packet of rays, each at its own t → F, ∇F and ∇F·d per lane, by one packet kernel call.

A marcher that steps many rays together keeps each ray's state in a lane:
structure-of-arrays (one float64[::1] per quantity, so loops over lanes
vectorise), lanes 0 … n−1 in use. `sample` evaluates the packet kernel
(fsurf.kernels.packet) at o + t d for every lane in one call, so the
kernel's vector loop runs over the packet and the cost of calling it through
a first-class function is paid once per packet, not once per point. Per-ray
work that is not a plain step (refinement, dips, domain edges, poles) stays
with the point kernel, one ray at a time.

`Lanes` (a tuple of arrays made by `lanes`) is what fsurf.march.robust's
packet marcher uses, and what any marcher that steps rays can reuse: fill a
lane with `admit`, call `sample`, read `f`, `gx`, `gy`, `gz`, `g` per lane.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

from fsurf.jitcache import borrowing

_jit = functools.partial(njit, nogil=True, error_model="numpy")

LANES = 64  # rays stepped together: enough for the vector loop, few enough that a tile's rays stay near one another

# the arrays of a packet of lanes, in this order (all float64[::1] of LANES values)
RAY = ("ox", "oy", "oz", "dx", "dy", "dz")  # the lane's ray
SAMPLE = ("t", "x", "y", "z", "f", "gx", "gy", "gz", "g")  # where it is sampled, and F, ∇F, ∇F·d there


@intrinsic
def borrowed(typingctx, array):
    """`array` without its reference count: a view that calls and indexing can pass around for free.

    numba counts references to an array with atomic instructions each time a
    view of it is made or it is passed to a call that is not inlined; in a
    loop over lanes that costs more than the arithmetic. The caller must hold
    the array itself (`keep`) for as long as the borrowed view is used.
    """

    def codegen(context, builder, signature, args):
        view = context.make_array(signature.args[0])(context, builder, args[0])
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        return view._getvalue()

    return array(array), codegen


@intrinsic
def keep(typingctx, value):
    """Nothing, but `value` (an array, a tuple of them) is used here: it outlives the borrowed views made of it."""

    def codegen(context, builder, signature, args):
        return context.get_dummy_value()

    return types.none(value), codegen


@_jit(inline="always")
def borrowed_lanes(lane):
    """Every array of a lane tuple, `borrowed`."""
    return (
        borrowed(lane[0]), borrowed(lane[1]), borrowed(lane[2]), borrowed(lane[3]), borrowed(lane[4]),
        borrowed(lane[5]), borrowed(lane[6]), borrowed(lane[7]), borrowed(lane[8]), borrowed(lane[9]),
        borrowed(lane[10]), borrowed(lane[11]), borrowed(lane[12]), borrowed(lane[13]), borrowed(lane[14]),
    )  # fmt: skip


@_jit(inline="always")
def lanes(size):
    """Fresh lane arrays for `size` lanes: the ray (ox … dz), then the sample (t, x, y, z, f, gx, gy, gz, g)."""
    return (
        np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size),
        np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size),
        np.empty(size), np.empty(size), np.empty(size),
    )  # fmt: skip


@_jit(inline="always")
def admit(lane, k, ox, oy, oz, dx, dy, dz, t):
    """Put the ray o + t d in lane k, to be sampled at t."""
    lane[0][k], lane[1][k], lane[2][k] = ox, oy, oz
    lane[3][k], lane[4][k], lane[5][k] = dx, dy, dz
    lane[6][k] = t


@_jit(inline="always")
def move(lane, source, k):
    """Lane `source` into lane k (its ray and its sample), when lane k is done and no ray is left to take its place."""
    for a in range(15):
        lane[a][k] = lane[a][source]


@borrowing
def sample(packet, p, lane, n):
    """F, ∇F and ∇F·d at o + t d for lanes 0 … n−1, by one call of the packet kernel.

    The points are formed as the point marchers' `at` forms them (o + t·d per
    axis), so a lane's sample is where the scalar march would sample.
    """
    ox, oy, oz, dx, dy, dz, t, x, y, z, f, gx, gy, gz, g = lane
    for k in range(n):
        x[k] = ox[k] + t[k] * dx[k]
        y[k] = oy[k] + t[k] * dy[k]
        z[k] = oz[k] + t[k] * dz[k]
    packet(x[:n], y[:n], z[:n], p, f[:n], gx[:n], gy[:n], gz[:n])
    for k in range(n):
        g[k] = gx[k] * dx[k] + gy[k] * dy[k] + gz[k] * dz[k]
