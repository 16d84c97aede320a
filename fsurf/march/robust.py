"""rays + surface kernel → first hits by marching: the robust, monotone and newton methods.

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
  pole (1/x), not a root, and is passed over. Two samples that both head
  towards zero, the second further from it, have a bump or a pole between
  them (a root may hide beside either): that stretch is marched again in
  steps an eighth as long; so is a stretch where F heads away from zero at both
  samples yet ends nearer to it (a dip between them that may cross zero).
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
pre-pass (fsurf.march.skip) narrows the segment further. The kernel is passed as a first-class numba
function with one fixed signature, so this module is compiled once per
machine (numba's on-disk cache) and never again for a new equation.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from numba import njit, prange, types

from fsurf.jitcache import Entry, borrowing
from fsurf.kernels.signatures import pointer, surface_type
from fsurf.march.rays import Hits, MarchSettings, RayBatch, at, clip, finite, fixed_arguments, refine

OVERSHOOT = 1.05  # Newton steps go 5% past the predicted root, so they cross it rather than creep up
EDGE_ITERS = 64  # bisection iterations to find where F stops being defined
DIP_ITERS = 40  # bisection iterations to find a local minimum of |F| between samples
TOUCH = 4.0  # a dip bottom within 4× what a double root leaves at the bracket's width touches
RAN_OUT = math.nan  # a ray's t when max_steps ran out before its segment's end: a miss, flagged `exhausted`

_jit = functools.partial(njit, nogil=True, error_model="numpy")


@borrowing
def _edge(surface, ox, oy, oz, dx, dy, dz, p, good, bad, tol):
    """The point nearest `bad` (F undefined) on the `good` (F defined) side of a domain edge."""
    evals = 0
    for _ in range(EDGE_ITERS):
        if abs(bad - good) < tol:
            break
        m = 0.5 * (good + bad)
        fm = at(surface, ox, oy, oz, dx, dy, dz, m, p)[0]
        evals += 1
        if finite(fm):
            good = m
        else:
            bad = m
    return good, evals


_DIP_NOTHING, _DIP_CROSSES, _DIP_TOUCHES = 0, 1, 2


@borrowing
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
            fm, mx, my, mz, gm = at(surface, ox, oy, oz, dx, dy, dz, m, p)
            evals += 1
            if not finite(fm):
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
    _, mx, my, mz, _ = at(surface, ox, oy, oz, dx, dy, dz, a, p)
    return _DIP_TOUCHES, m, fm, mx, my, mz, gm, evals + 1


@_jit(inline="always")
def turned_twice(f, g, fb, gb):
    """Whether two samples of one sign (F and ∇F·d at each) say F turned at least twice between them:
    heading towards zero at both yet further from it at the second (a bump, or a pole), or heading
    away from zero at both yet nearer to it at the second (a dip, whose bottom may cross zero: the
    64³ Fourier octahedron's ripples, bench/SKIPPING.md). A dip seen heading in and out is `_dip`'s."""
    if f * g < 0.0 and fb * gb < 0.0:
        return abs(fb) > abs(f)
    return f * g > 0.0 and fb * gb > 0.0 and abs(fb) < abs(f)


@borrowing
def _robust(surface, ox, oy, oz, dx, dy, dz, p, t0, t1, min_step, max_step, tol, max_steps):
    t = t0
    f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, t, p)
    evals = 1
    ok = finite(f)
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
        fn, nx, ny, nz, gn = at(surface, ox, oy, oz, dx, dy, dz, tn, p)
        evals += 1
        okn = finite(fn)

        # -- the pair of samples to examine: (t, tb); tb is tn unless F stops being defined before it
        tb, fb, bx, by, bz, gb = tn, fn, nx, ny, nz, gn
        if ok != okn:
            te, e = _edge(surface, ox, oy, oz, dx, dy, dz, p, tn if okn else t, t if okn else tn, tol)
            fe, ex, ey, ez, ge = at(surface, ox, oy, oz, dx, dy, dz, te, p)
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
            # -- F turned twice in between (`turned_twice`: a bump or dip that may have crossed zero
            # and come back) or passed a pole beside a root: march the stretch again in steps an
            # eighth as long
            elif not crossed and turned_twice(f, g, fb, gb):
                finer = max(min_step, (tb - t) / 8.0)
                if finer < (creep if t < pole else max_step) and tb - t > 8.0 * tol:
                    pole, creep = (max(pole, tb) if t < pole else tb), finer
                    continue
            if crossed:
                r, fr, rx, ry, rz, e = refine(surface, ox, oy, oz, dx, dy, dz, p, t, f, g, hi, fhi, ghi, tol)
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
                    f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, tp, p)
                    t, ok = tp, finite(f)
                    evals += 1
                    continue
        fp, gp = f, g
        t, f, gx, gy, gz, g, ok = tn, fn, nx, ny, nz, gn, okn
    return (RAN_OUT if t < t1 else math.inf), math.nan, math.nan, math.nan, evals


@borrowing
def _monotone(surface, ox, oy, oz, dx, dy, dz, p, t0, t1, min_step, max_step, max_steps):
    t = t0
    f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, t, p)
    evals = 1
    positive = f > 0.0  # the sign where the march began
    while evals < max_steps:
        step = abs(f / g) if g != 0.0 else max_step
        if not finite(step):
            step = max_step
        t += min(max_step, max(min_step, step))
        if t > t1:
            break
        f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, t, p)
        evals += 1
        if finite(f) and (f > 0.0) != positive:
            return t, gx, gy, gz, evals
    return (RAN_OUT if t <= t1 else math.inf), math.nan, math.nan, math.nan, evals


@borrowing
def _newton(surface, ox, oy, oz, dx, dy, dz, p, t0, t1, tol, max_steps):
    t = t0
    evals = 0
    while evals < max_steps:
        f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, t, p)
        evals += 1
        if not finite(f):
            return math.inf, math.nan, math.nan, math.nan, evals
        step = f / g if g != 0.0 else math.inf
        if abs(step) < tol:
            t -= step
            if t0 <= t <= t1:
                return t, gx, gy, gz, evals
            return math.inf, math.nan, math.nan, math.nan, evals
        if abs(step) > 1.0:  # the paper's clamp: f * sign(f') / e^|f'|
            step = f * (1.0 if g > 0.0 else (-1.0 if g < 0.0 else 0.0)) / math.exp(abs(g))
        t -= step
    return RAN_OUT, math.nan, math.nan, math.nan, evals


@_jit(inline="always")
def _segment(origins, directions, starts, ends, box, max_distance, i):
    """Ray i, and the part [t0, t1] of it to march: inside the box, and inside [start, end] (fsurf.march.skip)."""
    ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
    dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
    t0, t1 = clip(ox, oy, oz, dx, dy, dz, box, max_distance)
    return ox, oy, oz, dx, dy, dz, max(t0, starts[i]), min(t1, ends[i])


@_jit(inline="always")
def _store(t_out, grad_out, evals_out, exhausted, i, hit):
    t, gx, gy, gz, evals = hit
    exhausted[i] = t != t  # RAN_OUT: no hit, and max_steps ran out before the segment's end
    t_out[i] = math.inf if t != t else t
    grad_out[i, 0], grad_out[i, 1], grad_out[i, 2], evals_out[i] = gx, gy, gz, evals


# One parallel entry point per method, each compiled only when a scene uses it (compiling the three
# together took twice as long as robust alone). Each writes t, ∇F and evaluations for every ray.


def _march_robust(
    surface, origins, directions, starts, ends, box, params, settings, t_out, grad_out, evals_out, exhausted
):
    min_step, max_step, tol, max_steps = settings[0], settings[1], settings[2], int(settings[3])
    for i in prange(origins.shape[0]):
        ox, oy, oz, dx, dy, dz, t0, t1 = _segment(origins, directions, starts, ends, box, settings[4], i)
        hit = (math.inf, math.nan, math.nan, math.nan, 0)
        if t0 <= t1:
            hit = _robust(surface, ox, oy, oz, dx, dy, dz, params, t0, t1, min_step, max_step, tol, max_steps)
        _store(t_out, grad_out, evals_out, exhausted, i, hit)


def _march_newton(
    surface, origins, directions, starts, ends, box, params, settings, t_out, grad_out, evals_out, exhausted
):
    tol, max_steps = settings[2], int(settings[3])
    for i in prange(origins.shape[0]):
        ox, oy, oz, dx, dy, dz, t0, t1 = _segment(origins, directions, starts, ends, box, settings[4], i)
        hit = (math.inf, math.nan, math.nan, math.nan, 0)
        if t0 <= t1:
            hit = _newton(surface, ox, oy, oz, dx, dy, dz, params, t0, t1, tol, max_steps)
        _store(t_out, grad_out, evals_out, exhausted, i, hit)


def _march_monotone(
    surface, origins, directions, starts, ends, box, params, settings, t_out, grad_out, evals_out, exhausted
):
    min_step, max_step, max_steps = settings[0], settings[1], int(settings[3])
    for i in prange(origins.shape[0]):
        ox, oy, oz, dx, dy, dz, t0, t1 = _segment(origins, directions, starts, ends, box, settings[4], i)
        hit = (math.inf, math.nan, math.nan, math.nan, 0)
        if t0 <= t1:
            hit = _monotone(surface, ox, oy, oz, dx, dy, dz, params, t0, t1, min_step, max_step, max_steps)
        _store(t_out, grad_out, evals_out, exhausted, i, hit)


def _signature():
    f8_2d, f8_1d = types.float64[:, ::1], types.float64[::1]
    return types.void(
        surface_type,
        f8_2d,
        f8_2d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_2d,
        types.int64[::1],
        types.boolean[::1],
    )


ENTRIES = {
    "robust": Entry("robust marcher", _march_robust, _signature, estimate_s=5.0),
    "newton": Entry("newton marcher", _march_newton, _signature, estimate_s=2.0),
    "monotone": Entry("monotone marcher", _march_monotone, _signature, estimate_s=2.0),
}
ENTRY = ENTRIES["robust"]  # the default method's, which the polynomial solver's fallback uses too
MARCHERS = tuple(ENTRIES)  # the methods marched here


def load(method: str = "robust") -> Callable:
    """The parallel entry point for `method`, compiled (or loaded from numba's cache) on first use."""
    return ENTRIES[method].load()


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
) -> Hits:
    """March every ray with `method` (robust, newton or monotone); t = inf where nothing was hit.

    `exhausted` marks the misses that are not proven: rays whose `max_steps` ran out
    before the end of their segment (for newton, before it converged).

    Rays go to the compiled marcher in chunks, so Ctrl-C (KeyboardInterrupt)
    stops a render between chunks and `progress` hears the fraction done.
    `span` (start, end), shaped like the rays, limits each ray to the part of
    its segment that may hold a surface (fsurf.march.skip proves the rest empty).
    """
    if method not in MARCHERS:
        raise ValueError(f"{method!r} is not marched here (one of {', '.join(MARCHERS)})")
    entry = load(method)
    rays = RayBatch(origins, directions)
    t, grad, evals, exhausted = rays.outputs()
    box, p, s = fixed_arguments(bounds, params, settings)
    starts, ends = rays.spans(span)
    o, d = rays.origins, rays.directions
    surface = pointer(surface, surface_type)  # typed once, not converted by numba at each call
    for c in rays.chunks(progress):
        entry(surface, o[c], d[c], starts[c], ends[c], box, p, s, t[c], grad[c], evals[c], exhausted[c])
    return rays.hits(t, grad, evals, exhausted)
