"""quads and fans by vertex number or key → triangles by vertex number, compiled: the end of fsurf.app.mesh.

A block names its own vertices by number and the vertices it shares (its
neighbours', and the fans' extra vertices) by global key, stored as -(key + 1);
here each key is looked up (a bucket table over the sorted keys, then a short
binary search) and each quad is split along its shorter diagonal, in one
parallel pass that writes the triangles in place: NumPy's version of the same
(searchsorted, fancy indexing, where) made a handful of temporaries the size
of the mesh and took several times longer.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, types

from fsurf.jitcache import Entry, borrowing

BUCKET = 4  # keys per bucket of the lookup table, on average


@borrowing
def _find(sorted_keys, order, starts, shift, key):
    """The vertex number of `key`, or -1 where no block made it: its bucket (key >> shift) from `starts`,
    then a binary search inside it, so a lookup touches two or three cache lines, not twenty. Compiled
    without reference counting: counting three shared arrays at each of a quad's four lookups cost more
    than the search (2M quads joined in 0.81 s with it, 0.44 s without)."""
    bucket = key >> shift
    if bucket < 0 or bucket + 1 >= starts.size:
        return -1
    lo, hi = starts[bucket], starts[bucket + 1]
    while lo < hi:
        mid = (lo + hi) >> 1
        if sorted_keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < sorted_keys.size and sorted_keys[lo] == key:
        return order[lo]
    return -1


@njit(nogil=True, inline="always")
def _vertex(sorted_keys, order, starts, shift, ref):
    """A face's reference: a vertex number (≥ 0) as it is, a key (-(key + 1)) looked up."""
    return ref if ref >= 0 else _find(sorted_keys, order, starts, shift, -ref - 1)


def _join(sorted_keys, order, starts, shift, quads, fans, positions, faces, found):
    """faces[2 q], faces[2 q + 1]: quad q's triangles; faces[2 Q + f]: fan triangle f; found: 0 where a key
    was missing (its rows are dropped by the caller)."""
    nq = quads.shape[0]
    for q in prange(nq):
        v0 = _vertex(sorted_keys, order, starts, shift, quads[q, 0])
        v1 = _vertex(sorted_keys, order, starts, shift, quads[q, 1])
        v2 = _vertex(sorted_keys, order, starts, shift, quads[q, 2])
        v3 = _vertex(sorted_keys, order, starts, shift, quads[q, 3])
        ok = v0 >= 0 and v1 >= 0 and v2 >= 0 and v3 >= 0
        found[q] = ok
        if not ok:
            continue
        d02 = d13 = 0.0
        for k in range(3):
            d02 += (positions[v0, k] - positions[v2, k]) ** 2
            d13 += (positions[v1, k] - positions[v3, k]) ** 2
        if d02 <= d13:
            faces[2 * q, 0], faces[2 * q, 1], faces[2 * q, 2] = v0, v1, v2
            faces[2 * q + 1, 0], faces[2 * q + 1, 1], faces[2 * q + 1, 2] = v0, v2, v3
        else:
            faces[2 * q, 0], faces[2 * q, 1], faces[2 * q, 2] = v0, v1, v3
            faces[2 * q + 1, 0], faces[2 * q + 1, 1], faces[2 * q + 1, 2] = v1, v2, v3
    for f in prange(fans.shape[0]):
        ok = 1
        for c in range(3):
            faces[2 * nq + f, c] = _vertex(sorted_keys, order, starts, shift, fans[f, c])
            if faces[2 * nq + f, c] < 0:
                ok = 0
        found[nq + f] = ok


def _signature():
    i8_1d, i8_2d = types.int64[::1], types.int64[:, ::1]
    return types.void(i8_1d, i8_1d, i8_1d, types.int64, i8_2d, i8_2d, types.float64[:, ::1], i8_2d, types.uint8[::1])


ENTRY = Entry("mesh join", _join, _signature, estimate_s=3.0)


def load():
    """The compiled join (numba's cache keeps it per machine)."""
    return ENTRY.load()


def join(sorted_keys, order, quads, fans, positions) -> tuple[np.ndarray, int]:
    """(triangles (T, 3) int64 by vertex number, how many faces were dropped for a missing vertex); keys
    are looked up in sorted_keys, whose vertex numbers are `order`."""
    faces = np.empty((2 * len(quads) + len(fans), 3), dtype=np.int64)
    found = np.empty(len(quads) + len(fans), dtype=np.uint8)
    top = int(sorted_keys[-1]) if sorted_keys.size else 0
    shift = 0
    while (top >> shift) > max(1, sorted_keys.size // BUCKET):  # about BUCKET keys a bucket
        shift += 1
    starts = np.searchsorted(sorted_keys, np.arange((top >> shift) + 2, dtype=np.int64) << shift).astype(np.int64)
    load()(sorted_keys, order, starts, shift, quads, fans, positions, faces, found)
    if found.all():
        return faces, 0
    keep = np.concatenate([np.repeat(found[: len(quads)], 2), found[len(quads) :]]).astype(bool)
    return faces[keep], int((found == 0).sum())
