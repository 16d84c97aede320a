"""corner signs of a cell → its surface patches: the Manifold Dual Contouring table, derived, not typed.

A cell's 8 corners are numbered c = cx + 2 cy + 4 cz; its 12 edges 4 a + u + 2 v,
a the edge's axis and (u, v) its coordinates on the other two axes in
increasing order. A sign-changing edge carries one crossing of the surface.

On each face the crossings are paired: two crossings pair up; four (the
ambiguous, diagonal pattern) pair so that the negative corners connect
across the face (each positive corner is cut off alone). The rule reads
only the face's own four corners, so the two cells sharing a face pair its
crossings alike. Every crossing lies on two faces of the cell and is paired
on each, so the pairs form cycles: one cycle per connected piece of the
cell's marching-cubes patch, and one mesh vertex per cycle (not per cell),
which is what keeps the mesh manifold where one cell holds two sheets.

A face is described in its own frame, the same from both cells: for a face
normal to axis b with the other axes t1 < t2, corners are c1 + 2 c2 and its
edges are 0 + c2 (along t1 at t2 = c2) and 2 + c1 (along t2 at t1 = c1). The
arcs (paired crossings) of a face are numbered by their lowest edge there.
"""

from __future__ import annotations

import functools

import numpy as np


def _others(axis: int) -> tuple[int, int]:
    return tuple(a for a in range(3) if a != axis)


def cell_edge(axis: int, coords: tuple[int, int, int]) -> int:
    """The local edge along `axis` through the cell corner coordinates `coords` (its own axis ignored)."""
    u_axis, v_axis = _others(axis)
    return 4 * axis + coords[u_axis] + 2 * coords[v_axis]


def edge_corners(edge: int) -> tuple[int, int]:
    """The corners at the low and high end of a local edge."""
    axis, uv = divmod(edge, 4)
    u_axis, v_axis = _others(axis)
    coords = [0, 0, 0]
    coords[u_axis], coords[v_axis] = uv % 2, uv // 2
    low = coords[0] + 2 * coords[1] + 4 * coords[2]
    return low, low + (1 << axis)


def face_pairs(pattern: int) -> list[tuple[int, int]]:
    """The paired face edges of a face whose negative corners are the bits of `pattern` (face frame)."""
    neg = [(pattern >> c) & 1 for c in range(4)]
    ends = {0: (0, 1), 1: (2, 3), 2: (0, 2), 3: (1, 3)}  # face edge → its two face corners
    crossing = [e for e in range(4) if neg[ends[e][0]] != neg[ends[e][1]]]
    if len(crossing) == 2:
        return [tuple(crossing)]
    if len(crossing) == 4:
        # negatives connect across the face: each positive corner's two edges pair up
        return [tuple(e for e in range(4) if c in ends[e]) for c in range(4) if not neg[c]]
    return []


@functools.cache
def face_tables() -> tuple[np.ndarray, np.ndarray]:
    """(partner[16, 4], arc[16, 4]): each face edge's paired edge and arc number, -1 where it has no crossing."""
    partner = np.full((16, 4), -1, dtype=np.int8)
    arc = np.full((16, 4), -1, dtype=np.int8)
    for pattern in range(16):
        for number, (e1, e2) in enumerate(sorted(face_pairs(pattern))):
            partner[pattern, e1], partner[pattern, e2] = e2, e1
            arc[pattern, e1] = arc[pattern, e2] = number
    return partner, arc


def face_frame(axis: int, side: int) -> tuple[list[int], list[int]]:
    """A cell face's corners (cell numbering) in face order, and its face edges as cell edges."""
    t1, t2 = _others(axis)
    corners, edges = [], []
    for c in range(4):
        coords = [0, 0, 0]
        coords[axis], coords[t1], coords[t2] = side, c % 2, c // 2
        corners.append(coords[0] + 2 * coords[1] + 4 * coords[2])
    for e in range(4):
        coords = [0, 0, 0]
        coords[axis] = side
        if e < 2:
            coords[t2] = e
            edges.append(cell_edge(t1, tuple(coords)))
        else:
            coords[t1] = e - 2
            edges.append(cell_edge(t2, tuple(coords)))
    return corners, edges


@functools.cache
def cell_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(components[256], component_of_edge[256, 12], arcs[256, 4, 6]) for every corner sign pattern.

    component_of_edge is -1 on edges without a crossing; arcs[config, k, face]
    counts the arcs cycle k has on face 2 axis + side (0, 1 or 2).
    """
    partner, _ = face_tables()
    frames = [face_frame(axis, side) for axis in range(3) for side in range(2)]
    components = np.zeros(256, dtype=np.int8)
    component_of = np.full((256, 12), -1, dtype=np.int8)
    arcs = np.zeros((256, 4, 6), dtype=np.int8)
    for config in range(256):
        links: dict[int, list[tuple[int, int]]] = {}  # edge → [(other edge, face)]
        for face, (corners, edges) in enumerate(frames):
            pattern = sum(((config >> c) & 1) << i for i, c in enumerate(corners))
            for e in range(4):
                if partner[pattern, e] >= 0:
                    links.setdefault(edges[e], []).append((edges[partner[pattern, e]], face))
        count = 0
        for start in sorted(links):
            if component_of[config, start] >= 0:
                continue
            edge, came = start, None
            while component_of[config, edge] < 0:  # walk the cycle
                component_of[config, edge] = count
                step = next(link for link in links[edge] if link[1] != came)
                arcs[config, count, step[1]] += 1
                edge, came = step
            count += 1
        components[config] = count
    return components, component_of, arcs
