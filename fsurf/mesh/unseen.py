"""one block's cells + corner samples → the cells that hold surface their corners do not show, compiled.

Dual contouring reads a cell's surface from F's signs at its 8 corners, so a
part of the surface that passes between them (a shell or a tube thinner than
a cell) is lost without a trace. `unseen` looks for it in two ways, each
with interval bounds of F subdivided DEPTH levels deep and samples where the
bounds allow 0: along every lattice edge whose two ends agree in sign (a
sample of the other sign: the edge crosses the surface twice, a sheet the
corners miss), and through every cell whose 8 corners all agree (an octree
over the cell, its smallest nodes sampled at their corners and centres). A
sample of the other sign proves that surface runs through the cell unseen.
It finds such surface where it is at least 1/2^DEPTH of a cell thick (and
may find thinner); it never reports a cell that holds no surface (F undefined
counts as outside, as it does for the mesh).
fsurf.app.mesh counts these cells (`unseen` in the stats) and, with
`refine`, cuts them in half by planes across the lattice and meshes again
until there are none.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit, types

from fsurf.jitcache import borrowing, compiled_modules
from fsurf.kernels.signatures import interval_type, surface_type
from fsurf.mesh.cells import _config, _coord, _negative, _value, f_bounds, narrowed

DEPTH = 3  # levels below a cell: its smallest nodes are 1/8 of a cell a side
GROUP = 4  # cells a side of the groups whose monotone axes are found first (one interval evaluation each)


@njit(nogil=True, error_model="numpy", inline="always")
def _g_may_vanish(grid, flo, fhi, xlo, xhi, ylo, yhi, zlo, zhi):
    """Whether G may be 0 in a box where F is defined and bounded by [flo, fhi]."""
    if grid[9] != 0.0:  # with the cap G = max(F, d), d ≤ 0 in the box and 0 on its faces
        on_face = xlo <= grid[0] or ylo <= grid[1] or zlo <= grid[2] or xhi >= grid[3] or yhi >= grid[4]
        return flo <= 0.0 and (fhi >= 0.0 or on_face or zhi >= grid[5])
    return flo <= 0.0 <= fhi


@borrowing
def _may_hold_box(interval, slope, params, grid, xlo, xhi, ylo, yhi, zlo, zhi):
    """Whether G may be 0 in the box (fsurf.mesh.cells._may_hold for a box of any size, narrowed as there)."""
    flo, fhi = f_bounds(interval, slope, True, params, xlo, xhi, ylo, yhi, zlo, zhi)
    if not (flo <= fhi):
        return False  # undefined everywhere in the box
    return _g_may_vanish(grid, flo, fhi, xlo, xhi, ylo, yhi, zlo, zhi)


@borrowing
def _hold_monotone(interval, slope, params, grid, xlo, xhi, ylo, yhi, zlo, zhi):
    """(whether G may be 0 in the box, as _may_hold_box; the axes along which G is proven monotone there, as
    bits: its interval ∂G/∂axis excludes 0, so G meets each line along that axis at most once), from the
    slope kernel's bounds over the box, asked for only where F's own allow 0. No axis with the cap (G's
    gradient is not F's there)."""
    r = interval(xlo, xhi, ylo, yhi, zlo, zhi, params)
    flo, fhi = r[0], r[1]
    if not (flo <= fhi):
        return False, 0
    if not (flo <= 0.0 <= fhi) and grid[9] == 0.0:
        return False, 0
    r = slope(xlo, xhi, ylo, yhi, zlo, zhi, params)
    flo, fhi = narrowed(interval, params, xlo, xhi, ylo, yhi, zlo, zhi, flo, fhi, r)
    hold = _g_may_vanish(grid, flo, fhi, xlo, xhi, ylo, yhi, zlo, zhi)
    bits = 0
    for axis in range(3):
        if grid[9] == 0.0 and (r[2 + 2 * axis] > 0.0 or r[3 + 2 * axis] < 0.0):
            bits |= 1 << axis
    return hold, bits


def _unseen(surface, interval, slope, params, grid, n, base, values, cells, owned, depth):
    """1 for each owned cell of `cells` whose corners agree in sign but which holds surface (see the module)."""
    flags = np.zeros(cells.shape[0], dtype=np.uint8)
    stack = np.empty((8 * depth + 8, 4))  # a node: its lowest corner and its side
    # G's monotone axes over groups of GROUP³ cells, found once a group: most cells need nothing more
    groups = values.shape[0] // GROUP + 1
    group_bits = np.full((groups, groups, groups), -1, dtype=np.int64)
    for q in range(cells.shape[0]):
        if not owned[q]:
            continue
        li, lj, lk = cells[q, 0] - base[0], cells[q, 1] - base[1], cells[q, 2] - base[2]
        gi, gj, gk = li // GROUP, lj // GROUP, lk // GROUP
        if group_bits[gi, gj, gk] < 0:
            lo_i, lo_j, lo_k = base[0] + gi * GROUP, base[1] + gj * GROUP, base[2] + gk * GROUP
            hold, bits = _hold_monotone(
                interval, slope, params, grid,
                _coord(grid, n, 0, max(lo_i, 0)), _coord(grid, n, 0, min(lo_i + GROUP, n[0])),
                _coord(grid, n, 1, max(lo_j, 0)), _coord(grid, n, 1, min(lo_j + GROUP, n[1])),
                _coord(grid, n, 2, max(lo_k, 0)), _coord(grid, n, 2, min(lo_k + GROUP, n[2])),
            )  # fmt: skip
            group_bits[gi, gj, gk] = bits if hold else 7 + 8  # 8: no surface in the group at all
        known = group_bits[gi, gj, gk]
        if known & 8 or known == 7:
            continue  # no surface, or monotone along every axis: the corners show all of it
        c = _config(values, li, lj, lk)
        inside = _negative(values[li, lj, lk])
        x0, y0, z0 = (_coord(grid, n, 0, cells[q, 0]), _coord(grid, n, 1, cells[q, 1]), _coord(grid, n, 2, cells[q, 2]))
        side = (
            _coord(grid, n, 0, cells[q, 0] + 1) - x0,
            _coord(grid, n, 1, cells[q, 1] + 1) - y0,
            _coord(grid, n, 2, cells[q, 2] + 1) - z0,
        )
        # the cell's three edges from its lowest corner (each lattice edge is some cell's): one whose ends
        # agree but which crosses the surface (twice or more) holds a sheet the corners do not show
        for axis in range(3):
            far = values[li + (axis == 0), lj + (axis == 1), lk + (axis == 2)]
            if _negative(far) != inside or known & (1 << axis):
                continue  # the corners show its crossing, or G is monotone along it: it has none
            top = 1
            stack[0, 0], stack[0, 3] = 0.0, 1.0  # the part [t, t + share) of the edge
            while top > 0 and not flags[q]:
                top -= 1
                t, share = stack[top, 0], stack[top, 3]
                lo_x, lo_y, lo_z = (
                    x0 + (axis == 0) * t * side[0],
                    y0 + (axis == 1) * t * side[1],
                    z0 + (axis == 2) * t * side[2],
                )
                hi_x = lo_x + (axis == 0) * share * side[0]
                hi_y = lo_y + (axis == 1) * share * side[1]
                hi_z = lo_z + (axis == 2) * share * side[2]
                hold, monotone = _hold_monotone(interval, slope, params, grid, lo_x, hi_x, lo_y, hi_y, lo_z, hi_z)
                if not hold:
                    continue
                if monotone & (1 << axis):
                    # one crossing at most on this part: it shows at the part's ends, or there is none
                    if share == 1.0:
                        continue  # the whole edge, whose ends agree
                    for end in range(2):
                        px, py, pz = (hi_x, hi_y, hi_z) if end else (lo_x, lo_y, lo_z)
                        if _negative(_value(surface, params, grid, px, py, pz)[0]) != inside:
                            flags[q] = 1
                            break
                    continue
                if share * (1 << depth) > 1.5:
                    stack[top, 0], stack[top, 3] = t, 0.5 * share
                    stack[top + 1, 0], stack[top + 1, 3] = t + 0.5 * share, 0.5 * share
                    top += 2
                    continue
                for point in range(3):
                    u = 0.5 * point
                    px, py, pz = lo_x + u * (hi_x - lo_x), lo_y + u * (hi_y - lo_y), lo_z + u * (hi_z - lo_z)
                    if _negative(_value(surface, params, grid, px, py, pz)[0]) != inside:
                        flags[q] = 1
                        break
        if flags[q] or (c != 0 and c != 255):
            continue  # found, or the corners show the surface (inside the cell it is checked along edges only)
        # G monotone along two axes over the cell: its extremes lie on the cell's edges, which the edge search
        # covers (each lattice edge is some cell's), so the inside holds no surface they would not show
        if (known & 1) + ((known >> 1) & 1) + ((known >> 2) & 1) >= 2:
            continue
        x1, y1, z1 = x0 + side[0], y0 + side[1], z0 + side[2]
        hold, monotone = _hold_monotone(interval, slope, params, grid, x0, x1, y0, y1, z0, z1)
        if not hold or (monotone & 1) + ((monotone >> 1) & 1) + (monotone >> 2) >= 2:
            continue
        stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = x0, y0, z0, 1.0
        top = 1
        while top > 0 and not flags[q]:
            top -= 1
            x, y, z, share = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
            hx, hy, hz = share * side[0], share * side[1], share * side[2]
            if not _may_hold_box(interval, slope, params, grid, x, x + hx, y, y + hy, z, z + hz):
                continue
            if share * (1 << depth) > 1.5:
                half = 0.5 * share
                for child in range(8):
                    stack[top, 0] = x + (child & 1) * 0.5 * hx
                    stack[top, 1] = y + ((child >> 1) & 1) * 0.5 * hy
                    stack[top, 2] = z + (child >> 2) * 0.5 * hz
                    stack[top, 3] = half
                    top += 1
                continue
            # a smallest node that may hold surface: its corners and centre
            for corner in range(9):
                if corner == 8:
                    px, py, pz = x + 0.5 * hx, y + 0.5 * hy, z + 0.5 * hz
                else:
                    px, py, pz = x + (corner & 1) * hx, y + ((corner >> 1) & 1) * hy, z + (corner >> 2) * hz
                if _negative(_value(surface, params, grid, px, py, pz)[0]) != inside:
                    flags[q] = 1
                    break
    return flags


@functools.cache
def load():
    """The compiled stage (numba's cache keeps it per machine), serial like fsurf.mesh.cells' stages."""
    f8, i8, u8 = types.float64, types.int64, types.uint8
    signature = u8[::1](
        surface_type,
        interval_type,
        interval_type,
        f8[::1],
        f8[::1],
        i8[::1],
        i8[::1],
        f8[:, :, ::1],
        i8[:, ::1],
        u8[::1],
        i8,
    )
    with compiled_modules():
        return njit(signature, cache=True, nogil=True, error_model="numpy")(_unseen)
