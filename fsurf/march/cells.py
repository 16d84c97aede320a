"""interval kernel + box → the small cells of the box that may hold the surface: where `view fit` looks.

The box is cut into a coarse grid of cells; the interval kernel bounds F over
each, and a cell whose bounds exclude 0 provably holds no surface (or F is
undefined on all of it) and is dropped. The others are halved along every
axis and tested again, level by level, until the cells are small beside
the extent of what is left, or there are too many of them to be worth
refining. What remains covers every point of the surface inside the box
(the bounds are rounded outward), so a camera that frames it frames the
surface. Where the bounds are loose (F varying fast), little is dropped and
the cells cover the whole box: a fit then frames the box.
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit, prange, types

from fsurf.jitcache import Entry
from fsurf.kernels.signatures import interval_type

START = 8  # cells per axis of the first grid
FINE = 48  # refine until a cell is at most 1/FINE of the remaining cells' extent ...
MAX_CELLS = 1 << 17  # ... or until a level would test more cells than this
MAX_LEVELS = 12

_jit = functools.partial(njit, nogil=True, error_model="numpy")


def _test_cells(interval, params, lo, hi, keep):
    """keep[i]: whether the interval kernel allows F = 0 in the box lo[i] … hi[i]."""
    for i in prange(lo.shape[0]):
        r = interval(lo[i, 0], hi[i, 0], lo[i, 1], hi[i, 1], lo[i, 2], hi[i, 2], params)
        keep[i] = r[0] <= 0.0 <= r[1]


def _signature():
    f8_2d = types.float64[:, ::1]
    return types.void(interval_type, types.float64[::1], f8_2d, f8_2d, types.boolean[::1])


ENTRY = Entry("cell tester", _test_cells, _signature, estimate_s=2.0)


def surface_cells(interval, params: np.ndarray, bounds) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), (N, 3) each: cells covering every point of the surface inside `bounds`; N = 0 when none can hold it."""
    test = ENTRY.load()
    p = np.ascontiguousarray(params, dtype=np.float64)
    box_lo = np.array([b[0] for b in bounds], dtype=np.float64)
    box_hi = np.array([b[1] for b in bounds], dtype=np.float64)
    size = (box_hi - box_lo) / START
    index = np.stack(np.meshgrid(*(np.arange(START),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    lo = box_lo + index * size
    hi = np.minimum(lo + size, box_hi)
    halves = np.stack(np.meshgrid(*([0, 1],) * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    for level in range(MAX_LEVELS):
        keep = np.empty(len(lo), dtype=bool)
        test(interval, p, np.ascontiguousarray(lo), np.ascontiguousarray(hi), keep)
        lo, hi = lo[keep], hi[keep]
        if not len(lo):
            break
        extent = float((hi.max(axis=0) - lo.min(axis=0)).max())
        cell = float((hi - lo).max())
        if cell <= extent / FINE or 8 * len(lo) > MAX_CELLS or level == MAX_LEVELS - 1:
            break
        half = 0.5 * (hi - lo)
        lo = (lo[:, None, :] + halves[None] * half[:, None, :]).reshape(-1, 3)
        hi = lo + np.repeat(half, 8, axis=0)
    return lo, hi


def corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8N, 3): every corner of every cell."""
    pick = np.stack(np.meshgrid(*([0, 1],) * 3, indexing="ij"), axis=-1).reshape(-1, 3).astype(bool)
    return np.where(pick[None], hi[:, None, :], lo[:, None, :]).reshape(-1, 3)
