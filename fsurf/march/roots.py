"""polynomial F + rays → first roots along each ray, found exactly: no marching.

Per ray, compiled once per machine: the ray is clipped to the box (or to
[0, max_distance] when unbounded) and reparametrised to s ∈ [0, 1] from its
entry point b, D = (t1 − t0) d, for conditioning. The generated `along_ray`
kernel (fsurf.kernels.polynomial) gives P(s) = F(b + s D); P goes to
Bernstein form and is split by de Casteljau, nearest piece first: a piece
whose coefficients all have one sign (beyond the error bound) holds no
root; one sign change holds exactly one, found by safeguarded Newton on P
and polished by Newton on the real F through the surface kernel. A piece
still showing sign changes at the march tolerance is a tangential touch or
a cluster of roots: a hit there.

A ray falls back to the robust marcher when P is too badly conditioned (the
error bound is not small beside P), when P stays within its error of zero
over a stretch (a flat root such as q³, where only F can say where the sign
changes), when subdivision runs past its budget, or when Newton on F does
not converge next to the polynomial's root; stats count them.

Evaluations per ray count the work in units comparable to a marcher's: one
for the expansion, one per subdivision, one per polynomial evaluation, one
per surface-kernel evaluation (a ray outside the box costs none).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import prange, types

from fsurf.jitcache import Entry, borrowing
from fsurf.kernels.polynomial import ROUNDING, PolynomialSurface
from fsurf.kernels.signatures import along_type, pointer, surface_type
from fsurf.march import robust
from fsurf.march.rays import Hits, MarchSettings, RayBatch, at, clip, finite, fixed_arguments

BLOCK = 64  # rays per block of the parallel loop: each block allocates its scratch arrays once
STACK = 96  # pending pieces per ray: one per halving, and the march tolerance needs about 35
MAX_SPLITS = 4000  # a ray needing more de Casteljau splits than this is marched instead
NEWTON_ITERS = 80  # safeguarded Newton/bisection steps on P in an isolating piece
POLISH_ITERS = 4  # Newton steps on the real F from the polynomial's root
CONDITION_LIMIT = 1e-7  # fall back when P's error bound exceeds this share of |P|'s largest Bernstein coefficient
AGREEMENT = 1e3  # the polished root may move this many march tolerances (plus P's own uncertainty), no more

_jit = borrowing  # none of these allocates an array: no reference counting (fsurf.jitcache.borrowing)
_OK, _FALLBACK = 0, 1


# --- one ray ---------------------------------------------------------------------------


@_jit
def _horner(c, n, s):
    """P(s) and P'(s) from monomial coefficients."""
    f = c[n]
    g = 0.0
    for k in range(n - 1, -1, -1):
        g = g * s + f
        f = f * s + c[k]
    return f, g


@_jit
def _halves(stack, row, n, left):
    """de Casteljau at the middle: row `row` becomes its right half, row `left` its left half.

    Averaging in place, stack[row, k] keeps b_k^(n-k), the right half's k-th
    coefficient, and stack[row, 0] after round r is the left half's r-th.
    """
    stack[left, 0] = stack[row, 0]
    for r in range(1, n + 1):
        for k in range(n - r + 1):
            stack[row, k] = 0.5 * (stack[row, k] + stack[row, k + 1])
        stack[left, r] = stack[row, 0]


@_jit
def _classify(stack, row, n, err):
    """0: no root in the piece (one sign beyond the error); 1: exactly one simple root; 2: undecided."""
    lo, hi = stack[row, 0], stack[row, 0]
    changes = 0
    sure = True
    prev = 0.0
    for k in range(n + 1):
        b = stack[row, k]
        lo = min(lo, b)
        hi = max(hi, b)
        if abs(b) <= err:
            sure = False
        else:
            if prev != 0.0 and (b < 0.0) != (prev < 0.0):
                changes += 1
            prev = b
    if lo > err or hi < -err:
        return 0
    if sure and changes == 1:
        return 1
    return 2


@_jit
def _unsure(stack, row, n, err):
    """How many of a piece's Bernstein coefficients are within the rounding error of zero."""
    count = 0
    for k in range(n + 1):
        if abs(stack[row, k]) <= err:
            count += 1
    return count


@_jit
def _newton_on_p(c, n, u, fu, v, fv, close):
    """The root of P in [u, v] (P(u) = fu, P(v) = fv of opposite signs) to within `close`, by Newton
    from the secant's root, bisecting whenever a step leaves the bracket."""
    s = u + (v - u) * (fu / (fu - fv))
    evals = 0
    for _ in range(NEWTON_ITERS):
        f, g = _horner(c, n, s)
        evals += 1
        if f == 0.0:
            return s, evals
        if (f < 0.0) == (fu < 0.0):
            u, fu = s, f
        else:
            v = s
        nxt = s - f / g if g != 0.0 else math.nan
        if not (u < nxt < v):
            nxt = 0.5 * (u + v)
        if abs(nxt - s) <= close or v - u <= close:
            return nxt, evals
        s = nxt
    return s, evals


@_jit
def _first_root(c, expansion_err, n, bern, length, tol, stack, lo_s, hi_s):
    """(kind, s, uncertainty in s, evals) of P's first root in [0, 1]: kind 0 none, 1 simple, 2 touch, -1 fall back."""
    scale = 0.0
    for i in range(n + 1):
        acc = 0.0
        for j in range(i + 1):
            acc += bern[i, j] * c[j]
        stack[0, i] = acc
        scale = max(scale, abs(acc))
    # rounding in the expansion, then in the conversion and every later halving (averages: small)
    err = expansion_err + ROUNDING * 64.0 * scale
    if not (err <= CONDITION_LIMIT * scale):
        return -1, 0.0, 0.0, 1
    width_limit = max(tol / length, 64.0 * ROUNDING)
    close = max(0.1 * tol / length, 4.0 * ROUNDING)  # the polish on the real F takes it from here
    lo_s[0], hi_s[0] = 0.0, 1.0
    top = 1
    splits = 0
    while top > 0:
        top -= 1
        u, v = lo_s[top], hi_s[top]
        kind = _classify(stack, top, n, err)
        if kind == 0:
            continue
        fu, fv = stack[top, 0], stack[top, n]
        opposite = abs(fu) > err and abs(fv) > err and (fu < 0.0) != (fv < 0.0)
        if kind == 1 or (v - u <= width_limit and opposite):
            s, e = _newton_on_p(c, n, u, fu, v, fv, close)
            g = _horner(c, n, s)[1]
            sigma = err / abs(g) if g != 0.0 else v - u
            return 1, s, min(sigma, v - u), splits + e + 1
        if v - u <= width_limit:
            unsure = _unsure(stack, top, n, err)
            if unsure == 0:
                # clear sign changes in a piece as short as the tolerance: P touches zero here
                # (a double root, a ray grazing the surface) or its roots cluster
                return 2, 0.5 * (u + v), v - u, splits + 1
            if abs(fu) <= err:
                return 1, u, v - u, splits + 1  # P(u) is zero as far as P can tell: the polish decides
            if abs(fv) <= err and unsure == 1:
                return 1, v, v - u, splits + 1
            # P is within its rounding error of zero inside the piece (a flat, high-multiplicity root):
            # P cannot say where F changes sign here, the marcher can
            return -1, 0.0, 0.0, splits + 1
        if splits >= MAX_SPLITS or top + 2 > stack.shape[0]:
            return -1, 0.0, 0.0, splits + 1
        splits += 1
        # the right half stays in this row, the left goes above it: the nearer half is looked at first
        _halves(stack, top, n, top + 1)
        mid = 0.5 * (u + v)
        lo_s[top], hi_s[top] = mid, v
        lo_s[top + 1], hi_s[top + 1] = u, mid
        top += 2
    return 0, 0.0, 0.0, splits + 1


# --- one ray: all of it ----------------------------------------------------------------


@_jit
def _solve_ray(surface, along, n, bern, rounding, ox, oy, oz, dx, dy, dz, p, t0, t1, tol, c, stack, lo_s, hi_s):
    """(t, ∇F at the hit, evals, status) for one ray clipped to [t0, t1]."""
    length = t1 - t0
    if length == 0.0:  # the ray touches the box at one point (an edge or a corner)
        f, gx, gy, gz, _ = at(surface, ox, oy, oz, dx, dy, dz, t0, p)
        return (t0, gx, gy, gz, 1, _OK) if f == 0.0 else (math.inf, math.nan, math.nan, math.nan, 1, _OK)
    if not finite(length) or not (finite(dx) and finite(dy) and finite(dz)):
        return math.inf, math.nan, math.nan, math.nan, 0, _FALLBACK
    size = along(ox + t0 * dx, oy + t0 * dy, oz + t0 * dz, length * dx, length * dy, length * dz, p, c)
    kind, s, sigma, evals = _first_root(c, rounding * size, n, bern, length, tol, stack, lo_s, hi_s)
    evals += 1  # the expansion
    if kind == -1:
        return math.inf, math.nan, math.nan, math.nan, evals, _FALLBACK
    if kind == 0:
        return math.inf, math.nan, math.nan, math.nan, evals, _OK
    t = t0 + s * length
    f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, t, p)
    evals += 1
    if kind == 2 or f == 0.0:
        return t, gx, gy, gz, evals, _OK
    # polish on the real F: Newton steps that must converge near the polynomial's root
    reach = AGREEMENT * tol + 4.0 * sigma * length
    tp = t
    for _ in range(POLISH_ITERS):
        if not (g != 0.0 and finite(f) and finite(g)):
            break
        tn = tp - f / g
        if not abs(tn - t) <= reach:
            break
        if abs(tn - tp) <= tol:
            return tn, gx, gy, gz, evals, _OK
        tp = tn
        f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, tp, p)
        evals += 1
        if f == 0.0:
            return tp, gx, gy, gz, evals, _OK
    # F and P disagree about where the root is: the marcher decides
    return math.inf, math.nan, math.nan, math.nan, evals, _FALLBACK


@_jit
def _solve_block(surface, along, n, bern, rounding, origins, directions, box, params, tol, max_distance, first, last,
                 c, stack, lo_s, hi_s, t_out, grad_out, evals_out, fell):  # fmt: skip
    """Rays first … last−1 with one block's scratch (c, stack, lo_s, hi_s): a call of its own, compiled without
    reference counting, so the rays' calls count none either (the parallel loop's body cannot leave it out)."""
    for i in range(first, last):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        t0, t1 = clip(ox, oy, oz, dx, dy, dz, box, max_distance)
        if not t0 <= t1:
            t, gx, gy, gz, evals, status = math.inf, math.nan, math.nan, math.nan, 0, _OK
        else:
            t, gx, gy, gz, evals, status = _solve_ray(
                surface, along, n, bern, rounding, ox, oy, oz, dx, dy, dz, params, t0, t1, tol, c, stack, lo_s, hi_s
            )
        t_out[i] = t
        grad_out[i, 0] = gx
        grad_out[i, 1] = gy
        grad_out[i, 2] = gz
        evals_out[i] = evals
        fell[i] = status == _FALLBACK


def _solve_rays(
    surface, along, n, bern, rounding, origins, directions, box, params, settings, t_out, grad_out, evals_out, fell
):
    """Every ray's first root, into the caller's arrays; `fell` marks the rays left to the marcher."""
    tol, max_distance = settings[2], settings[4]
    count = origins.shape[0]
    for block in prange((count + BLOCK - 1) // BLOCK):
        c = np.empty(n + 1)
        stack = np.empty((STACK, n + 1))
        lo_s = np.empty(STACK)
        hi_s = np.empty(STACK)
        _solve_block(surface, along, n, bern, rounding, origins, directions, box, params, tol, max_distance,
                     block * BLOCK, min(count, (block + 1) * BLOCK), c, stack, lo_s, hi_s, t_out, grad_out, evals_out,
                     fell)  # fmt: skip


def _signature():
    f8_2d, f8_1d = types.float64[:, ::1], types.float64[::1]
    return types.void(
        surface_type,
        along_type,
        types.int64,
        f8_2d,
        types.float64,
        f8_2d,
        f8_2d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_2d,
        types.int64[::1],
        types.boolean[::1],
    )


ENTRY = Entry("polynomial solver", _solve_rays, _signature, estimate_s=8.0)


def load() -> Callable:
    """The parallel polynomial solver, compiled (or loaded from numba's cache) once per machine."""
    return ENTRY.load()


def march(
    solver: PolynomialSurface,
    surface,
    params: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    bounds,
    settings: MarchSettings,
    progress: Callable[[float], None] | None = None,
    fallback: Callable | None = None,
) -> Hits:
    """First roots of every ray, t = inf where nothing was hit; `fell_back` marks rays the polynomial left.

    Like fsurf.march.robust.march (same arrays, chunks for Ctrl-C and
    `progress`); the rays the polynomial cannot be trusted on are marched
    afterwards: by `fallback(origins, directions)` → Hits for (N, 3) rays when
    given (the certified method's never-miss path), else by the robust
    marcher. With a fallback, `proof` says how sure each answer is (a solved
    ray's is proven: 0) and `interval_evals` counts the fallback's.
    """
    entry = load()
    rays = RayBatch(origins, directions)
    t, grad, evals, fell = rays.outputs()
    box, p, s = fixed_arguments(bounds, params, settings)
    bern = solver.bernstein_matrix()
    rounding = solver.rounding()
    o, d = rays.origins, rays.directions
    along = pointer(solver.along_ray, along_type)  # the kernels typed once, not converted by numba at each call
    point = pointer(surface, surface_type)
    for c in rays.chunks(progress, share=0.95):  # the fallback march takes the rest
        entry(
            point, along, solver.degree, bern, rounding, o[c], d[c], box, p, s,
            t[c], grad[c], evals[c], fell[c],
        )  # fmt: skip
    exhausted = np.zeros(rays.n, dtype=np.bool_)  # a solved ray is a proven answer
    proof = np.zeros(rays.n, dtype=np.uint8) if fallback is not None else None
    interval_evals = np.zeros(rays.n) if fallback is not None else None
    if fell.any():
        if fallback is not None:
            marched = fallback(o[fell], d[fell])
            proof[fell], interval_evals[fell] = marched.proof, marched.interval_evals
        else:
            marched = robust.march(surface, p, o[fell], d[fell], bounds, settings, "robust")
            exhausted[fell] = marched.exhausted
        t[fell], grad[fell] = marched.t, marched.grad
        evals[fell] += marched.evals
    if progress is not None:
        progress(1.0)
    shaped = rays.shaped
    hits = Hits(shaped(t), shaped(grad), shaped(evals), fell_back=shaped(fell), exhausted=shaped(exhausted))
    if fallback is not None:
        hits.proof, hits.interval_evals = shaped(proof), shaped(interval_evals)
        hits.certified = hits.proof == 0
    return hits
