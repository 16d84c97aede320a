"""one block of cells + surface and interval kernels → its vertices and faces, compiled with numba.

Each stage is serial and releases the GIL: fsurf.app.mesh runs blocks side by side on threads.

The finest cells form a lattice over the box (n cells an axis, corners shared):
uniform, or with planes added where `refine` found surface the corners miss
(each axis's planes then listed in `grid`; every position comes from _coord).
A block is B×B×B cells; its work, in four compiled stages:

1. `candidates`: an octree over the block (and the one layer of cells below
   it that its faces reach): a node whose interval bounds of F exclude 0 is
   dropped whole, so empty space costs one interval evaluation per node.
2. `sample`: F at the corners of the remaining cells, on the lattice, so two
   blocks that share a corner read the same bits.
3. `vertices`: in each cell one vertex per piece of its patch (fsurf.mesh.table):
   the crossing of each sign-changing edge by bracketed Newton along the edge,
   the QEF of those points and their exact normals (mass-point biased,
   eigenvalues under EIG_CUT of the largest dropped), clamped to the cell,
   then moved onto F = 0 along ∇F by bracketed Newton inside the cell. Where
   that line leaves the cell before it meets F = 0 (parts about a cell thin),
   the same from the crossings' mass point; failing that, the vertex is the
   crossing nearest the QEF point, nudged NUDGE of a cell into the cell (on
   F = 0 to that, but it cuts sharp features: counted as `unprojected`).
4. `faces`: a quad per sign-changing edge the block owns (its lower corner in
   the block), through the pieces of its four cells that hold the edge, turned
   so its normal points to F > 0. Where two neighbouring pieces meet along two
   arcs of their shared face (a tube thinner than a cell), the quad becomes a
   fan around the edge's crossing with a vertex on each such arc, which keeps
   every edge of the mesh in exactly two triangles.

Vertices are named by global keys (cell, piece; face, arc; edge), so blocks
computed apart, in any process, stitch together exactly. With `cap`, F is
max(F, box distance): the surface closes on the box faces. F undefined (NaN)
counts as outside, F = 0 as outside.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit, types

from fsurf.jitcache import borrowing, compiled_modules
from fsurf.kernels.inclusion import fdown, fup, imul
from fsurf.kernels.signatures import interval_type, packet_signature, packet_type, pointer, surface_type

EIG_CUT = 0.02  # QEF eigenvalues below this share of the largest are dropped (flat directions)
MARGIN = 1e-7  # QEF points stay this share of a cell inside it, so two cells' vertices never coincide
NUDGE = 1e-8  # a fallback vertex: a crossing moved this share of the way to its cell's (face's) centre
ROOT_ITERS = 80  # safeguarded Newton/bisection iterations per root
JACOBI_SWEEPS = 8

_jit = functools.partial(njit, nogil=True, error_model="numpy")

# `grid`: float64[11 + ...] = lo (3), hi (3), cell size (3), cap (0/1), then 0 for a uniform lattice, or 1
# and where each axis's table of coordinates starts in `grid` (3), then the tables (n + 1 values an axis,
# lo to hi: a lattice refined where cells hide surface, fsurf.app.mesh.Grid.split); `n`: int64[4] cells per
# axis, then the block side (keys number cells block by block, see _lin).


@_jit(inline="always")
def _coord(grid, n, axis, i):
    """The lattice coordinate i on an axis: exactly the box's faces at 0 and n; from the axis's table
    where the lattice has one (a cell i of any size, from its planes i and i + 1)."""
    if i >= n[axis]:
        return grid[3 + axis]
    if grid[10] == 0.0 or i < 0:
        return grid[axis] + i * grid[6 + axis]
    return grid[int(grid[11 + axis]) + i]


@_jit(inline="always")
def _capped(grid, x, y, z, f, fx, fy, fz):
    """G and ∇G at (x, y, z) from F's: F, or with the cap max(F, distance outside the box)."""
    if grid[9] == 0.0:
        return f, fx, fy, fz
    d, gx, gy, gz = -math.inf, 0.0, 0.0, 0.0
    p = (x, y, z)
    for axis in range(3):
        below = grid[axis] - p[axis]
        above = p[axis] - grid[3 + axis]
        if below > d:
            d, gx, gy, gz = below, -1.0 * (axis == 0), -1.0 * (axis == 1), -1.0 * (axis == 2)
        if above > d:
            d, gx, gy, gz = above, 1.0 * (axis == 0), 1.0 * (axis == 1), 1.0 * (axis == 2)
    if d > 0.0 or not (f - f == 0.0) or d >= f:
        return d, gx, gy, gz
    return f, fx, fy, fz


@borrowing
def _value(surface, params, grid, x, y, z):
    """G and ∇G at one point, by the point kernel."""
    f, fx, fy, fz = surface(x, y, z, params)
    return _capped(grid, x, y, z, f, fx, fy, fz)


@borrowing
def _evaluate(surface, packet, use_packet, params, grid, pts, vals, m):
    """G and ∇G at the first m points (columns of pts: x, y, z rows) into vals' rows (G, Gx, Gy, Gz): by the
    packet kernel (vectorised, fsurf.kernels.packet) where use_packet, else point by point."""
    if use_packet:
        packet(pts[0, :m], pts[1, :m], pts[2, :m], params, vals[0, :m], vals[1, :m], vals[2, :m], vals[3, :m])
        if grid[9] != 0.0:
            for i in range(m):
                vals[0, i], vals[1, i], vals[2, i], vals[3, i] = _capped(
                    grid, pts[0, i], pts[1, i], pts[2, i], vals[0, i], vals[1, i], vals[2, i], vals[3, i]
                )
    else:
        for i in range(m):
            x, y, z = pts[0, i], pts[1, i], pts[2, i]
            vals[0, i], vals[1, i], vals[2, i], vals[3, i] = _value(surface, params, grid, x, y, z)


def _no_packet(xs, ys, zs, p, f, fx, fy, fz):
    """The packet argument of a mesh made with the point kernel alone (never called)."""
    f[:] = math.nan


@_jit(inline="always")
def _negative(v):
    return v < 0.0  # NaN and 0 count as outside


# --- 1. the octree ---------------------------------------------------------------


@_jit(inline="always")
def _offset(lo, hi, c):
    """The interval of x − c for x in [lo, hi], rounded outward (exactly 0 for a box flat along the axis)."""
    if lo == hi:
        return (0.0, 0.0)
    return (fdown(lo - c), fup(hi - c))


@_jit(inline="always")
def narrowed(interval, params, xlo, xhi, ylo, yhi, zlo, zhi, flo, fhi, g):
    """F's bounds [flo, fhi] over the box, narrowed by the mean-value form where they allow 0:
    F(box) ⊆ F(c) + ∇F(box)·(box − c), c the box's centre, ∇F's bounds g[2:8] over the box (the interval
    kernel with the gradient's; `interval`, which may give F's bounds alone, bounds F at c).

    The kernel's own bounds (the natural extension) widen with every
    repeated variable: the torus's (x²+y²+z²+R²−r²)² − 4R²(x²+y²) is
    bounded 7 times too wide even over an eighth of a cell, so cells beside
    its surface all pass. The mean-value form's width is ∇F's bounds times
    the box's, nearly the true one on small boxes. Both contain F (∇F's
    bounds hold the generalised gradient of abs, min and max, and are the
    whole line where F jumps), so their intersection does; it is taken
    only where F is defined at the centre and ∇F's bounds are numbers.
    """
    if not (flo <= 0.0 <= fhi):
        return flo, fhi  # already excludes 0 (or F is undefined): nothing to narrow
    cx, cy, cz = 0.5 * (xlo + xhi), 0.5 * (ylo + yhi), 0.5 * (zlo + zhi)
    c = interval(cx, cx, cy, cy, cz, cz, params)
    if not (c[0] <= c[1] and g[2] <= g[3] and g[4] <= g[5] and g[6] <= g[7]):
        return flo, fhi
    dx = imul((g[2], g[3]), _offset(xlo, xhi, cx))
    dy = imul((g[4], g[5]), _offset(ylo, yhi, cy))
    dz = imul((g[6], g[7]), _offset(zlo, zhi, cz))
    lo = fdown(fdown(fdown(c[0] + dx[0]) + dy[0]) + dz[0])
    hi = fup(fup(fup(c[1] + dx[1]) + dy[1]) + dz[1])
    return max(flo, lo), min(fhi, hi)


@_jit(inline="always")
def f_bounds(interval, slope, narrow, params, xlo, xhi, ylo, yhi, zlo, zhi):
    """F's bounds over the box from `interval` (F's alone), `narrowed` by ∇F's from `slope` when `narrow` and
    they allow 0 (the slope kernel is asked only then)."""
    r = interval(xlo, xhi, ylo, yhi, zlo, zhi, params)
    flo, fhi = r[0], r[1]
    if narrow and flo <= 0.0 <= fhi:
        g = slope(xlo, xhi, ylo, yhi, zlo, zhi, params)
        flo, fhi = narrowed(interval, params, xlo, xhi, ylo, yhi, zlo, zhi, flo, fhi, g)
    return flo, fhi


@borrowing
def _may_hold(interval, slope, narrow, params, grid, n, i0, i1, j0, j1, k0, k1):
    """Whether G may be 0 in the cells [i0, i1) × [j0, j1) × [k0, k1) (F's bounds as `f_bounds` gives them)."""
    xlo, xhi = _coord(grid, n, 0, i0), _coord(grid, n, 0, i1)
    ylo, yhi = _coord(grid, n, 1, j0), _coord(grid, n, 1, j1)
    zlo, zhi = _coord(grid, n, 2, k0), _coord(grid, n, 2, k1)
    flo, fhi = f_bounds(interval, slope, narrow, params, xlo, xhi, ylo, yhi, zlo, zhi)
    if not (flo <= fhi):
        return False  # undefined everywhere in the cells
    if grid[9] != 0.0:
        # with the cap G = max(F, d), d ≤ 0 in the box and 0 on its faces
        on_face = i0 == 0 or j0 == 0 or k0 == 0 or i1 == n[0] or j1 == n[1] or k1 == n[2]
        return flo <= 0.0 and (fhi >= 0.0 or on_face)
    return flo <= 0.0 <= fhi


def _level(interval, slope, narrow, params, grid, n, r0, r1, nodes, s):
    """1 for each node `s` cells wide (cut to [r0, r1)) whose bounds allow G = 0 (see _may_hold)."""
    keep = np.zeros(nodes.shape[0], dtype=np.uint8)
    for q in range(nodes.shape[0]):
        i0, j0, k0 = max(nodes[q, 0], r0[0]), max(nodes[q, 1], r0[1]), max(nodes[q, 2], r0[2])
        i1, j1, k1 = min(nodes[q, 0] + s, r1[0]), min(nodes[q, 1] + s, r1[1]), min(nodes[q, 2] + s, r1[2])
        if i0 < i1 and j0 < j1 and k0 < k1:
            if _may_hold(interval, slope, narrow, params, grid, n, i0, i1, j0, j1, k0, k1):
                keep[q] = 1
    return keep


_CHILDREN = np.array([[c & 1, (c >> 1) & 1, c >> 2] for c in range(8)], dtype=np.int64)


def offsets(size: int) -> np.ndarray:
    """(size³, 3): the cells of a node `size` cells wide, from its lowest."""
    r = np.arange(size, dtype=np.int64)
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)


def candidates(interval, params, grid, n, r0, r1, size, stop, slope=None):
    """The nodes `stop` cells wide in [r0, r1) (per axis) whose interval bounds allow G = 0: (M, 3) their
    lowest cells' global indices (stop = 1: the cells themselves). With `slope` (the interval kernel with
    ∇F's bounds), F's bounds are `narrowed` by the mean-value form where they allow 0.

    Nodes start `size` cells wide, aligned to multiples of it, and halve
    level by level (an octree, breadth first).
    """
    level = load()[0]
    interval, slope = pointer(interval, interval_type), pointer(slope, interval_type)  # typed once, not per call
    r0, r1 = np.asarray(r0, dtype=np.int64), np.asarray(r1, dtype=np.int64)
    starts = (r0 // size) * size
    axes = [np.arange(starts[a], r1[a], size, dtype=np.int64) for a in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    s = size
    while True:
        keep = level(interval, interval if slope is None else slope, slope is not None, params, grid, n, r0, r1,
                     np.ascontiguousarray(nodes), s)  # fmt: skip
        nodes = nodes[keep != 0]
        if s <= stop:
            return np.ascontiguousarray(nodes)
        s //= 2
        nodes = (nodes[:, None, :] + s * _CHILDREN[None]).reshape(-1, 3)
        nodes = nodes[np.all((nodes < r1) & (nodes + s > r0), axis=1)]


# --- 2. corner samples -------------------------------------------------------------


def _sample(surface, packet, use_packet, params, grid, n, base, cells, size):
    """G and ∇G at the corners of `cells`, in dense (size)³ arrays indexed from `base`: (values, gradients
    (size³, 3), sampled). All the corners are evaluated together (a packet, where use_packet)."""
    need = np.zeros((size, size, size), dtype=np.uint8)
    for q in range(cells.shape[0]):
        for c in range(8):
            need[
                cells[q, 0] - base[0] + (c & 1),
                cells[q, 1] - base[1] + ((c >> 1) & 1),
                cells[q, 2] - base[2] + (c >> 2),
            ] = 1
    flat = np.flatnonzero(need.ravel())
    m = flat.size
    pts, vals = np.empty((3, m)), np.empty((4, m))
    for q in range(m):
        li, lj, lk = flat[q] // (size * size), (flat[q] // size) % size, flat[q] % size
        pts[0, q] = _coord(grid, n, 0, base[0] + li)
        pts[1, q] = _coord(grid, n, 1, base[1] + lj)
        pts[2, q] = _coord(grid, n, 2, base[2] + lk)
    _evaluate(surface, packet, use_packet, params, grid, pts, vals, m)
    values = np.full((size, size, size), np.nan)
    gradients = np.zeros((size * size * size, 3))
    out = values.ravel()
    for q in range(m):
        out[flat[q]] = vals[0, q]
        gradients[flat[q], 0], gradients[flat[q], 1], gradients[flat[q], 2] = vals[1, q], vals[2, q], vals[3, q]
    return values, gradients, need


# --- roots, QEF, projection ----------------------------------------------------------


@borrowing
def _root(surface, params, grid, ox, oy, oz, dx, dy, dz, ta, fa, tb, fb, tol):
    """A sign change of G on o + t d between ta and tb (fa, fb on opposite sides of 0; NaN is outside):
    safeguarded Newton from the end nearer 0, bisection where Newton leaves the bracket.
    Returns (t, G, Gx, Gy, Gz) at the last finite point."""
    neg_a = _negative(fa)
    if fa - fa == 0.0 and (not (fb - fb == 0.0) or abs(fa) <= abs(fb)):
        c = ta
    else:
        c = tb
    g, gx, gy, gz = _value(surface, params, grid, ox + c * dx, oy + c * dy, oz + c * dz)
    best_t, best = c, (g, gx, gy, gz)
    lo, hi = min(ta, tb), max(ta, tb)
    neg_lo = neg_a if ta <= tb else not neg_a
    for _ in range(ROOT_ITERS):
        if g == 0.0 or hi - lo <= tol:
            break
        slope = gx * dx + gy * dy + gz * dz
        t = c - g / slope if slope != 0.0 and g - g == 0.0 else math.nan
        if not (lo < t < hi):
            t = 0.5 * (lo + hi)
        g, gx, gy, gz = _value(surface, params, grid, ox + t * dx, oy + t * dy, oz + t * dz)
        moved = abs(t - c)
        c = t
        if g - g == 0.0:
            best_t, best = t, (g, gx, gy, gz)
        if _negative(g) == neg_lo:
            lo = t
        else:
            hi = t
        if moved <= tol * 0.5 and g - g == 0.0:
            break
    return best_t, best[0], best[1], best[2], best[3]


@_jit
def _roots(surface, packet, use_packet, params, grid, o, d, t, v, lo, hi, neg_lo, tol, m):
    """_root for m lines o + t d at once, each Newton or bisection step of all of them one evaluation (a
    packet): the same steps, point for point. On entry t, v (G, Gx, Gy, Gz at t) are the start, one end of
    the bracket [lo, hi] (neg_lo: G's side at lo); on return t, v are the root (the last finite point).
    lo and hi are overwritten."""
    cur_t = t[:m].copy()
    cur = v[:m].copy()
    active = np.arange(m)
    trial = np.empty(m)
    pts, vals = np.empty((3, m)), np.empty((4, m))
    count = m
    for _ in range(ROOT_ITERS):
        k = 0
        for a in range(count):
            e = active[a]
            g = cur[e, 0]
            if g == 0.0 or hi[e] - lo[e] <= tol[e]:
                continue
            slope = cur[e, 1] * d[e, 0] + cur[e, 2] * d[e, 1] + cur[e, 3] * d[e, 2]
            tn = cur_t[e] - g / slope if slope != 0.0 and g - g == 0.0 else math.nan
            if not (lo[e] < tn < hi[e]):
                tn = 0.5 * (lo[e] + hi[e])
            active[k], trial[k] = e, tn
            for axis in range(3):
                pts[axis, k] = o[e, axis] + tn * d[e, axis]
            k += 1
        if k == 0:
            break
        _evaluate(surface, packet, use_packet, params, grid, pts, vals, k)
        count = 0
        for a in range(k):
            e, tn, g = active[a], trial[a], vals[0, a]
            moved = abs(tn - cur_t[e])
            cur_t[e] = tn
            for c in range(4):
                cur[e, c] = vals[c, a]
            finite = g - g == 0.0
            if finite:
                t[e] = tn
                for c in range(4):
                    v[e, c] = vals[c, a]
            if _negative(g) == neg_lo[e]:
                lo[e] = tn
            else:
                hi[e] = tn
            if not (moved <= tol[e] * 0.5 and finite):
                active[count] = e
                count += 1


@_jit
def _projections(surface, packet, use_packet, params, grid, q, box_lo, box_hi, tol, m, out, outv, moved):
    """_project (all axes) of m points q at once, each inside its own box: out (m, 3) the points, outv (m, 4)
    G and ∇G there, moved (m,) 0 where the line from q finds no sign change in its box (out = q)."""
    pts, vals = np.empty((3, m)), np.empty((4, m))
    for i in range(m):
        for axis in range(3):
            pts[axis, i] = q[i, axis]
    _evaluate(surface, packet, use_packet, params, grid, pts, vals, m)
    d, far = np.empty((m, 3)), np.empty(m)
    line = np.zeros(m, dtype=np.uint8)
    for i in range(m):
        for axis in range(3):
            out[i, axis] = q[i, axis]
        for c in range(4):
            outv[i, c] = vals[c, i]
        g = vals[0, i]
        moved[i] = 1 if g == 0.0 else 0
        length = math.sqrt(vals[1, i] ** 2 + vals[2, i] ** 2 + vals[3, i] ** 2)
        if g == 0.0 or not (length > 0.0 and length < math.inf and g - g == 0.0):
            continue
        towards = (-1.0 if g > 0.0 else 1.0) / length
        reach = math.inf
        for axis in range(3):
            step = towards * vals[1 + axis, i]
            d[i, axis] = step
            if step > 0.0:
                reach = min(reach, (box_hi[i, axis] - q[i, axis]) / step)
            elif step < 0.0:
                reach = min(reach, (box_lo[i, axis] - q[i, axis]) / step)
        if reach > 0.0 and reach < math.inf:
            far[i] = reach
            line[i] = 1
    lines = np.flatnonzero(line)
    k = lines.size
    for a in range(k):
        i = lines[a]
        for axis in range(3):
            pts[axis, a] = q[i, axis] + far[i] * d[i, axis]
    _evaluate(surface, packet, use_packet, params, grid, pts, vals, k)
    o, dd = np.empty((k, 3)), np.empty((k, 3))
    t, v = np.empty(k), np.empty((k, 4))
    lo, hi, neg_lo, tols = np.zeros(k), np.empty(k), np.empty(k, dtype=np.bool_), np.full(k, tol)
    use = np.zeros(k, dtype=np.uint8)
    r = 0
    for a in range(k):
        i = lines[a]
        g, fe = outv[i, 0], vals[0, a]
        if _negative(fe) == _negative(g):
            continue
        use[a] = 1
        for axis in range(3):
            o[r, axis], dd[r, axis] = q[i, axis], d[i, axis]
        hi[r], neg_lo[r] = far[i], _negative(g)
        # _root's start: the end nearer 0 with a finite value (g is finite)
        if abs(g) <= abs(fe) or not (fe - fe == 0.0):
            t[r] = 0.0
            for c in range(4):
                v[r, c] = outv[i, c]
        else:
            t[r] = far[i]
            for c in range(4):
                v[r, c] = vals[c, a]
        r += 1
    _roots(surface, packet, use_packet, params, grid, o, dd, t, v, lo, hi, neg_lo, tols, r)
    r = 0
    for a in range(k):
        if not use[a]:
            continue
        i = lines[a]
        for axis in range(3):
            out[i, axis] = o[r, axis] + t[r] * dd[r, axis]
        for c in range(4):
            outv[i, c] = v[r, c]
        moved[i] = 1
        r += 1


@borrowing
def _jacobi(a, vectors, values):
    """Eigenvalues and eigenvectors (columns) of a symmetric 3×3 matrix `a` (overwritten)."""
    for i in range(3):
        for j in range(3):
            vectors[i, j] = 1.0 if i == j else 0.0
    for _ in range(JACOBI_SWEEPS):
        off = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
        if off <= 1e-24 * (a[0, 0] ** 2 + a[1, 1] ** 2 + a[2, 2] ** 2):  # off-diagonal under 1e-12
            break
        for p in range(2):
            for q in range(p + 1, 3):
                if a[p, q] == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * a[p, q])
                t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):
                    akp, akq = a[k, p], a[k, q]
                    a[k, p], a[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(3):
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k], a[q, k] = c * apk - s * aqk, s * apk + c * aqk
                for k in range(3):
                    vkp, vkq = vectors[k, p], vectors[k, q]
                    vectors[k, p], vectors[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    for i in range(3):
        values[i] = a[i, i]


@_jit(inline="always")
def _one_plane(a, r0, r1, r2, x):
    """Where only A's largest eigenvalue passes EIG_CUT (normals nearly parallel, as on most of a smooth
    surface): x += the QEF step along its eigenvector, and True; else False (for Jacobi). The eigenvalues
    in closed form (the trigonometric solution of the characteristic cubic), the eigenvector as the null
    direction of A - λ I from its rows' cross products: well conditioned, as λ is far from the other two."""
    a00, a01, a02, a11, a12, a22 = a[0, 0], a[0, 1], a[0, 2], a[1, 1], a[1, 2], a[2, 2]
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    if not (p2 > 0.0 and q > 0.0):
        return False  # no normals, or A a multiple of I (three equal eigenvalues)
    p = math.sqrt(p2 / 6.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
    half = min(max(det / (2.0 * p * p * p), -1.0), 1.0)
    phi = math.acos(half) / 3.0
    top = q + 2.0 * p * math.cos(phi)
    low = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    middle = 3.0 * q - top - low
    if not (middle <= EIG_CUT * top and top > 0.0):
        return False
    m00, m11, m22 = a00 - top, a11 - top, a22 - top
    # rows (m00, a01, a02), (a01, m11, a12), (a02, a12, m22): the largest of their cross products
    c0 = (a01 * a12 - a02 * m11, a02 * a01 - m00 * a12, m00 * m11 - a01 * a01)
    c1 = (a01 * m22 - a02 * a12, a02 * a02 - m00 * m22, m00 * a12 - a01 * a02)
    c2 = (m11 * m22 - a12 * a12, a12 * a02 - a01 * m22, a01 * a12 - m11 * a02)
    n0 = c0[0] * c0[0] + c0[1] * c0[1] + c0[2] * c0[2]
    n1 = c1[0] * c1[0] + c1[1] * c1[1] + c1[2] * c1[2]
    n2 = c2[0] * c2[0] + c2[1] * c2[1] + c2[2] * c2[2]
    c, norm2 = c0, n0
    if n1 > norm2:
        c, norm2 = c1, n1
    if n2 > norm2:
        c, norm2 = c2, n2
    if not (norm2 > 0.0 and norm2 < math.inf):
        return False
    scale = 1.0 / math.sqrt(norm2)
    vx, vy, vz = c[0] * scale, c[1] * scale, c[2] * scale
    proj = (vx * r0 + vy * r1 + vz * r2) / top
    x[0] += proj * vx
    x[1] += proj * vy
    x[2] += proj * vz
    return True


@_jit(inline="always")
def _qef(count, s, a, b, origin, box_lo, box_hi, row, vectors, values, x):
    """Into x: the point nearest the planes (point, normal) in the least-squares sense, biased to their mass
    point along flat directions, clamped inside the box [box_lo[row], box_hi[row]]. From sums over the
    `count` planes, their points taken from origin[row] (so no digits cancel): s = Σ p, a = Σ n nᵀ (3×3,
    the upper triangle set; overwritten), b = Σ n (n·p) (planes without a finite, non-zero normal count in
    s alone). vectors, values: scratch."""
    mx, my, mz = s[0] / count, s[1] / count, s[2] / count
    # r = Σ n (n·(p - m)) = b - A m
    r0 = b[0] - (a[0, 0] * mx + a[0, 1] * my + a[0, 2] * mz)
    r1 = b[1] - (a[0, 1] * mx + a[1, 1] * my + a[1, 2] * mz)
    r2 = b[2] - (a[0, 2] * mx + a[1, 2] * my + a[2, 2] * mz)
    a[1, 0], a[2, 0], a[2, 1] = a[0, 1], a[0, 2], a[1, 2]
    x[0], x[1], x[2] = mx, my, mz
    if not _one_plane(a, r0, r1, r2, x):  # the common case, a smooth patch, in closed form; else Jacobi
        _jacobi(a, vectors, values)
        top = max(values[0], values[1], values[2])
        if top > 0.0:
            for e in range(3):
                if values[e] > EIG_CUT * top:
                    proj = (vectors[0, e] * r0 + vectors[1, e] * r1 + vectors[2, e] * r2) / values[e]
                    for k in range(3):
                        x[k] += proj * vectors[k, e]
    for k in range(3):
        x[k] = min(max(x[k] + origin[row, k], box_lo[row, k]), box_hi[row, k])


@borrowing
def _project(surface, params, grid, q, box_lo, box_hi, flat_axis, tol):
    """q moved onto G = 0 along ∇G(q) (its `flat_axis` component dropped: -1 keeps all) within the box,
    by bracketed Newton: (x, y, z, G, Gx, Gy, Gz, moved). moved is False where the line finds no sign change."""
    g, gx, gy, gz = _value(surface, params, grid, q[0], q[1], q[2])
    if g == 0.0:
        return q[0], q[1], q[2], g, gx, gy, gz, True
    dx = 0.0 if flat_axis == 0 else gx
    dy = 0.0 if flat_axis == 1 else gy
    dz = 0.0 if flat_axis == 2 else gz
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not (length > 0.0 and length < math.inf and g - g == 0.0):
        return q[0], q[1], q[2], g, gx, gy, gz, False
    # the segment of the line inside the box, towards the side where G has the other sign
    towards = (-1.0 if g > 0.0 else 1.0) / length
    dx, dy, dz = towards * dx, towards * dy, towards * dz
    far = math.inf
    for k in range(3):
        step = dx if k == 0 else (dy if k == 1 else dz)
        if step > 0.0:
            far = min(far, (box_hi[k] - q[k]) / step)
        elif step < 0.0:
            far = min(far, (box_lo[k] - q[k]) / step)
    if not (far > 0.0 and far < math.inf):
        return q[0], q[1], q[2], g, gx, gy, gz, False
    fe = _value(surface, params, grid, q[0] + far * dx, q[1] + far * dy, q[2] + far * dz)[0]
    if _negative(fe) == _negative(g):
        return q[0], q[1], q[2], g, gx, gy, gz, False
    t, g2, gx2, gy2, gz2 = _root(surface, params, grid, q[0], q[1], q[2], dx, dy, dz, 0.0, g, far, fe, tol)
    return q[0] + t * dx, q[1] + t * dy, q[2] + t * dz, g2, gx2, gy2, gz2, True


@borrowing
def _crossing(surface, params, grid, n, values, base, i, j, k, axis, tol):
    """The crossing on the lattice edge from corner (i, j, k) along `axis`: (x, y, z, nx, ny, nz), normal unit."""
    size = values.shape[0]
    li, lj, lk = i - base[0], j - base[1], k - base[2]
    fa = values[li, lj, lk]
    fb = values[li + (axis == 0), lj + (axis == 1), lk + (axis == 2)]
    ox, oy, oz = _coord(grid, n, 0, i), _coord(grid, n, 1, j), _coord(grid, n, 2, k)
    ex = _coord(grid, n, 0, i + (axis == 0)) - ox
    ey = _coord(grid, n, 1, j + (axis == 1)) - oy
    ez = _coord(grid, n, 2, k + (axis == 2)) - oz
    length = abs(ex + ey + ez)
    t, g, gx, gy, gz = _root(surface, params, grid, ox, oy, oz, ex, ey, ez, 0.0, fa, 1.0, fb, tol / length)
    norm = math.sqrt(gx * gx + gy * gy + gz * gz)
    if not (norm > 0.0 and norm < math.inf):
        # no usable gradient (a singular point, or F undefined past here): the edge's own direction
        sign = 1.0 if _negative(fa) else -1.0
        gx, gy, gz, norm = sign * ex, sign * ey, sign * ez, length
    _ = size
    return ox + t * ex, oy + t * ey, oz + t * ez, gx / norm, gy / norm, gz / norm


# --- 3. vertices -------------------------------------------------------------------------


@_jit(inline="always")
def _config(values, li, lj, lk):
    c = 0
    for corner in range(8):
        if _negative(values[li + (corner & 1), lj + ((corner >> 1) & 1), lk + (corner >> 2)]):
            c |= 1 << corner
    return c


@_jit(inline="always")
def _edge_start(edge):
    """(axis, di, dj, dk): a local edge's axis and its low corner's offset in the cell."""
    axis = edge // 4
    u, v = edge & 1, (edge >> 1) & 1
    if axis == 0:
        return axis, 0, u, v
    if axis == 1:
        return axis, u, 0, v
    return axis, u, v, 0


def _vertices(
    surface, packet, use_packet, params, grid, n, base, values, gradients, cells, owned, components, component_of, tol
):
    """One vertex per patch piece of each owned cell: (keys, positions, normals, projected).

    Each sign-changing edge's crossing is found once and read by every cell around it. The crossings'
    root finding, then the QEF points' projections, run for the whole block at once (fsurf.mesh.cells._roots).
    """
    size = values.shape[0]
    counts = np.zeros(cells.shape[0] + 1, dtype=np.int64)
    marked = np.zeros(3 * size * size * size, dtype=np.uint8)
    for q in range(cells.shape[0]):
        if owned[q]:
            li, lj, lk = cells[q, 0] - base[0], cells[q, 1] - base[1], cells[q, 2] - base[2]
            c = _config(values, li, lj, lk)
            counts[q + 1] = components[c]
            for edge in range(12):
                if component_of[c, edge] >= 0:
                    axis, di, dj, dk = _edge_start(edge)
                    marked[((axis * size + li + di) * size + lj + dj) * size + lk + dk] = 1
    slots = np.flatnonzero(marked)
    ne = slots.size
    where = np.empty(3 * size * size * size, dtype=np.int32)  # an edge's row in `crossings`
    flat = values.ravel()
    # the crossings: each edge's root from its corner nearer 0 (the corner's sample is the start), as _crossing
    o, d = np.empty((ne, 3)), np.empty((ne, 3))
    t, v = np.empty(ne), np.empty((ne, 4))
    lo, hi, neg_lo, tols = np.zeros(ne), np.ones(ne), np.empty(ne, dtype=np.bool_), np.empty(ne)
    for e in range(ne):
        slot = slots[e]
        where[slot] = e
        axis, rest = slot // (size * size * size), slot % (size * size * size)
        li, lj, lk = rest // (size * size), (rest // size) % size, rest % size
        i, j, k = base[0] + li, base[1] + lj, base[2] + lk
        o[e, 0], o[e, 1], o[e, 2] = _coord(grid, n, 0, i), _coord(grid, n, 1, j), _coord(grid, n, 2, k)
        d[e, 0] = _coord(grid, n, 0, i + (axis == 0)) - o[e, 0]
        d[e, 1] = _coord(grid, n, 1, j + (axis == 1)) - o[e, 1]
        d[e, 2] = _coord(grid, n, 2, k + (axis == 2)) - o[e, 2]
        tols[e] = tol / abs(d[e, 0] + d[e, 1] + d[e, 2])
        ra = (li * size + lj) * size + lk
        rb = ((li + (axis == 0)) * size + lj + (axis == 1)) * size + lk + (axis == 2)
        fa, fb = flat[ra], flat[rb]
        neg_lo[e] = _negative(fa)
        start = ra if fa - fa == 0.0 and (not (fb - fb == 0.0) or abs(fa) <= abs(fb)) else rb
        t[e] = 0.0 if start == ra else 1.0
        v[e, 0] = flat[start]
        for c in range(3):
            v[e, 1 + c] = gradients[start, c]
    _roots(surface, packet, use_packet, params, grid, o, d, t, v, lo, hi, neg_lo, tols, ne)
    crossings = np.empty((ne, 6))
    for e in range(ne):
        for c in range(3):
            crossings[e, c] = o[e, c] + t[e] * d[e, c]
        gx, gy, gz = v[e, 1], v[e, 2], v[e, 3]
        norm = math.sqrt(gx * gx + gy * gy + gz * gz)
        if not (norm > 0.0 and norm < math.inf):
            # no usable gradient (a singular point, or F undefined past here): the edge's own direction
            sign = 1.0 if neg_lo[e] else -1.0
            gx, gy, gz, norm = sign * d[e, 0], sign * d[e, 1], sign * d[e, 2], abs(d[e, 0] + d[e, 1] + d[e, 2])
        crossings[e, 3], crossings[e, 4], crossings[e, 5] = gx / norm, gy / norm, gz / norm
    offsets = np.cumsum(counts)
    total = offsets[-1]
    keys = np.empty(total, dtype=np.int64)
    # each piece: its QEF point, its cell's box (lo, hi), and the rows of its crossings
    qpoint, cell_lo, cell_hi = np.empty((total, 3)), np.empty((total, 3)), np.empty((total, 3))
    inner_lo, inner_hi = np.empty((total, 3)), np.empty((total, 3))
    rows = np.empty((total, 12), dtype=np.int32)
    rows_count = np.empty(total, dtype=np.int64)
    sums, scratch, b = np.empty(3), np.empty((3, 3)), np.empty(3)
    vectors, values3, x = np.empty((3, 3)), np.empty(3), np.empty(3)
    for q in range(cells.shape[0]):
        if counts[q + 1] == 0:
            continue
        i, j, k = cells[q, 0], cells[q, 1], cells[q, 2]
        li, lj, lk = i - base[0], j - base[1], k - base[2]
        c = _config(values, li, lj, lk)
        index = (i, j, k)
        for piece in range(components[c]):
            out = offsets[q] + piece
            for a in range(3):
                cell_lo[out, a], cell_hi[out, a] = _coord(grid, n, a, index[a]), _coord(grid, n, a, index[a] + 1)
                inset = MARGIN * (cell_hi[out, a] - cell_lo[out, a])
                # the QEF point keeps off faces shared with another cell (the box's own faces are no one else's)
                inner_lo[out, a] = cell_lo[out, a] + (inset if index[a] > 0 else 0.0)
                inner_hi[out, a] = cell_hi[out, a] - (inset if index[a] + 1 < n[a] else 0.0)
            m = 0
            sums[:] = 0.0
            scratch[:, :] = 0.0
            b[:] = 0.0
            for edge in range(12):
                if component_of[c, edge] != piece:
                    continue
                axis, di, dj, dk = _edge_start(edge)
                row = where[((axis * size + li + di) * size + lj + dj) * size + lk + dk]
                rows[out, m] = row
                m += 1
                px = crossings[row, 0] - cell_lo[out, 0]
                py = crossings[row, 1] - cell_lo[out, 1]
                pz = crossings[row, 2] - cell_lo[out, 2]
                sums[0] += px
                sums[1] += py
                sums[2] += pz
                nx, ny, nz = crossings[row, 3], crossings[row, 4], crossings[row, 5]
                if not (nx - nx == 0.0 and ny - ny == 0.0 and nz - nz == 0.0) or nx * nx + ny * ny + nz * nz == 0.0:
                    continue
                dist = nx * px + ny * py + nz * pz
                b[0] += nx * dist
                b[1] += ny * dist
                b[2] += nz * dist
                scratch[0, 0] += nx * nx
                scratch[0, 1] += nx * ny
                scratch[0, 2] += nx * nz
                scratch[1, 1] += ny * ny
                scratch[1, 2] += ny * nz
                scratch[2, 2] += nz * nz
            rows_count[out] = m
            _qef(m, sums, scratch, b, cell_lo, inner_lo, inner_hi, out, vectors, values3, x)
            qpoint[out, 0], qpoint[out, 1], qpoint[out, 2] = x[0], x[1], x[2]
            keys[out] = _lin(n, i, j, k) * 4 + piece
    positions, found = np.empty((total, 3)), np.empty((total, 4))
    projected = np.empty(total, dtype=np.uint8)
    _projections(
        surface, packet, use_packet, params, grid, qpoint, cell_lo, cell_hi, tol, total, positions, found, projected
    )
    failed = np.flatnonzero(projected == 0)
    if failed.size:
        # the line from the QEF point leaves the cell first (a part about a cell thin): from the crossings'
        # mass point instead, else the crossing nearest the mass point
        nf = failed.size
        mass, f_lo, f_hi = np.empty((nf, 3)), np.empty((nf, 3)), np.empty((nf, 3))
        for a in range(nf):
            out = failed[a]
            m = rows_count[out]
            for axis in range(3):
                mass[a, axis] = 0.0
                for e in range(m):
                    mass[a, axis] += crossings[rows[out, e], axis] / m
                mass[a, axis] = min(max(mass[a, axis], inner_lo[out, axis]), inner_hi[out, axis])
                f_lo[a, axis], f_hi[a, axis] = cell_lo[out, axis], cell_hi[out, axis]
        again, again_v = np.empty((nf, 3)), np.empty((nf, 4))
        again_moved = np.empty(nf, dtype=np.uint8)
        _projections(surface, packet, use_packet, params, grid, mass, f_lo, f_hi, tol, nf, again, again_v, again_moved)
        for a in range(nf):
            out = failed[a]
            projected[out] = again_moved[a]
            if again_moved[a]:
                positions[out], found[out] = again[a], again_v[a]
                continue
            near, best = 0, math.inf
            for e in range(rows_count[out]):
                row = rows[out, e]
                d2 = (crossings[row, 0] - mass[a, 0]) ** 2 + (crossings[row, 1] - mass[a, 1]) ** 2
                d2 += (crossings[row, 2] - mass[a, 2]) ** 2
                if d2 < best:
                    near, best = row, d2
            # the crossing lies on the cell's boundary, shared with its neighbours: nudged into
            # this cell, so no two cells' vertices coincide (and off F = 0 by NUDGE of a cell at most)
            for axis in range(3):
                centre = 0.5 * (cell_lo[out, axis] + cell_hi[out, axis])
                positions[out, axis] = crossings[near, axis] + NUDGE * (centre - crossings[near, axis])
            g, gx, gy, gz = _value(surface, params, grid, positions[out, 0], positions[out, 1], positions[out, 2])
            found[out, 0], found[out, 1], found[out, 2], found[out, 3] = g, gx, gy, gz
    normals = np.empty((total, 3))
    for out in range(total):
        norm = math.sqrt(found[out, 1] ** 2 + found[out, 2] ** 2 + found[out, 3] ** 2)
        for axis in range(3):
            normals[out, axis] = found[out, 1 + axis] / norm
    return keys, positions, normals, projected


# --- 4. faces --------------------------------------------------------------------------


@_jit(inline="always")
def _others(axis):
    if axis == 0:
        return 1, 2
    if axis == 1:
        return 0, 2
    return 0, 1


def _faces(values, base, n, cells, owned, mask, component_of, arcs):
    """The quads of the sign-changing edges the block owns: (quads (Q, 4) keys, tube (Q,) 0/1, edges (Q, 4)
    its lower corner and axis, dropped) — tube marks quads that need the fan (see the module docstring)."""
    counts = np.zeros(cells.shape[0] * 3, dtype=np.uint8)
    for q in range(cells.shape[0]):
        if not owned[q]:
            continue
        idx = (cells[q, 0], cells[q, 1], cells[q, 2])
        for axis in range(3):
            a1, a2 = _others(axis)
            if idx[a1] < 1 or idx[a2] < 1:
                continue  # the edge lies on the box: no cells on its other side
            li, lj, lk = idx[0] - base[0], idx[1] - base[1], idx[2] - base[2]
            fa = values[li, lj, lk]
            fb = values[li + (axis == 0), lj + (axis == 1), lk + (axis == 2)]
            if _negative(fa) != _negative(fb):
                counts[q * 3 + axis] = 1
    slots = np.flatnonzero(counts)
    quads = np.empty((slots.size, 4), dtype=np.int64)
    tube = np.zeros(slots.size, dtype=np.uint8)
    edges = np.empty((slots.size, 4), dtype=np.int64)
    dropped = np.zeros(slots.size, dtype=np.uint8)
    corner, cell, lcell = np.empty(3, dtype=np.int64), np.empty(3, dtype=np.int64), np.empty(3, dtype=np.int64)
    configs, pieces = np.empty(4, dtype=np.int64), np.empty(4, dtype=np.int64)
    for s in range(slots.size):
        q, axis = slots[s] // 3, slots[s] % 3
        a1, a2 = _others(axis)
        for a in range(3):
            corner[a] = cells[q, a]
        edges[s, 0], edges[s, 1], edges[s, 2], edges[s, 3] = corner[0], corner[1], corner[2], axis
        low_negative = _negative(values[corner[0] - base[0], corner[1] - base[1], corner[2] - base[2]])
        for v in range(4):
            du = -1 if v == 0 or v == 3 else 0
            dv = -1 if v == 0 or v == 1 else 0
            for a in range(3):
                cell[a] = corner[a]
            cell[a1] += du
            cell[a2] += dv
            for a in range(3):
                lcell[a] = cell[a] - base[a]
            if not mask[lcell[0], lcell[1], lcell[2]]:
                dropped[s] = 1
                break
            c = _config(values, lcell[0], lcell[1], lcell[2])
            local = 4 * axis + (-du) + 2 * (-dv)
            configs[v], pieces[v] = c, component_of[c, local]
            quads[s, v] = _lin(n, cell[0], cell[1], cell[2]) * 4 + pieces[v]
        if dropped[s]:
            continue
        # sides: (q0, q1) and (q3, q2) differ along a1, (q1, q2) and (q0, q3) along a2; face index 2 axis + side
        for lower, upper, b in ((0, 1, a1), (3, 2, a1), (1, 2, a2), (0, 3, a2)):
            if arcs[configs[lower], pieces[lower], 2 * b + 1] == 2 and arcs[configs[upper], pieces[upper], 2 * b] == 2:
                tube[s] = 1
        right_handed = axis != 1  # (a1, a2, axis) is a right-handed frame for x and z edges
        if low_negative != right_handed:
            quads[s, 1], quads[s, 3] = quads[s, 3], quads[s, 1]
    return quads, tube, edges, dropped


@_jit(inline="always")
def _lin(n, i, j, k):
    """A cell's (or corner's) number, block by block (n[3] cells a block side): a block's cells are
    numbered together, so its vertices are neighbours in the sorted keys that fsurf.mesh.join looks up."""
    b = n[3]
    nb1, nb2 = n[1] // b + 1, n[2] // b + 1  # blocks an axis, corners included
    return (((i // b) * nb1 + j // b) * nb2 + k // b) * b * b * b + ((i % b) * b + j % b) * b + k % b


@_jit(inline="always")
def _lin_total(n):
    b = n[3]
    return (n[0] // b + 1) * (n[1] // b + 1) * (n[2] // b + 1) * b * b * b


def _fans(surface, params, grid, n, base, values, quads, tube, edges, arcs, face_partner, face_arc, tol):
    """The tube quads as fans around their edge's crossing, with a vertex on each doubly joined face arc:
    (triangles (T, 3) keys, extra vertex keys, positions, normals). Serial: tubes are rare."""
    cells_total = _lin_total(n)
    face_base = 4 * cells_total
    edge_base = face_base + 6 * cells_total
    picked = np.flatnonzero(tube)
    triangles = np.empty((picked.size * 8, 3), dtype=np.int64)
    keys = np.empty(picked.size * 5, dtype=np.int64)
    positions = np.empty((picked.size * 5, 3))
    normals = np.empty((picked.size * 5, 3))
    t_count, v_count = 0, 0
    for s in picked:
        corner = edges[s, :3].copy()
        axis = edges[s, 3]
        a1, a2 = _others(axis)
        lc = corner - base
        low_negative = _negative(values[lc[0], lc[1], lc[2]])
        swapped = low_negative != (axis != 1)
        ring = quads[s].copy()
        if swapped:
            ring[1], ring[3] = ring[3], ring[1]
        # the centre: the edge's own crossing
        x, y, z, nx, ny, nz = _crossing(
            surface, params, grid, n, values, base, corner[0], corner[1], corner[2], axis, tol
        )
        centre = edge_base + _lin(n, corner[0], corner[1], corner[2]) * 3 + axis
        keys[v_count] = centre
        positions[v_count, 0], positions[v_count, 1], positions[v_count, 2] = x, y, z
        normals[v_count, 0], normals[v_count, 1], normals[v_count, 2] = nx, ny, nz
        v_count += 1
        polygon = np.empty(8, dtype=np.int64)
        m = 0
        for v in range(4):
            polygon[m] = ring[v]
            m += 1
            # the side from ring[v] to ring[v + 1]: (lower cell offset, face axis)
            if v == 0:
                lower, b = (-1, -1), a1
            elif v == 1:
                lower, b = (0, -1), a2
            elif v == 2:
                lower, b = (-1, 0), a1
            else:
                lower, b = (-1, -1), a2
            cell = corner.copy()
            cell[a1] += lower[0]
            cell[a2] += lower[1]
            upper = cell.copy()
            upper[b] += 1
            # is this side doubly joined? read both pieces' arc counts again from the quad's own keys
            lo_key = ring[v] if (v == 0 or v == 1) else ring[(v + 1) % 4]
            hi_key = ring[(v + 1) % 4] if (v == 0 or v == 1) else ring[v]
            lcell, ucell = cell - base, upper - base
            c_lo = _config(values, lcell[0], lcell[1], lcell[2])
            c_hi = _config(values, ucell[0], ucell[1], ucell[2])
            if not (arcs[c_lo, lo_key % 4, 2 * b + 1] == 2 and arcs[c_hi, hi_key % 4, 2 * b] == 2):
                continue
            t1, t2 = _others(b)
            pattern = 0
            for c in range(4):
                q = lcell.copy()
                q[b] += 1
                q[t1] += c & 1
                q[t2] += c >> 1
                if _negative(values[q[0], q[1], q[2]]):
                    pattern |= 1 << c
            mine = (corner[t2] - cell[t2]) if axis == t1 else 2 + (corner[t1] - cell[t1])
            arc = face_arc[pattern, mine]
            ends = np.empty((2, 6))
            for which in range(2):
                fe = mine if which == 0 else face_partner[pattern, mine]
                start = cell.copy()
                start[b] += 1
                if fe < 2:
                    start[t2] += fe
                    along = t1
                else:
                    start[t1] += fe - 2
                    along = t2
                ends[which] = _crossing(
                    surface, params, grid, n, values, base, start[0], start[1], start[2], along, tol
                )
            mid = np.empty(3)
            box_lo, box_hi = np.empty(3), np.empty(3)
            for a in range(3):
                mid[a] = 0.5 * (ends[0, a] + ends[1, a])
                box_lo[a] = _coord(grid, n, a, cell[a])
                box_hi[a] = _coord(grid, n, a, cell[a] + 1)
            box_lo[b] = box_hi[b] = _coord(grid, n, b, cell[b] + 1)
            px, py, pz, g, gx, gy, gz, moved = _project(surface, params, grid, mid, box_lo, box_hi, b, tol)
            if not moved:
                # the arc bulges past the face's edges: from the first crossing, nudged into the face
                for a in range(3):
                    inward = 0.5 * (box_lo[a] + box_hi[a]) - ends[0, a]
                    mid[a] = ends[0, a] + NUDGE * inward
                px, py, pz, g, gx, gy, gz, _ = _project(surface, params, grid, mid, box_lo, box_hi, b, tol)
            norm = math.sqrt(gx * gx + gy * gy + gz * gz)
            keys[v_count] = face_base + (_lin(n, cell[0], cell[1], cell[2]) * 3 + b) * 2 + arc
            positions[v_count, 0], positions[v_count, 1], positions[v_count, 2] = px, py, pz
            normals[v_count, 0], normals[v_count, 1], normals[v_count, 2] = gx / norm, gy / norm, gz / norm
            polygon[m] = keys[v_count]
            v_count += 1
            m += 1
        for v in range(m):
            a, b2 = polygon[v], polygon[(v + 1) % m]
            if swapped:
                a, b2 = b2, a
            triangles[t_count, 0], triangles[t_count, 1], triangles[t_count, 2] = centre, a, b2
            t_count += 1
    return triangles[:t_count], keys[:v_count], positions[:v_count], normals[:v_count]


def _compile_serial(signature, function):
    """`function` compiled for `signature` and cached like a jitcache.Entry, but serial: blocks
    run in parallel on threads instead (the stages release the GIL). A parallel region per stage and
    block cost 10-20 ms of thread wake-ups on a busy machine, more than most blocks' work."""
    with compiled_modules():
        return njit(signature, cache=True, nogil=True, error_model="numpy")(function)


@functools.cache
def load():
    """The compiled stages (numba's cache keeps them per machine): (level, sample, vertices, faces, fans)."""
    f8, i8, u8, i1 = types.float64, types.int64, types.uint8, types.int8
    f8_1d, i8_1d = f8[::1], i8[::1]
    cells_t = i8[:, ::1]
    values_t = f8[:, :, ::1]
    level = _compile_serial(
        u8[::1](interval_type, interval_type, types.boolean, f8_1d, f8_1d, i8_1d, i8_1d, i8_1d, cells_t, i8), _level
    )
    sample = _compile_serial(
        types.Tuple((values_t, f8[:, ::1], u8[:, :, ::1]))(
            surface_type, packet_type, types.boolean, f8_1d, f8_1d, i8_1d, i8_1d, cells_t, i8
        ),
        _sample,
    )
    vertices = _compile_serial(
        types.Tuple((i8_1d, f8[:, ::1], f8[:, ::1], u8[::1]))(
            surface_type,
            packet_type,
            types.boolean,
            f8_1d,
            f8_1d,
            i8_1d,
            i8_1d,
            values_t,
            f8[:, ::1],
            cells_t,
            u8[::1],
            i1[::1],
            i1[:, ::1],
            f8,
        ),
        _vertices,
    )
    faces = _compile_serial(
        types.Tuple((cells_t, u8[::1], cells_t, u8[::1]))(
            values_t, i8_1d, i8_1d, cells_t, u8[::1], u8[:, :, ::1], i1[:, ::1], i1[:, :, ::1]
        ),
        _faces,
    )
    fans = _compile_serial(
        types.Tuple((cells_t, i8_1d, f8[:, ::1], f8[:, ::1]))(
            surface_type,
            f8_1d,
            f8_1d,
            i8_1d,
            i8_1d,
            values_t,
            cells_t,
            u8[::1],
            cells_t,
            i1[:, :, ::1],
            i1[:, ::1],
            i1[:, ::1],
            f8,
        ),
        _fans,
    )
    return level, sample, vertices, faces, fans


@functools.cache
def no_packet():
    """A compiled stand-in for the packet kernel where a mesh is made with the point kernel alone."""
    return _compile_serial(packet_signature, _no_packet)
