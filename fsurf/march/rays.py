"""Rays, one at a time, in compiled code: clipping to the box, F along a ray, bracket refinement, batching.

What every marcher shares: `clip` (the slab test: the segment of a ray
inside the bounds box, [0, max_distance] when unbounded), `at` (F, ∇F and
the directional derivative ∇F·d at o + t d), `refine` (a sign-change bracket
to `tol` by safeguarded Newton, falling back to bisection) and `finite`.
On the Python side, `RayBatch` flattens rays of any shape for a compiled
marcher and cuts them into chunks (Ctrl-C and progress are checked between
chunks); `Hits` is what every marcher returns.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from fsurf.jitcache import borrowing

REFINE_ITERS = 100  # safeguarded Newton/bisection iterations on a bracket
CHUNK_RAYS = 16384  # rays per compiled call: Ctrl-C and progress are checked between calls

_jit = functools.partial(njit, nogil=True, error_model="numpy")


@dataclass(frozen=True)
class MarchSettings:
    """Absolute step limits and tolerances (the scene turns its relative defaults into these)."""

    min_step: float
    max_step: float
    tol: float
    max_steps: int
    max_distance: float  # the march's reach when the scene has no bounds

    def array(self) -> np.ndarray:
        return np.array(
            [self.min_step, self.max_step, self.tol, float(self.max_steps), self.max_distance], dtype=np.float64
        )


@dataclass
class Hits:
    """What a marcher found, per ray (arrays shaped like the rays, less their last axis).

    `t`: distance along the unit ray to the first hit, inf for none; `grad`:
    ∇F there (…, 3), NaN for none; `evals`: point evaluations. The certified
    marcher (fsurf.march.frustum) adds `interval_evals` (its own and its shares
    of the cells it shared with other rays), `certified` (hits proven first),
    `proof` (uint8: 0 proven, 1 decided at tol, 2 unproven: a proof ran out of
    budget and dense stepping answered), `shared_evals` (the shares alone),
    `culled` (the share of the searched length that shared cells proved
    empty) and `cells` (what became of the shared cells, per level); the
    polynomial solver adds `fell_back` (rays it left to the marcher); the
    robust, monotone and newton marchers add `exhausted` (misses whose
    max_steps ran out first: not proven).
    """

    t: np.ndarray
    grad: np.ndarray
    evals: np.ndarray
    interval_evals: np.ndarray | None = None
    certified: np.ndarray | None = None
    fell_back: np.ndarray | None = None
    exhausted: np.ndarray | None = None
    proof: np.ndarray | None = None
    shared_evals: np.ndarray | None = None
    culled: np.ndarray | None = None
    cells: np.ndarray | None = None


class RayBatch:
    """Rays (…, 3) flattened for a compiled marcher: contiguous, writable (n, 3) float64 origins and directions."""

    def __init__(self, origins: np.ndarray, directions: np.ndarray):
        self.shape = origins.shape[:-1]
        self.origins = np.require(origins.reshape(-1, 3), np.float64, ["C", "W"])  # numba's signatures want both
        self.directions = np.require(directions.reshape(-1, 3), np.float64, ["C", "W"])
        self.n = self.origins.shape[0]

    def empty(self, *trailing: int, dtype=np.float64) -> np.ndarray:
        """An output array: one row per ray."""
        return np.empty((self.n, *trailing), dtype=dtype)

    def chunks(self, progress: Callable[[float], None] | None = None, share: float = 1.0):
        return ray_chunks(self.n, progress, share)

    def shaped(self, a: np.ndarray) -> np.ndarray:
        """An output array in the rays' own shape."""
        return a.reshape(*self.shape, *a.shape[1:])

    def outputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What a per-ray marcher writes, one row per ray: t, ∇F, point evaluations, `exhausted` flags."""
        return self.empty(), self.empty(3), self.empty(dtype=np.int64), self.empty(dtype=np.bool_)

    def spans(self, span: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
        """(starts, ends), one per ray: the part of each segment that may hold a surface (all of it for None)."""
        if span is None:
            return np.full(self.n, -math.inf), np.full(self.n, math.inf)
        starts, ends = span[0], span[1]
        return tuple(np.ascontiguousarray(a, dtype=np.float64).reshape(self.n) for a in (starts, ends))

    def hits(self, t, grad, evals, exhausted) -> Hits:
        """A per-ray marcher's outputs as Hits in the rays' own shape."""
        return Hits(self.shaped(t), self.shaped(grad), self.shaped(evals), exhausted=self.shaped(exhausted))


def fixed_arguments(bounds, params: np.ndarray, settings: MarchSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(box, params, settings) as every compiled marcher takes them: the same for all of a march's chunks."""
    return box_array(bounds), np.ascontiguousarray(params, dtype=np.float64), settings.array()


# --- one ray at a time ---------------------------------------------------------------


@_jit(inline="always")
def copy_row(rows, i, row):
    """rows[i, :] = row, written out: numba's slice assignment compiles a shape check with its message (seconds)."""
    for c in range(row.shape[0]):
        rows[i, c] = row[c]


@_jit(inline="always")
def finite(v):
    return v - v == 0.0


@_jit(inline="always")
def at(surface, ox, oy, oz, dx, dy, dz, t, p):
    """F, ∇F and the directional derivative ∇F·d at o + t d."""
    f, gx, gy, gz = surface(ox + t * dx, oy + t * dy, oz + t * dz, p)
    return f, gx, gy, gz, gx * dx + gy * dy + gz * dz


@borrowing
def clip(ox, oy, oz, dx, dy, dz, box, max_distance):
    """The segment [t0, t1] of the ray inside the box; t0 > t1 when it misses."""
    t0 = 0.0
    if box[6] == 0.0:
        return t0, max_distance
    t1 = math.inf
    o = (ox, oy, oz)
    d = (dx, dy, dz)
    for axis in range(3):
        lo = box[axis]
        hi = box[axis + 3]
        if d[axis] == 0.0:
            if o[axis] < lo or o[axis] > hi:
                return 1.0, 0.0
        else:
            ta = (lo - o[axis]) / d[axis]
            tb = (hi - o[axis]) / d[axis]
            t0 = max(t0, min(ta, tb))
            t1 = min(t1, max(ta, tb))
    return t0, t1


@_jit(inline="always")
def refine_step(a, fa, b, fb, c, fc, n, fn, tol):
    """`refine`'s bracket after F was sampled at its iterate n: (a, fa, b, fb, shrank, stop).

    Where fn is finite, n becomes the best point c, and its F·d counts only
    where the step halved |F| (`shrank`; else the next iterate bisects). The
    marchers that sample in packets (fsurf.march.packets, the certified
    marcher's packet queue) take each iterate through this too, so their
    rule is refine's.
    """
    if not finite(fn):
        return a, fa, n, fb, False, False  # undefined inside the bracket: keep the half nearer the start of the ray
    moved = abs(n - c)
    # a step that did not halve |F| says nothing of convergence (beside a domain edge, as of y^(1/3) at 0,
    # F's slope can be huge and Newton's step tiny far from the root): it ends nothing, the next one bisects
    shrank = abs(fn) <= 0.5 * abs(fc)
    if fn == 0.0:
        return a, fa, b, fb, shrank, True
    if (fn < 0.0) == (fa < 0.0):
        a, fa = n, fn
    else:
        b, fb = n, fn
    return a, fa, b, fb, shrank, (moved < tol and shrank) or b - a < tol


@borrowing
def refine(surface, ox, oy, oz, dx, dy, dz, p, a, fa, ga, b, fb, gb, tol):
    """Root in a sign-change bracket [a, b] by Newton, falling back to bisection (outside the bracket, or after a
    step that did not halve |F|); it ends when the bracket is narrower than tol, or a step that halved |F| moved
    less than tol."""
    if abs(fa) < abs(fb):
        c, fc, gc = a, fa, ga
    else:
        c, fc, gc = b, fb, gb
    cx, cy, cz = 0.0, 0.0, 0.0
    evals = 0
    for _ in range(REFINE_ITERS):
        n = c - fc / gc if gc != 0.0 else math.nan
        if not (a < n < b):
            n = 0.5 * (a + b)
        fn, nx, ny, nz, gn = at(surface, ox, oy, oz, dx, dy, dz, n, p)
        evals += 1
        a, fa, b, fb, shrank, stop = refine_step(a, fa, b, fb, c, fc, n, fn, tol)
        if finite(fn):
            c, fc, gc, cx, cy, cz = n, fn, gn if shrank else 0.0, nx, ny, nz
        if stop:
            break
    if evals == 0 or not finite(fc):
        c, fc = a, fa
        _, cx, cy, cz, _ = at(surface, ox, oy, oz, dx, dy, dz, c, p)
        evals += 1
    return c, fc, cx, cy, cz, evals


# --- the Python side ------------------------------------------------------------------


def box_array(bounds) -> np.ndarray:
    """[lo x y z, hi x y z, bounded] for the compiled clip; bounds None means unbounded."""
    if bounds is None:
        return np.zeros(7)
    lo = [b[0] for b in bounds]
    hi = [b[1] for b in bounds]
    return np.array([*lo, *hi, 1.0], dtype=np.float64)


def ray_chunks(n: int, progress: Callable[[float], None] | None = None, share: float = 1.0):
    """Slices of CHUNK_RAYS rays out of n, one compiled call each; `progress` hears share × the fraction done.

    Between calls Python runs, so Ctrl-C (KeyboardInterrupt) stops a render there.
    """
    for start in range(0, n, CHUNK_RAYS):
        end = min(n, start + CHUNK_RAYS)
        yield slice(start, end)
        if progress is not None:
            progress(share * end / n)
