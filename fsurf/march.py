"""rays + surface kernel → first-hit distance, gradient and evaluation count per ray.

Three marchers, numba-parallel over rays, each ray's loop in compiled code:

- `robust` (the default): forward Newton steps |F / (∇F·d)|, stretched a little
  and clamped to [min_step, max_step]; it stops at the first sign change
  between consecutive samples and refines that bracket with safeguarded
  Newton/bisection to `tol`. Between samples it also watches for a local
  minimum of |F| (the directional derivative turns round without F changing
  sign) and looks inside it, so a step that jumped over a thin piece of
  surface goes back for it. NaN/inf samples (sqrt of a negative, log 0) never
  end a ray: it passes through them and finds the edges of the defined region
  by bisection. A sign change whose refined |F| grew instead of shrinking is a
  pole (1/x), not a root, and is passed over.
- `monotone`: the paper's §3, faithful: the same forward steps, a hit wherever
  the sign differs from the sign where the march began, no refinement. Its
  artefacts (Fig. 2) are the point of keeping it.
- `newton`: the paper's §2, faithful: classic Newton along the ray with the
  step clamped by f·sign(f')/e^|f'| when it exceeds 1; it may converge to any
  root on the line, which is what Fig. 1 shows. Roots outside the clipped
  segment [t0, t1] are discarded.

Every ray is first clipped to the bounds box (slab test); a ray that misses it
costs no evaluation, and an eye inside the box starts at 0. Unbounded scenes
march from 0 to `max_distance`. A per-ray [start, end] from the empty-space
pre-pass (fsurf.skip) narrows the segment further. The kernel is passed as a first-class numba
function with one fixed signature, so this module is compiled once per
machine (numba's on-disk cache) and never again for a new equation.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit, prange, types

from fsurf.jitcache import compile_parallel
from fsurf.kernel import SURFACE_SIGNATURE

METHODS = ("robust", "newton", "monotone", "certified")  # certified: fsurf.certified

OVERSHOOT = 1.05  # Newton steps go 5% past the predicted root, so they cross it rather than creep up
REFINE_ITERS = 100  # safeguarded Newton/bisection iterations on a bracket
EDGE_ITERS = 64  # bisection iterations to find where F stops being defined
DIP_ITERS = 40  # bisection iterations to find a local minimum of |F| between samples
TOUCH = 4.0  # a dip bottom within 4× what a double root leaves at the bracket's width touches
CHUNK_RAYS = 16384  # rays per compiled call: Ctrl-C and progress are checked between calls

_surface_type = types.FunctionType(
    types.UniTuple(types.float64, 4)(types.float64, types.float64, types.float64, types.float64[::1])
)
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


# --- helpers, one ray at a time -----------------------------------------------------


@_jit(inline="always")
def _finite(v):
    return v - v == 0.0


@_jit(inline="always")
def _at(surface, ox, oy, oz, dx, dy, dz, t, p):
    """F, ∇F and the directional derivative ∇F·d at o + t d."""
    f, gx, gy, gz = surface(ox + t * dx, oy + t * dy, oz + t * dz, p)
    return f, gx, gy, gz, gx * dx + gy * dy + gz * dz


@_jit
def _clip(ox, oy, oz, dx, dy, dz, box, max_distance):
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


@_jit
def _refine(surface, ox, oy, oz, dx, dy, dz, p, a, fa, ga, b, fb, gb, tol):
    """Root in a sign-change bracket [a, b] by Newton, falling back to bisection."""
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
        fn, nx, ny, nz, gn = _at(surface, ox, oy, oz, dx, dy, dz, n, p)
        evals += 1
        if not _finite(fn):
            # undefined inside the bracket: keep the half nearer the start of the ray
            b = n
            continue
        moved = abs(n - c)
        c, fc, gc, cx, cy, cz = n, fn, gn, nx, ny, nz
        if fn == 0.0:
            break
        if (fn < 0.0) == (fa < 0.0):
            a, fa = n, fn
        else:
            b, fb = n, fn
        if moved < tol or b - a < tol:
            break
    if evals == 0 or not _finite(fc):
        c, fc = a, fa
        _, cx, cy, cz, _ = _at(surface, ox, oy, oz, dx, dy, dz, c, p)
        evals += 1
    return c, fc, cx, cy, cz, evals


@_jit
def _edge(surface, ox, oy, oz, dx, dy, dz, p, good, bad, tol):
    """The point nearest `bad` (F undefined) on the `good` (F defined) side of a domain edge."""
    evals = 0
    for _ in range(EDGE_ITERS):
        if abs(bad - good) < tol:
            break
        m = 0.5 * (good + bad)
        fm = _at(surface, ox, oy, oz, dx, dy, dz, m, p)[0]
        evals += 1
        if _finite(fm):
            good = m
        else:
            bad = m
    return good, evals


_DIP_NOTHING, _DIP_CROSSES, _DIP_TOUCHES = 0, 1, 2


@_jit
def _dip(surface, ox, oy, oz, dx, dy, dz, p, ta, fa, tb, fb, tol):
    """Look inside a dip of |F| between two samples of the same sign.

    Bisection on the directional derivative walks down to the bottom of the
    dip. If F changes sign on the way, that is a crossing (the sample where it
    did is returned). If the bottom is as close to zero as a double root
    f ≈ A (t − r)² would be at the bracket's resolution, it is pinned down to
    `tol` and checked again: a tangential touch or an even-multiplicity root.
    """
    a, b = ta, tb
    coarse = max(tol, 1e-4 * (tb - ta))
    fm, mx, my, mz, gm = math.nan, math.nan, math.nan, math.nan, math.nan
    m = 0.5 * (a + b)
    evals = 0
    for stage in range(2):
        for _ in range(DIP_ITERS * (stage + 1)):
            m = 0.5 * (a + b)
            fm, mx, my, mz, gm = _at(surface, ox, oy, oz, dx, dy, dz, m, p)
            evals += 1
            if not _finite(fm):
                return _DIP_NOTHING, m, fm, mx, my, mz, gm, evals
            if (fm < 0.0) != (fa < 0.0):
                return _DIP_CROSSES, m, fm, mx, my, mz, gm, evals
            if (gm < 0.0) == (fa < 0.0):
                b = m  # |F| already rising at m: the bottom is before it
            else:
                a = m
            if b - a < (coarse if stage == 0 else tol):
                break
        # the curvature of |F| from the far end, and what a double root would leave at this width
        far = max(m - ta, tb - m)
        curvature = (max(abs(fa), abs(fb)) - abs(fm)) / (far * far)
        if not abs(fm) <= TOUCH * curvature * (b - a) ** 2:
            return _DIP_NOTHING, m, fm, mx, my, mz, gm, evals
    # ∇F vanishes at a double root itself; its direction next to it is the normal
    _, mx, my, mz, _ = _at(surface, ox, oy, oz, dx, dy, dz, a, p)
    return _DIP_TOUCHES, m, fm, mx, my, mz, gm, evals + 1


@_jit
def _robust(surface, ox, oy, oz, dx, dy, dz, p, t0, t1, min_step, max_step, tol, max_steps):
    t = t0
    f, gx, gy, gz, g = _at(surface, ox, oy, oz, dx, dy, dz, t, p)
    evals = 1
    ok = _finite(f)
    if ok and f == 0.0:
        return t, gx, gy, gz, evals
    pole, creep = -math.inf, max_step  # steps stay below `creep` while short of a known pole
    fp, gp = math.nan, math.nan  # the previous sample's F and ∇F·d
    while evals < max_steps and t < t1:
        # -- step: Newton's distance to the root when heading towards one, else the largest
        # step; but when |F| grows ever faster (|∇F·d / F| rising, as towards a pole of 1/x)
        # no further than |F / ∇F·d|, the distance to the blow-up, so a root just past it
        # is not stepped over together with the pole
        largest = creep if t < pole else max_step
        step = largest
        if ok and f * g < 0.0:
            step = min(largest, max(min_step, -f / g * OVERSHOOT))
        elif ok and f * g > 0.0 and abs(g * fp) > abs(gp * f):
            step = min(largest, max(min_step, f / g))
        tn = min(t + step, t1)
        fn, nx, ny, nz, gn = _at(surface, ox, oy, oz, dx, dy, dz, tn, p)
        evals += 1
        okn = _finite(fn)

        # -- the pair of samples to examine: (t, tb); tb is tn unless F stops being defined before it
        tb, fb, bx, by, bz, gb = tn, fn, nx, ny, nz, gn
        if ok != okn:
            te, e = _edge(surface, ox, oy, oz, dx, dy, dz, p, tn if okn else t, t if okn else tn, tol)
            fe, ex, ey, ez, ge = _at(surface, ox, oy, oz, dx, dy, dz, te, p)
            evals += e + 1
            if okn:  # entering the defined region: carry on from its edge
                t, f, gx, gy, gz, g, ok = te, fe, ex, ey, ez, ge, True
                if f == 0.0:
                    return t, gx, gy, gz, evals
                continue
            # leaving it: examine the stretch up to the edge, then carry on from tn in the gap
            tb, fb, bx, by, bz, gb = te, fe, ex, ey, ez, ge

        if ok:
            if fb == 0.0:
                return tb, bx, by, bz, evals
            hi, fhi, ghi = tb, fb, gb
            crossed = (f < 0.0) != (fb < 0.0)
            # -- |F| dipped towards zero and turned back: look inside the dip
            if not crossed and (f < 0.0) == (g > 0.0) and (fb < 0.0) == (gb < 0.0):
                kind, tm, fm, mx, my, mz, gm, e = _dip(surface, ox, oy, oz, dx, dy, dz, p, t, f, tb, fb, tol)
                evals += e
                if kind == _DIP_CROSSES:
                    hi, fhi, ghi = tm, fm, gm
                    crossed = True
                elif kind == _DIP_TOUCHES:
                    return tm, mx, my, mz, evals
            if crossed:
                r, fr, rx, ry, rz, e = _refine(surface, ox, oy, oz, dx, dy, dz, p, t, f, g, hi, fhi, ghi, tol)
                evals += e
                if abs(fr) <= min(abs(f), abs(fhi)):
                    return r, rx, ry, rz, evals
                # |F| grew on the way in: a pole such as 1/x, not a surface. Roots may hide
                # on either side of it within this step: march up to it again in small
                # steps, and once it is met again, step just past it.
                if not (t < pole and abs(r - pole) < creep) and r - t > 8.0 * tol:
                    pole, creep = r, max(min_step, (r - t) / 8.0)
                    continue
                pole = -math.inf
                tp = r + max(tol, 1e-6 * (hi - t))
                if tp < tn:
                    f, gx, gy, gz, g = _at(surface, ox, oy, oz, dx, dy, dz, tp, p)
                    t, ok = tp, _finite(f)
                    evals += 1
                    continue
        fp, gp = f, g
        t, f, gx, gy, gz, g, ok = tn, fn, nx, ny, nz, gn, okn
    return math.inf, math.nan, math.nan, math.nan, evals


@_jit
def _monotone(surface, ox, oy, oz, dx, dy, dz, p, t0, t1, min_step, max_step, max_steps):
    t = t0
    f, gx, gy, gz, g = _at(surface, ox, oy, oz, dx, dy, dz, t, p)
    evals = 1
    positive = f > 0.0  # the sign where the march began
    while evals < max_steps:
        step = abs(f / g) if g != 0.0 else max_step
        if not _finite(step):
            step = max_step
        t += min(max_step, max(min_step, step))
        if t > t1:
            break
        f, gx, gy, gz, g = _at(surface, ox, oy, oz, dx, dy, dz, t, p)
        evals += 1
        if _finite(f) and (f > 0.0) != positive:
            return t, gx, gy, gz, evals
    return math.inf, math.nan, math.nan, math.nan, evals


@_jit
def _newton(surface, ox, oy, oz, dx, dy, dz, p, t0, t1, tol, max_steps):
    t = t0
    evals = 0
    while evals < max_steps:
        f, gx, gy, gz, g = _at(surface, ox, oy, oz, dx, dy, dz, t, p)
        evals += 1
        if not _finite(f):
            break
        step = f / g if g != 0.0 else math.inf
        if abs(step) < tol:
            t -= step
            if t0 <= t <= t1:
                return t, gx, gy, gz, evals
            break
        if abs(step) > 1.0:  # the paper's clamp: f * sign(f') / e^|f'|
            step = f * (1.0 if g > 0.0 else (-1.0 if g < 0.0 else 0.0)) / math.exp(abs(g))
        t -= step
    return math.inf, math.nan, math.nan, math.nan, evals


def _march_rays(surface, method, origins, directions, starts, ends, box, params, settings, t_out, grad_out, evals_out):
    min_step, max_step, tol = settings[0], settings[1], settings[2]
    max_steps, max_distance = int(settings[3]), settings[4]
    for i in prange(origins.shape[0]):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        t0, t1 = _clip(ox, oy, oz, dx, dy, dz, box, max_distance)
        t0, t1 = max(t0, starts[i]), min(t1, ends[i])  # no surface outside [start, end] (fsurf.skip)
        if not t0 <= t1:
            t, gx, gy, gz, evals = math.inf, math.nan, math.nan, math.nan, 0
        elif method == 0:
            t, gx, gy, gz, evals = _robust(
                surface, ox, oy, oz, dx, dy, dz, params, t0, t1, min_step, max_step, tol, max_steps
            )
        elif method == 1:
            t, gx, gy, gz, evals = _newton(surface, ox, oy, oz, dx, dy, dz, params, t0, t1, tol, max_steps)
        else:
            t, gx, gy, gz, evals = _monotone(
                surface, ox, oy, oz, dx, dy, dz, params, t0, t1, min_step, max_step, max_steps
            )
        t_out[i] = t
        grad_out[i, 0] = gx
        grad_out[i, 1] = gy
        grad_out[i, 2] = gz
        evals_out[i] = evals


@functools.cache
def load() -> Callable:
    """The parallel entry point, compiled (or loaded from numba's cache) on first use."""
    f8_2d, f8_1d = types.float64[:, ::1], types.float64[::1]
    signature = types.void(
        _surface_type, types.int64, f8_2d, f8_2d, f8_1d, f8_1d, f8_1d, f8_1d, f8_1d, f8_1d, f8_2d, types.int64[::1]
    )
    return compile_parallel(signature, _march_rays)


assert SURFACE_SIGNATURE.startswith("UniTuple(float64, 4)")  # _surface_type mirrors it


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


def march(
    surface,
    params: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    bounds,
    settings: MarchSettings,
    method: str = "robust",
    progress: Callable[[float], None] | None = None,
    span: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """March every ray: (t, ∇F at the hit, evaluations), t = inf where nothing was hit.

    Rays go to the compiled marcher in chunks, so Ctrl-C (KeyboardInterrupt)
    stops a render between chunks and `progress` hears the fraction done.
    `span` (start, end), shaped like the rays, limits each ray to the part of
    its segment that may hold a surface (fsurf.skip proves the rest empty).
    """
    entry = load()
    shape = origins.shape[:-1]
    o = np.ascontiguousarray(origins.reshape(-1, 3), dtype=np.float64)
    d = np.ascontiguousarray(directions.reshape(-1, 3), dtype=np.float64)
    n = o.shape[0]
    t = np.empty(n)
    grad = np.empty((n, 3))
    evals = np.empty(n, dtype=np.int64)
    box = box_array(bounds)
    p = np.ascontiguousarray(params, dtype=np.float64)
    s = settings.array()
    mid = METHODS.index(method)
    if span is None:
        starts, ends = np.full(n, -math.inf), np.full(n, math.inf)
    else:
        starts, ends = (np.ascontiguousarray(a, dtype=np.float64).reshape(n) for a in span)
    for c in ray_chunks(n, progress):
        entry(surface, mid, o[c], d[c], starts[c], ends[c], box, p, s, t[c], grad[c], evals[c])
    return t.reshape(shape), grad.reshape(*shape, 3), evals.reshape(shape)
