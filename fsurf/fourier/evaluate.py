"""A prepared fourier block in `p` → (f, ∂f/∂x, ∂f/∂y, ∂f/∂z) at a point: the compiled evaluators.

Generated kernels call `fourier_eval(p, off, x, y, z)`, inlined, once per
distinct term and point. The block at p[off:] is a HEADER of floats (its
mode, box, scale, shape, ...) and then the data: the Hermitian half of a
centred series (`direct`, dense), the kept terms (`direct`, sparse), or
cubic B-spline coefficients (`spline`); fsurf.fourier.series writes it.
Evaluation never materialises points × terms: direct sums use separable
per-axis exponentials and nested sums; the spline is a 4×4×4 tricubic sum
written in LLVM vectors.
"""

from __future__ import annotations

import functools
import hashlib
import math
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from fsurf.jitcache import cached_jit

# A changed evaluator must never reuse a kernel compiled against the old one:
# kernels that call it carry this hash in their source, which names their file.
SOURCE_HASH = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]

# ---- preparing a file: the block the kernel reads -----------------------------------------

HEADER = 18  # floats before a block's data
_MODE, _LO, _SCALE, _SHAPE, _AUX, _MIRROR, _COUNT, BOUND = 0, 1, 4, 7, 10, 13, 14, 15  # BOUND: |∇f| ≤ it
CURVE = 16  # every second derivative's gradient, |∇(∂f/∂x_i)|, is ≤ it (inf where not known: splines)
# splines: where the brick pyramid starts, counted from the block's start (0: none). Each brick of the
# pyramid's first level holds BRICK³ nodes, each level's bricks 2³ of the one before, up to one brick.
BRICKS = 17
BRICK_SHIFT = 2
BRICK = 1 << BRICK_SHIFT
HULL = 8  # floats a brick: min and max of c, then of c's differences along x, y and z
DENSE, SPARSE, SPLINE = 0.0, 1.0, 2.0
# the header's slots under public names, for evaluators of the same block elsewhere (fsurf.kernels.fourier_packet)
MODE, LO, SCALE, SHAPE, AUX, MIRROR, COUNT = _MODE, _LO, _SCALE, _SHAPE, _AUX, _MIRROR, _COUNT


# contract: fused multiply-adds. No other fast-math: NaN must stay NaN.
_jit = functools.partial(njit, nogil=True, error_model="numpy", fastmath={"contract"})
SIXTH = 1.0 / 6.0
# Unsigned offsets index the spline grid: numba then skips the negative-index
# wraparound, and the loads are about a third cheaper.
_U1, _U2 = np.uint64(1), np.uint64(2)


@_jit(inline="always")
def fourier_eval(p, off, x, y, z):
    """(f, ∂f/∂x, ∂f/∂y, ∂f/∂z) of the block at p[off:], at the world point (x, y, z).

    Inlined into each caller (the generated kernels): a test of the block's
    mode and one call that gets a borrowed view of `p`, so an evaluation counts
    no references to `p` (atomic updates that a render's threads would fight
    over; they cost about a third of a spline evaluation even on one thread).
    """
    mode = p[off + _MODE]
    q = _borrowed(p)  # passing p itself to a call would count references to it on every evaluation
    if mode == SPLINE:
        return _spline(q, off, x, y, z)
    if mode == DENSE:
        return _dense(q, off, x, y, z)
    return _sparse(q, off, x, y, z)


@intrinsic
def _borrowed(typingctx, array):
    """`array` without its reference count, for calls that only read it while the caller holds it."""

    def codegen(context, builder, signature, args):
        view = context.make_array(signature.args[0])(context, builder, args[0])
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        return view._getvalue()

    return array(array), codegen


borrowed = _borrowed  # for compiled readers of `p` in other packages (fsurf.kernels.monomials)


@_jit(inline="always")
def _powers(table, start, n, k0, theta):
    """table[start + 2j : start + 2j + 2] = cos, sin of (k0 + j)θ for j < n: e^{ikθ} = (e^{iθ})^k."""
    c1, s1 = math.cos(theta), math.sin(theta)
    er, ei = 1.0, 0.0
    for k in range(int(max(-k0, k0 + n - 1)) + 1):
        if k0 <= k < k0 + n:
            j = start + 2 * int(k - k0)
            table[j], table[j + 1] = er, ei
        if k > 0 and k0 <= -k < k0 + n:
            j = start + 2 * int(-k - k0)
            table[j], table[j + 1] = er, -ei
        er, ei = er * c1 - ei * s1, er * s1 + ei * c1


@_jit(inline="always")
def _tables(p, off, x, y, z, mx, my, mz):
    """The per-axis exponentials at (x, y, z), one array: x's, then y's, then z's."""
    table = np.empty(2 * (mx + my + mz))
    _powers(table, 0, mx, p[off + _AUX], (x - p[off + _LO]) * p[off + _SCALE])
    _powers(table, 2 * mx, my, p[off + _AUX + 1], (y - p[off + _LO + 1]) * p[off + _SCALE + 1])
    _powers(table, 2 * (mx + my), mz, p[off + _AUX + 2], (z - p[off + _LO + 2]) * p[off + _SCALE + 2])
    return table


@_jit
def _dense(p, off, x, y, z):
    """The series block: nested sums over separable per-axis exponentials, in real arithmetic.

    f = Re Σ_a e_a Σ_b e_b Σ_c C_abc e_c, and ∂f/∂x = −Im Σ k_a (…) times the
    axis's scale; only the parts that reach the result are accumulated.
    """
    mx, my, mz = int(p[off + _SHAPE]), int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    kx0, ky0, kz0 = p[off + _AUX], p[off + _AUX + 1], p[off + _AUX + 2]
    table = _tables(p, off, x, y, z, mx, my, mz)
    zs = np.uint64(2 * (mx + my))
    f = gx = gy = gz = 0.0
    i = np.uint64(off + HEADER)
    for a in range(mx):
        rr = ri = yr = yi = zr = zi = 0.0  # Σ_b e_b (·), for f, ∂y and ∂z
        for b in range(my):
            sr = si = kr = ki = 0.0  # Σ_c C e_c and Σ_c k_c C e_c
            j = zs
            for c in range(mz):
                cr, ci = p[i], p[i + _U1]
                er, ei = table[j], table[j + _U1]
                tr = cr * er - ci * ei
                ti = cr * ei + ci * er
                sr += tr
                si += ti
                kr += (kz0 + c) * tr
                ki += (kz0 + c) * ti
                i += _U2
                j += _U2
            er, ei = table[2 * (mx + b)], table[2 * (mx + b) + 1]
            ur = er * sr - ei * si
            ui = er * si + ei * sr
            rr += ur
            ri += ui
            yr += (ky0 + b) * ur
            yi += (ky0 + b) * ui
            zr += er * kr - ei * ki
            zi += er * ki + ei * kr
        er, ei = table[2 * a], table[2 * a + 1]
        f += er * rr - ei * ri
        gx += (kx0 + a) * (er * ri + ei * rr)
        gy += er * yi + ei * yr
        gz += er * zi + ei * zr
    return f, -gx * p[off + _SCALE], -gy * p[off + _SCALE + 1], -gz * p[off + _SCALE + 2]


@_jit
def _sparse(p, off, x, y, z):
    """A truncated series: the kept terms, each a product of per-axis exponentials."""
    mx, my, mz = int(p[off + _SHAPE]), int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    kx0, ky0, kz0 = p[off + _AUX], p[off + _AUX + 1], p[off + _AUX + 2]
    table = _tables(p, off, x, y, z, mx, my, mz)
    f = gx = gy = gz = 0.0
    i = off + HEADER
    for _ in range(int(p[off + _COUNT])):
        a, b, c = int(p[i]), int(p[i + 1]), int(p[i + 2])
        ja, jb, jc = 2 * a, 2 * (mx + b), 2 * (mx + my + c)
        xr, xi = table[ja], table[ja + 1]
        yr, yi = table[jb], table[jb + 1]
        zr, zi = table[jc], table[jc + 1]
        cr, ci = p[i + 3], p[i + 4]
        ur, ui = cr * xr - ci * xi, cr * xi + ci * xr
        ur, ui = ur * yr - ui * yi, ur * yi + ui * yr
        tr, ti = ur * zr - ui * zi, ur * zi + ui * zr
        f += tr
        gx -= (kx0 + a) * ti
        gy -= (ky0 + b) * ti
        gz -= (kz0 + c) * ti
        i += 5
    return f, gx * p[off + _SCALE], gy * p[off + _SCALE + 1], gz * p[off + _SCALE + 2]


@_jit
def _fold(u, q, mirrored):
    """A fine-grid coordinate outside 0 ≤ u < q → (cell, t, dr/du), folded by the period (and mirror)."""
    period = 2.0 * q if mirrored else q
    r = u - math.floor(u / period) * period
    sign = 1.0
    if r > q:  # the mirrored half of the period
        r = period - r
        sign = -1.0
    j = min(max(int(r), 0), int(q) - 1)
    t = min(max(r - j, 0.0), 1.0)
    return j, t, sign


@_jit(inline="always")
def _cell(u, q, mirrored):
    """Fine-grid coordinate → (cell j in 0 … q−1, t in [0, 1], dr/du); inside the box needs no folding."""
    if 0.0 <= u < q:
        j = int(u)
        return j, u - j, 1.0
    return _fold(u, q, mirrored)


@_jit(inline="always")
def _weights(t):
    """Cubic B-spline weights at t in [0, 1] for nodes j−1 … j+2, and their derivatives."""
    s = 1.0 - t
    t2 = t * t
    t3 = t2 * t
    w = (
        s * s * s * SIXTH,
        (3.0 * t3 - 6.0 * t2 + 4.0) * SIXTH,
        (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) * SIXTH,
        t3 * SIXTH,
    )
    d = (-0.5 * s * s, 1.5 * t2 - 2.0 * t, -1.5 * t2 + t + 0.5, 0.5 * t2)
    return w, d


_VECTOR4 = ir.VectorType(ir.DoubleType(), 4)
_CONTRACT = ("contract",)  # fused multiply-adds where the machine has them; nothing else is reordered


@intrinsic
def _tricubic(typingctx, p, i, plane, row, wx, dx, wy, dy, wz, dz):
    """(f, ∂f/∂u, ∂f/∂v, ∂f/∂w) of the 4 × 4 × 4 nodes from p[i] (strides plane, row, 1) and per-axis weights.

    Written in LLVM vectors because numba does not run LLVM's SLP vectoriser:
    each of the 16 rows along z is one 4-wide load, summed over y with wy and
    dy, then over x with wx and dx (4-wide multiply-adds), and only the last
    step, over z with wz and dz, is horizontal. Nothing is bounds-checked: the
    caller's cell must have all 4 × 4 × 4 nodes in the block.
    """
    weights = types.UniTuple(types.float64, 4)
    sig = types.UniTuple(types.float64, 4)(p, types.intp, types.intp, types.intp, *(weights,) * 6)

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        start, plane_stride, row_stride = (
            context.cast(builder, v, t, types.intp) for v, t in zip(args[1:4], signature.args[1:4], strict=True)
        )
        wx_, dx_, wy_, dy_, wz_, dz_ = (cgutils.unpack_tuple(builder, t, 4) for t in args[4:])
        zero = ir.Constant(ir.IntType(32), 0)
        undefined = ir.Constant(_VECTOR4, ir.Undefined)
        broadcast = ir.Constant(ir.VectorType(ir.IntType(32), 4), [0, 0, 0, 0])

        def splat(value):
            return builder.shuffle_vector(builder.insert_element(undefined, value, zero), undefined, broadcast)

        def pairwise(terms):
            """terms[0] + … + terms[3] summed in pairs: a shorter chain of dependent operations."""
            first, second = (builder.fadd(terms[k], terms[k + 1], flags=_CONTRACT) for k in (0, 2))
            return builder.fadd(first, second, flags=_CONTRACT)

        def weighted_sum(weights, vectors):
            """Σ weights[k] · vectors[k] for 4-vectors: the weights broadcast."""
            return pairwise([builder.fmul(splat(w), v, flags=_CONTRACT) for w, v in zip(weights, vectors, strict=True)])

        def row(a, b):
            offset = builder.add(
                builder.mul(plane_stride, context.get_constant(types.intp, a)),
                builder.mul(row_stride, context.get_constant(types.intp, b)),
            )
            pointer = cgutils.gep_inbounds(builder, data, builder.add(start, offset))
            return builder.load(builder.bitcast(pointer, _VECTOR4.as_pointer()), align=8)

        planes = [[row(a, b) for b in range(4)] for a in range(4)]
        over_y = [weighted_sum(wy_, rows) for rows in planes]  # per x plane: Σ wy c and Σ dy c along z
        over_dy = [weighted_sum(dy_, rows) for rows in planes]
        value = weighted_sum(wx_, over_y)  # Σ wx wy c, Σ dx wy c, Σ wx dy c: 4-vectors along z
        along_x = weighted_sum(dx_, over_y)
        along_y = weighted_sum(wx_, over_dy)

        def dot(weights, vector):
            """Σ weights[k] · vector[k]: the one horizontal step."""
            elements = [builder.extract_element(vector, context.get_constant(types.int32, k)) for k in range(4)]
            return pairwise([builder.fmul(w, e, flags=_CONTRACT) for w, e in zip(weights, elements, strict=True)])

        out = (dot(wz_, value), dot(wz_, along_x), dot(wz_, along_y), dot(dz_, value))
        return context.make_tuple(builder, signature.return_type, out)

    return sig, codegen


@_jit
def _spline(p, off, x, y, z):
    """The tricubic B-spline of the resampled interpolant, with its analytic gradient."""
    return _spline_at(p, off, x, y, z)


@_jit
def spline_value(p, off, x, y, z):
    """The spline's value alone: LLVM leaves out its gradient's arithmetic (about 40% of it) where nothing
    reads it. For the interval bounds, which need f at a box's centre (fsurf.kernels.inclusion)."""
    return _spline_at(p, off, x, y, z)[0]


@_jit(inline="always")
def _spline_at(p, off, x, y, z):
    """(f, ∂f/∂x, ∂f/∂y, ∂f/∂z) of the tricubic B-spline at a world point.

    The grid holds nodes −1 … Q+1 on each axis, so a cell inside the box
    reads its 4 × 4 × 4 nodes without wrapping; only points outside fold.
    """
    sx, sy, sz = p[off + _SCALE], p[off + _SCALE + 1], p[off + _SCALE + 2]
    u, v, w = (x - p[off + _LO]) * sx, (y - p[off + _LO + 1]) * sy, (z - p[off + _LO + 2]) * sz
    if not (u - u == 0.0 and v - v == 0.0 and w - w == 0.0):
        return math.nan, math.nan, math.nan, math.nan
    mirrored = p[off + _MIRROR] != 0.0
    jx, tx, gx = _cell(u, p[off + _AUX], mirrored)
    jy, ty, gy = _cell(v, p[off + _AUX + 1], mirrored)
    jz, tz, gz = _cell(w, p[off + _AUX + 2], mirrored)
    ny, nz = int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    wx, dx = _weights(tx)
    wy, dy = _weights(ty)
    wz, dz = _weights(tz)
    i = off + HEADER + (jx * ny + jy) * nz + jz
    f, fx, fy, fz = _tricubic(p, i, ny * nz, nz, wx, dx, wy, dy, wz, dz)
    return f, fx * (gx * sx), fy * (gy * sy), fz * (gz * sz)


@_jit
def spline_hull(p, off, lo0, hi0, lo1, hi1, lo2, hi2):
    """min and max of the spline's coefficients c over the nodes lo … hi of each axis (grid indices), and of
    c's forward differences along x, y and z from those nodes: 8 floats, from the brick pyramid.

    A cubic B-spline lies within the hull of the 4 × 4 × 4 coefficients of
    its cell (its weights are ≥ 0 and sum to 1), and its derivative along an
    axis is a quadratic B-spline of c's differences along it, so these bound
    f and ∇f (per fine cell) over the cells whose nodes these are. The level
    read is the finest whose bricks cover the ranges with at most two a side:
    at most 8 bricks. The result may cover a few nodes more, never fewer.
    """
    n0, n1, n2 = int(p[off + _SHAPE]), int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    base, shift = off + int(p[off + BRICKS]), BRICK_SHIFT  # shifts, not divisions (tens of cycles each)
    m0, m1, m2 = ((n0 - 1) >> shift) + 1, ((n1 - 1) >> shift) + 1, ((n2 - 1) >> shift) + 1
    while (
        (hi0 >> shift) - (lo0 >> shift) > 1
        or (hi1 >> shift) - (lo1 >> shift) > 1
        or (hi2 >> shift) - (lo2 >> shift) > 1
    ):
        base += HULL * m0 * m1 * m2
        shift += 1
        m0, m1, m2 = (m0 + 1) >> 1, (m1 + 1) >> 1, (m2 + 1) >> 1
    c0 = x0 = y0 = z0 = math.inf
    c1 = x1 = y1 = z1 = -math.inf
    for b0 in range(lo0 >> shift, (hi0 >> shift) + 1):
        for b1 in range(lo1 >> shift, (hi1 >> shift) + 1):
            for b2 in range(lo2 >> shift, (hi2 >> shift) + 1):
                at = base + HULL * ((b0 * m1 + b1) * m2 + b2)
                c0, c1 = min(c0, p[at]), max(c1, p[at + 1])
                x0, x1 = min(x0, p[at + 2]), max(x1, p[at + 3])
                y0, y1 = min(y0, p[at + 4]), max(y1, p[at + 5])
                z0, z1 = min(z0, p[at + 6]), max(z1, p[at + 7])
    return c0, c1, x0, x1, y0, y1, z0, z1


@cached_jit(nogil=True, error_model="numpy", fastmath={"contract"})
def evaluate_points(p, off, points, out):
    for n in range(points.shape[0]):
        f, fx, fy, fz = fourier_eval(p, off, points[n, 0], points[n, 1], points[n, 2])
        out[n, 0] = f
        out[n, 1] = fx
        out[n, 2] = fy
        out[n, 3] = fz
