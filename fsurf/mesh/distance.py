"""triangles → their (signed) distance at the nodes of a grid, compiled: what `fsurf sample model.stl` writes.

The paper's §4 the other way round: any closed mesh becomes a field fsurf
can render as a Fourier series. Distances are exact near the surface: each
triangle gives its distance to the grid nodes in its bounding box grown by
BAND cells. Further out, each node takes the nearest of the triangles its
neighbours found, sweeping the grid forwards and backwards along each axis
(closest-triangle propagation, as in Batty's SDFGen): exact wherever the
nearest triangle of a node is one of its neighbours', which is almost
everywhere. The sign comes from the angle-weighted pseudo-normal of the
nearest feature (face, edge or vertex; Bærentzen and Aanæs), which is exact
for a closed, consistently oriented mesh; so a mesh that is not closed is
refused by the caller (fsurf.app.sampling), or sampled unsigned.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit, prange, types

from fsurf.jitcache import Entry, borrowing

BAND = 2  # grid cells around each triangle's bounding box where distances are computed exactly
SWEEPS = 2  # rounds of the six axis sweeps that carry the nearest triangle outwards

_jit = functools.partial(njit, nogil=True, error_model="numpy")


@borrowing
def _closest(px, py, pz, a, b, c):
    """The point of triangle abc nearest p and where it lies: 0 inside the face, 1-3 on edge ab, bc, ca,
    4-6 at vertex a, b, c (Ericson, Real-Time Collision Detection, 5.1.5)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2], 4
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2], 5
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a[0] + v * abx, a[1] + v * aby, a[2] + v * abz, 1
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2], 6
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a[0] + w * acx, a[1] + w * acy, a[2] + w * acz, 3
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2]), 2
    denom = 1.0 / (va + vb + vc)
    v, w = vb * denom, vc * denom
    return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w, 0


@borrowing
def _distance(vertices, faces, t, px, py, pz):
    a, b, c = vertices[faces[t, 0]], vertices[faces[t, 1]], vertices[faces[t, 2]]
    qx, qy, qz, _ = _closest(px, py, pz, a, b, c)
    return math.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)


def _band(vertices, faces, axes_x, axes_y, axes_z, lo, step, best, nearest):
    """Exact distances from each triangle to the nodes of its bounding box grown by BAND cells.
    Parallel over slabs of x, so no two threads write the same node."""
    nx = axes_x.size
    boxes = np.empty((faces.shape[0], 6), dtype=np.int64)
    for t in range(faces.shape[0]):
        for k in range(3):
            vmin = min(vertices[faces[t, 0], k], vertices[faces[t, 1], k], vertices[faces[t, 2], k])
            vmax = max(vertices[faces[t, 0], k], vertices[faces[t, 1], k], vertices[faces[t, 2], k])
            boxes[t, k] = int(math.floor((vmin - lo[k]) / step[k])) - BAND
            boxes[t, 3 + k] = int(math.ceil((vmax - lo[k]) / step[k])) + BAND
    for i in prange(nx):
        for t in range(faces.shape[0]):
            if i < boxes[t, 0] or i > boxes[t, 3]:
                continue
            for j in range(max(0, boxes[t, 1]), min(axes_y.size - 1, boxes[t, 4]) + 1):
                for k in range(max(0, boxes[t, 2]), min(axes_z.size - 1, boxes[t, 5]) + 1):
                    d = _distance(vertices, faces, t, axes_x[i], axes_y[j], axes_z[k])
                    if d < best[i, j, k]:
                        best[i, j, k], nearest[i, j, k] = d, t


@borrowing
def _try(vertices, faces, axes_x, axes_y, axes_z, best, nearest, i, j, k, t):
    if t >= 0 and t != nearest[i, j, k]:
        d = _distance(vertices, faces, t, axes_x[i], axes_y[j], axes_z[k])
        if d < best[i, j, k]:
            best[i, j, k], nearest[i, j, k] = d, t


def _sweep(vertices, faces, axes_x, axes_y, axes_z, best, nearest, rounds):
    """Carry nearest triangles along each axis, both ways (lines in parallel)."""
    nx, ny, nz = best.shape
    for _ in range(rounds):
        for j in prange(ny):
            for k in range(nz):
                for i in range(1, nx):
                    _try(vertices, faces, axes_x, axes_y, axes_z, best, nearest, i, j, k, nearest[i - 1, j, k])
                for i in range(nx - 2, -1, -1):
                    _try(vertices, faces, axes_x, axes_y, axes_z, best, nearest, i, j, k, nearest[i + 1, j, k])
        for i in prange(nx):
            for k in range(nz):
                for j in range(1, ny):
                    _try(vertices, faces, axes_x, axes_y, axes_z, best, nearest, i, j, k, nearest[i, j - 1, k])
                for j in range(ny - 2, -1, -1):
                    _try(vertices, faces, axes_x, axes_y, axes_z, best, nearest, i, j, k, nearest[i, j + 1, k])
        for i in prange(nx):
            for j in range(ny):
                for k in range(1, nz):
                    _try(vertices, faces, axes_x, axes_y, axes_z, best, nearest, i, j, k, nearest[i, j, k - 1])
                for k in range(nz - 2, -1, -1):
                    _try(vertices, faces, axes_x, axes_y, axes_z, best, nearest, i, j, k, nearest[i, j, k + 1])


def _signs(vertices, faces, face_normals, edge_normals, vertex_normals, axes_x, axes_y, axes_z, nearest, best):
    """best *= -1 where the node is behind the pseudo-normal of its nearest feature."""
    nx, ny, nz = best.shape
    for i in prange(nx):
        for j in range(ny):
            for k in range(nz):
                t = nearest[i, j, k]
                px, py, pz = axes_x[i], axes_y[j], axes_z[k]
                a, b, c = vertices[faces[t, 0]], vertices[faces[t, 1]], vertices[faces[t, 2]]
                qx, qy, qz, where = _closest(px, py, pz, a, b, c)
                if where == 0:
                    n = face_normals[t]
                elif where <= 3:
                    n = edge_normals[t, where - 1]
                else:
                    n = vertex_normals[faces[t, where - 4]]
                if (px - qx) * n[0] + (py - qy) * n[1] + (pz - qz) * n[2] < 0.0:
                    best[i, j, k] = -best[i, j, k]


def pseudo_normals(vertices: np.ndarray, faces: np.ndarray):
    """(face, edge (F, 3) for edges ab, bc, ca, vertex) pseudo-normals of a closed mesh."""
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(cross, axis=1, keepdims=True)
    face_normals = np.where(length > 0, cross / np.where(length > 0, length, 1), 0.0)
    # an edge's: the sum of its two faces' normals
    pairs = np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], axis=1).reshape(-1, 2)
    keys = np.sort(pairs, axis=1)
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    sums = np.repeat(face_normals, 3, axis=0)
    grouped = keys[order]
    starts = np.flatnonzero(np.r_[True, np.any(grouped[1:] != grouped[:-1], axis=1)])
    totals = np.add.reduceat(sums[order], starts, axis=0)
    group_of = np.repeat(np.arange(starts.size), np.diff(np.r_[starts, order.size]))
    edge_normals = np.empty_like(sums)
    edge_normals[order] = totals[group_of]
    # a vertex's: its faces' normals weighted by their angles there
    angles = np.empty((faces.shape[0], 3))
    for c in range(3):
        u = tri[:, (c + 1) % 3] - tri[:, c]
        v = tri[:, (c + 2) % 3] - tri[:, c]
        cos = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
        angles[:, c] = np.arccos(np.clip(cos, -1.0, 1.0))
    vertex_normals = np.zeros_like(vertices)
    for c in range(3):
        np.add.at(vertex_normals, faces[:, c], face_normals * angles[:, c : c + 1])
    return face_normals, edge_normals.reshape(-1, 3, 3), vertex_normals


def distances(vertices: np.ndarray, faces: np.ndarray, bounds, shape, signed: bool) -> np.ndarray:
    """The distance from each node of a grid (`shape` nodes over `bounds`, both ends included) to the
    triangles; negative behind them when `signed` (the mesh closed, faces turned outwards)."""
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    axes = [np.linspace(lo, hi, n) for (lo, hi), n in zip(bounds, shape, strict=True)]
    lo = np.array([b[0] for b in bounds], dtype=np.float64)
    step = np.array([(b[1] - b[0]) / (n - 1) for b, n in zip(bounds, shape, strict=True)])
    best = np.full(shape, np.inf)
    nearest = np.full(shape, -1, dtype=np.int64)
    band, sweep, signs = _compiled()
    band(vertices, faces, *axes, lo, step, best, nearest)
    if (nearest < 0).all():  # the mesh lies outside the box: start from its first triangle
        nearest[0, 0, 0] = 0
        best[0, 0, 0] = _distance(vertices, faces, 0, axes[0][0], axes[1][0], axes[2][0])
    sweep(vertices, faces, *axes, best, nearest, SWEEPS)
    if signed:
        face_n, edge_n, vertex_n = pseudo_normals(vertices, faces)
        signs(vertices, faces, face_n, edge_n, vertex_n, *axes, nearest, best)
    return best


def _types():
    f8_1d, f8_2d, f8_3d = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
    i8_2d, i8_3d = types.int64[:, ::1], types.int64[:, :, ::1]
    return f8_1d, f8_2d, f8_3d, i8_2d, i8_3d, (f8_2d, i8_2d), (f8_1d, f8_1d, f8_1d)


def _band_signature():
    f8_1d, _, f8_3d, _, i8_3d, mesh, axes = _types()
    return types.void(*mesh, *axes, f8_1d, f8_1d, f8_3d, i8_3d)


def _sweep_signature():
    _, _, f8_3d, _, i8_3d, mesh, axes = _types()
    return types.void(*mesh, *axes, f8_3d, i8_3d, types.int64)


def _signs_signature():
    _, f8_2d, f8_3d, _, i8_3d, mesh, axes = _types()
    return types.void(*mesh, f8_2d, f8_3d, f8_2d, *axes, i8_3d, f8_3d)


ENTRIES = (
    Entry("mesh distance band", _band, _band_signature, estimate_s=3.0),
    Entry("mesh distance sweep", _sweep, _sweep_signature, estimate_s=3.0),
    Entry("mesh distance signs", _signs, _signs_signature, estimate_s=3.0),
)


def _compiled():
    """(band, sweep, signs), parallel, compiled once per machine (numba's cache keeps them)."""
    return tuple(entry.load() for entry in ENTRIES)
