"""rays + point and interval kernels → first hits by per-ray interval bisection: the old `certified` marcher.

The method `certified` was this until issue 16 (now fsurf.march.frustum:
interval work shared across rays, proofs steered by a candidate root); it is
kept as a baseline for bench.hard_scenes. Each ray's segment inside the box is split in two,
depth first and nearest half first. The interval kernel bounds F and ∇F over
the box that holds a segment:

- if F's bounds exclude 0, no surface is on the segment: it is skipped;
- if the bounds of ∇F·d exclude 0 and F's bounds are finite (no pole), F is
  monotone there: a sign change between its ends is exactly one root, refined
  by the point kernel (a certified hit), and no sign change means no root;
- otherwise the segment is split, until it is shorter than `tol`. Then a sign
  change between its ends or midpoint is a hit (unless refining it makes |F|
  grow: a pole), and no sign change with the midpoint at the bottom of a dip
  of |F| within `tol` of zero, as a double root leaves it, is a tangential
  touch or an even-multiplicity root: a hit too, but not a certified one.
  Anything else (a pole, the jump of atan2 across its branch cut) is no
  surface.

So a ray misses a surface only where interval bounds prove there is none;
thin shells, fine oscillations and tangential touches are all found, at the
cost of more evaluations than the robust marcher needs.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numba import njit, prange, types

from fsurf import jitcache
from fsurf.jitcache import Entry
from fsurf.kernels.inclusion import down, iadd, imul, up
from fsurf.kernels.signatures import interval_type, surface_type
from fsurf.march.rays import Hits, MarchSettings, RayBatch, at, box_array, clip, finite, refine
from fsurf.march.skip import tile_span

STACK = 128  # pending segments per ray: one per halving, far more than tol ever needs
TOUCH = 4.0  # a sample within TOUCH·tol·|∇F·d| of zero (along the ray) touches the surface ...
TOUCH_SCALE = 1e-6  # ... when its |F| is also this small beside |F| where the ray entered the box

_jit = functools.partial(njit, nogil=True, error_model="numpy")


@_jit
def _span(o, d, a, b):
    """Bounds of o + t d for t in [a, b], rounded outward."""
    u, v = o + a * d, o + b * d
    return down(min(u, v)), up(max(u, v))


@_jit
def _touches(f, slope, tol, scale):
    """|F| is zero to within tol along the ray (|F| ≤ TOUCH·tol·|∇F·d|) and tiny beside the
    ray's own |F| (a pole's |F| is huge, however close it is)."""
    return finite(f) and abs(f) <= TOUCH * tol * slope and abs(f) <= TOUCH_SCALE * scale


@_jit
def _small_segment(surface, ox, oy, oz, dx, dy, dz, p, a, b, tol, scale):
    """Decide a segment shorter than tol: (kind, t, gradient, evals); kind 0 none, 1 crossing, 2 touch."""
    fa, ax, ay, az, ga = at(surface, ox, oy, oz, dx, dy, dz, a, p)
    m = 0.5 * (a + b)
    fm, mx, my, mz, gm = at(surface, ox, oy, oz, dx, dy, dz, m, p)
    fb, bx, by, bz, gb = at(surface, ox, oy, oz, dx, dy, dz, b, p)
    evals = 3
    for lo, flo, glo, hi, fhi, ghi in ((a, fa, ga, m, fm, gm), (m, fm, gm, b, fb, gb)):
        if finite(flo) and finite(fhi) and (flo < 0.0) != (fhi < 0.0):
            r, fr, rx, ry, rz, e = refine(surface, ox, oy, oz, dx, dy, dz, p, lo, flo, glo, hi, fhi, ghi, tol)
            evals += e
            if abs(fr) <= 0.5 * min(abs(flo), abs(fhi)) or fr == 0.0:
                return 1, r, rx, ry, rz, evals
            return 0, math.inf, math.nan, math.nan, math.nan, evals  # a pole or a jump
    if fm == 0.0:
        return 1, m, mx, my, mz, evals
    slope = max(abs(ga), abs(gm), abs(gb))
    # the lowest of the three samples: ∇F vanishes at a double root, so take the normal beside it
    if _touches(fa, slope, tol, scale) and not abs(fm) < abs(fa):
        return 2, a, mx, my, mz, evals
    if _touches(fm, slope, tol, scale) and not abs(fb) < abs(fm):
        return 2, m, ax, ay, az, evals
    if _touches(fb, slope, tol, scale):
        return 2, b, mx, my, mz, evals
    return 0, math.inf, math.nan, math.nan, math.nan, evals


@_jit
def _certified_ray(surface, interval, ox, oy, oz, dx, dy, dz, p, t0, t1, tol, max_evals):
    """(t, ∇F, point evals, interval evals, certified) for one ray; t = inf for a proven miss."""
    seg_a = np.empty(STACK)
    seg_b = np.empty(STACK)
    seg_a[0], seg_b[0] = t0, t1
    n = 1
    f0 = at(surface, ox, oy, oz, dx, dy, dz, t0, p)[0]
    f1 = at(surface, ox, oy, oz, dx, dy, dz, t1, p)[0]
    scale = max(abs(f0) if finite(f0) else 0.0, abs(f1) if finite(f1) else 0.0)
    point_evals = 2
    interval_evals = 0
    while n > 0 and point_evals + interval_evals < max_evals:
        n -= 1
        a, b = seg_a[n], seg_b[n]
        xlo, xhi = _span(ox, dx, a, b)
        ylo, yhi = _span(oy, dy, a, b)
        zlo, zhi = _span(oz, dz, a, b)
        flo, fhi, gxlo, gxhi, gylo, gyhi, gzlo, gzhi = interval(xlo, xhi, ylo, yhi, zlo, zhi, p)
        interval_evals += 1
        if not (flo <= 0.0 <= fhi):
            continue  # proven: no surface here (or F is undefined on all of it)
        slope = iadd(iadd(imul((dx, dx), (gxlo, gxhi)), imul((dy, dy), (gylo, gyhi))), imul((dz, dz), (gzlo, gzhi)))
        if (slope[0] > 0.0 or slope[1] < 0.0) and -math.inf < flo and fhi < math.inf:
            # F is monotone along the segment, and bounded, so it has no pole there (tan(x)
            # has sec² ≥ 1 everywhere yet jumps at each pole): a root exactly when its ends
            # differ in sign
            fa, ax, ay, az, ga = at(surface, ox, oy, oz, dx, dy, dz, a, p)
            fb, bx, by, bz, gb = at(surface, ox, oy, oz, dx, dy, dz, b, p)
            point_evals += 2
            if finite(fa) and finite(fb):
                if fa == 0.0:
                    return a, ax, ay, az, point_evals, interval_evals, True
                if (fa < 0.0) != (fb < 0.0):
                    r, fr, rx, ry, rz, e = refine(surface, ox, oy, oz, dx, dy, dz, p, a, fa, ga, b, fb, gb, tol)
                    point_evals += e
                    if abs(fr) <= 0.5 * min(abs(fa), abs(fb)) or fr == 0.0:
                        return r, rx, ry, rz, point_evals, interval_evals, True
                    # |F| did not shrink: a jump the interval kernel did not flag. Split on;
                    # the pieces beside it are examined apart.
                else:
                    # no sign change; but a double root may sit right at an end, between two monotone pieces
                    if _touches(fa, abs(ga), tol, scale):
                        return a, ax, ay, az, point_evals, interval_evals, False
                    if _touches(fb, abs(gb), tol, scale):
                        return b, bx, by, bz, point_evals, interval_evals, False
                    continue
        if b - a <= tol:
            kind, t, gx, gy, gz, e = _small_segment(surface, ox, oy, oz, dx, dy, dz, p, a, b, tol, scale)
            point_evals += e
            if kind != 0:
                return t, gx, gy, gz, point_evals, interval_evals, kind == 1
            continue
        if n + 2 > STACK:
            continue  # cannot happen for tol > 2^-100 of the segment; never overflow
        m = 0.5 * (a + b)
        seg_a[n], seg_b[n] = m, b  # the far half waits
        seg_a[n + 1], seg_b[n + 1] = a, m  # the near half goes first
        n += 2
    return math.inf, math.nan, math.nan, math.nan, point_evals, interval_evals, False


def _march_certified(
    surface, interval, origins, directions, starts, box, params, settings, t_out, grad_out, evals_out, flags
):
    tol, max_steps, max_distance = settings[2], int(settings[3]), settings[4]
    for i in prange(origins.shape[0]):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        t0, t1 = clip(ox, oy, oz, dx, dy, dz, box, max_distance)
        t0 = max(t0, starts[i])  # the tile pre-pass proved there is no surface before it
        t, gx, gy, gz, pe, ie, certified = math.inf, math.nan, math.nan, math.nan, 0, 0, False
        if t0 <= t1:
            t, gx, gy, gz, pe, ie, certified = _certified_ray(
                surface, interval, ox, oy, oz, dx, dy, dz, params, t0, t1, tol, max_steps
            )
        t_out[i] = t
        grad_out[i, 0], grad_out[i, 1], grad_out[i, 2] = gx, gy, gz
        evals_out[i, 0], evals_out[i, 1] = pe, ie
        flags[i] = certified


def _signature():
    f8_2d, f8_1d = types.float64[:, ::1], types.float64[::1]
    return types.void(
        surface_type,
        interval_type,
        f8_2d,
        f8_2d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_2d,
        types.int64[:, ::1],
        types.boolean[::1],
    )


def cache_folder(source: bytes | None = None) -> Path:
    """Where numba caches this marcher: a folder of fsurf's cache named by this file's source and fsurf's
    compiled modules' digest, so a change to either (this file is not among fsurf.jitcache's
    COMPILED_MODULES) compiles it afresh rather than loading stale machine code."""
    source = Path(__file__).read_bytes() if source is None else source
    digest = hashlib.sha256(source + jitcache.sources_digest().encode()).hexdigest()[:16]
    base = os.environ.get("NUMBA_CACHE_DIR")  # where fsurf's own compiled modules go too, when the user set it
    return (Path(base) if base else jitcache.cache_dir() / "numba") / f"bench-bisection-{digest}"


class _OwnCacheEntry(Entry):
    """An Entry whose dispatcher caches in `cache_folder()` (numba fixes the folder when it decorates)."""

    @functools.cached_property
    def dispatcher(self):
        import numba

        previous = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = str(cache_folder())
        try:
            return njit(parallel=True, cache=True, nogil=True, error_model="numpy")(self.function)
        finally:
            numba.config.CACHE_DIR = previous


ENTRY = _OwnCacheEntry("bisection baseline marcher", _march_certified, _signature, estimate_s=8.0)


def load() -> Callable:
    """The parallel bisection marcher, compiled (or loaded from numba's cache) on first use."""
    return ENTRY.load()


def march(
    surface, interval, params, origins, directions, bounds, settings: MarchSettings, progress=None, span=None
) -> Hits:
    """March every ray with the certified method; `certified` marks hits whose root is proven the first.

    `origins` and `directions` are (H, W, 3); the tile pre-pass
    (fsurf.march.skip) first moves each ray's start past the space its 8×8
    block provably does not touch. `span` (start, end, interval evals), shaped
    like the rays, is that pre-pass's answer when the caller has it (for a
    window, from the whole image's blocks: fsurf.march.skip.grid_span), else
    the rays are blocked as they come. `interval_evals` counts the pre-pass's
    share of its block's work too.
    """
    entry = load()
    box, p, s = box_array(bounds), np.ascontiguousarray(params, dtype=np.float64), settings.array()
    if span is None:
        span = tile_span(interval, p, origins, directions, bounds, settings)
    starts, _, prepass_evals = span
    rays = RayBatch(origins, directions)
    starts = starts.reshape(-1)
    t, grad = rays.empty(), rays.empty(3)
    evals, flags = rays.empty(2, dtype=np.int64), rays.empty(dtype=np.bool_)
    o, d = rays.origins, rays.directions
    for c in rays.chunks(progress):
        entry(surface, interval, o[c], d[c], starts[c], box, p, s, t[c], grad[c], evals[c], flags[c])
    evals[:, 1] += np.ceil(prepass_evals.reshape(-1)).astype(np.int64)  # the pre-pass's share
    shaped = rays.shaped
    return Hits(
        shaped(t), shaped(grad), shaped(evals[:, 0]), interval_evals=shaped(evals[:, 1]), certified=shaped(flags)
    )
