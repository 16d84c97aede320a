"""a stretch [a, b] of one ray + point and pruned interval kernels → its proven first root, or proof there is none.

The per-ray half of the default marcher (fsurf.march.frustum hands each ray the
stretches its shared cells could not rule out). A stretch is cut into
pieces, nearest first; the slope kernel (fsurf.kernels.pruned) bounds F and ∇F·d
over the box of each piece:

- F's bounds exclude 0: no root in the piece (or F is undefined on all of it);
- ∇F·d's bounds exclude 0 and F's are finite (no pole): F is monotone on the
  piece, so it holds a root exactly when its ends differ in sign, and that
  root is unique: refined to `tol` by Newton/bisection, it is the proven
  first root of the stretch, since every piece before it was ruled out;
- otherwise the piece is cut again. Blind halving would spend two interval
  evaluations per halving on the way to a root, so the cuts follow a
  candidate instead: the robust marcher's point steps find the likely first
  root r first (a few point evaluations), and a piece holding r is cut into
  a small piece around r, which soon becomes monotone, and the stretch
  before it; pieces before r are cut where their distances to r have their
  geometric mean, so that each part is about as far from r as it is long,
  which is what interval bounds can rule out. If r was not the first root,
  a piece before it fails to be ruled out and the search goes on there.
  Where F (or its derivative) is unbounded on a piece and changes sign
  across it, as at a pole or across a jump, the cuts aim at that sign
  change instead (`pole`: Newton's method on 1/F): it is cut out in a piece
  of tol, which decide_small tells from a root, and bounds rule out the
  stretches on either side. Halving down to it took two interval
  evaluations a halving, 20-50 a pole crossed.

Pieces as short as `tol` are decided much as the old certified marcher did:
a sign change whose refinement leaves |F| below half the smaller end's (or
tiny beside the ray's |F|, TOUCH_SCALE) is a root, one that makes it grow
or keeps it is a pole or a jump (no surface); no sign change with |F| at the bottom
of a dip within `tol` of zero, as a double root leaves it, is a tangential
touch (a hit, decided rather than proven). Where a ray needs more than
BUDGET interval evaluations, the proof stops and the safe path answers for
the rest of the stretch: the robust marcher stepping at 1/DENSE_STEPS of it,
with its dip detection; the answer is marked unproven, never a silent miss.
"""

from __future__ import annotations

import math

import numpy as np

from fsurf.jitcache import borrowing
from fsurf.kernels.inclusion import fdown as down
from fsurf.kernels.inclusion import fup as up
from fsurf.march.rays import REFINE_ITERS, at, copy_row, finite, refine
from fsurf.march.robust import _robust

# what one stretch of a ray can come to
EMPTY, HIT, TOUCH, UNPROVEN_HIT, UNPROVEN_EMPTY = 0, 1, 2, 3, 4

STACK = 256  # pending pieces of a stretch (a cut adds one or two); a full stack sends the rest to the safe path
BUDGET = 600  # interval evaluations a ray may spend on proofs before the safe path answers
CANDIDATE_STEPS = 64  # point evaluations the search for a candidate root may spend
CANDIDATE_SPLITS = 8  # the candidate search cuts a piece into at least this many steps
SEARCHES = 4  # candidate searches per stretch (a new one once the last candidate is passed)
DENSE_STEPS = 512  # the safe path steps at this fraction of the stretch left to it
NEAR = 4.0  # a sample within NEAR·tol·|∇F·d| of zero touches the surface ...
TOUCH_SCALE = 1e-6  # ... when its |F| is also this small beside |F| at the stretch's ends
WIDEN = 4.0 * 2.0**-52  # a piece's box is widened by this share of its coordinates (rounding of o + t d)

_jit = borrowing  # none of these allocates an array: no reference counting (fsurf.jitcache.borrowing)


@_jit(inline="always")
def span(o, d, a, b):
    """Bounds of o + t d for t in [a, b], widened past the rounding of o + t d."""
    u, v = o + a * d, o + b * d
    lo, hi = min(u, v), max(u, v)
    slack = WIDEN * (abs(o) + abs(a * d) + abs(b * d))
    return down(lo - slack), up(hi + slack)


@_jit(inline="always")
def bound(slope, ox, oy, oz, dx, dy, dz, p, a, b, c, out):
    """(flo, fhi, slo, shi): F and ∇F·d over the box of the ray's piece [a, b], given the choices `c`."""
    xlo, xhi = span(ox, dx, a, b)
    ylo, yhi = span(oy, dy, a, b)
    zlo, zhi = span(oz, dz, a, b)
    return slope(xlo, xhi, ylo, yhi, zlo, zhi, dx, dx, dy, dy, dz, dz, p, c, out)


@_jit(inline="always")
def monotone(flo, fhi, slo, shi):
    """F bounded (so no pole inside) and its derivative along the ray of one sign: at most one root."""
    return -math.inf < flo and fhi < math.inf and (slo > 0.0 or shi < 0.0)


@_jit(inline="always")
def near_zero(f, slope, tol):
    """|F| within NEAR·tol·|∇F·d| of zero: worth asking whether it touches (which needs the ray's scale)."""
    return finite(f) and abs(f) <= NEAR * tol * abs(slope)


@_jit(inline="always")
def _touches(f, slope, tol, scale):
    """|F| is zero to within tol along the ray and tiny beside the ray's own |F| (a pole's is huge)."""
    return finite(f) and abs(f) <= NEAR * tol * slope and abs(f) <= TOUCH_SCALE * scale


@_jit
def decide_small(surface, ox, oy, oz, dx, dy, dz, p, a, b, tol, scale):
    """A piece no longer than tol: (kind, t, gradient, evals) with kind EMPTY, HIT or TOUCH."""
    fa, ax, ay, az, ga = at(surface, ox, oy, oz, dx, dy, dz, a, p)
    m = 0.5 * (a + b)
    fm, mx, my, mz, gm = at(surface, ox, oy, oz, dx, dy, dz, m, p)
    fb, bx, by, bz, gb = at(surface, ox, oy, oz, dx, dy, dz, b, p)
    evals = 3
    if fa == 0.0:
        return HIT, a, ax, ay, az, evals
    for lo, flo, glo, hi, fhi, ghi in ((a, fa, ga, m, fm, gm), (m, fm, gm, b, fb, gb)):
        if finite(flo) and finite(fhi) and (flo < 0.0) != (fhi < 0.0):
            r, fr, rx, ry, rz, e = refine(surface, ox, oy, oz, dx, dy, dz, p, lo, flo, glo, hi, fhi, ghi, tol)
            evals += e
            # a root leaves |F| below half the smaller end's, or tiny beside the ray's |F| (an end may already
            # sit on the root, within rounding: pieces steered to a candidate put one there); a pole makes it
            # grow, a jump (sign, atan2's cut) keeps it
            if abs(fr) <= 0.5 * min(abs(flo), abs(fhi)) or abs(fr) <= TOUCH_SCALE * scale:
                return HIT, r, rx, ry, rz, evals
            return EMPTY, math.inf, math.nan, math.nan, math.nan, evals  # a pole or a jump
    if fm == 0.0:
        return HIT, m, mx, my, mz, evals
    slope = max(abs(ga), abs(gm), abs(gb))
    # the lowest of the three samples; ∇F vanishes at a double root, so the normal comes from beside it
    if _touches(fa, slope, tol, scale) and not abs(fm) < abs(fa):
        return TOUCH, a, mx, my, mz, evals
    if _touches(fm, slope, tol, scale) and not abs(fb) < abs(fm):
        return TOUCH, m, ax, ay, az, evals
    if _touches(fb, slope, tol, scale):
        return TOUCH, b, mx, my, mz, evals
    return EMPTY, math.inf, math.nan, math.nan, math.nan, evals


@_jit
def candidate(surface, ox, oy, oz, dx, dy, dz, p, u, v, tol):
    """The robust marcher's first root in [u, v] (inf for none), whether F crosses zero there, and evals."""
    step = (v - u) / CANDIDATE_SPLITS
    r, _, _, _, evals = _robust(
        surface, ox, oy, oz, dx, dy, dz, p, u, v, min(tol, step), step, tol, np.int64(CANDIDATE_STEPS)
    )
    if not r < math.inf:
        return math.inf, False, evals
    fl = at(surface, ox, oy, oz, dx, dy, dz, max(u, r - 2.0 * tol), p)[0]
    fr = at(surface, ox, oy, oz, dx, dy, dz, min(v, r + 2.0 * tol), p)[0]
    return r, (fl < 0.0) != (fr < 0.0), evals + 2


@_jit
def _safe(surface, ox, oy, oz, dx, dy, dz, p, u, b, tol):
    """The safe path over [u, b], where a proof ran out of work: dense robust steps (1/DENSE_STEPS of it), with
    the robust marcher's dip detection; (UNPROVEN_HIT or UNPROVEN_EMPTY, t, ∇F, point evals)."""
    step = max(tol, (b - u) / DENSE_STEPS)
    t, gx, gy, gz, e = _robust(surface, ox, oy, oz, dx, dy, dz, p, u, b, min(tol, step), step, tol, np.int64(1 << 30))
    kind = UNPROVEN_HIT if t < math.inf else UNPROVEN_EMPTY
    return kind, t, gx, gy, gz, e


@_jit
def pole(surface, ox, oy, oz, dx, dy, dz, p, a, fa, ga, b, fb, gb, tol):
    """Where F changes sign in [a, b] (finite ends of opposite signs) as at a pole, to about tol: (t, point evals).

    Newton's method on 1/F, inside the bracket: its step t + F/(∇F·d) lands
    on a simple pole c/(t - q) at once, where Newton on F itself steps away.
    A step outside the bracket halves it instead. At a root rather than a
    pole the steps head away from it and the bracket is mostly halved down
    to tol: either way the sign change is found, which is all the cuts
    around it need.
    """
    evals = 0
    for _ in range(REFINE_ITERS):
        if b - a <= tol:
            break
        if abs(fa) > abs(fb):
            c, fc, gc = a, fa, ga
        else:
            c, fc, gc = b, fb, gb
        n = c + fc / gc if gc != 0.0 else math.nan
        if abs(n - c) <= tol and a <= n <= b:
            return n, evals  # the step is below tol: c is that close to the pole
        if not (a < n < b):
            n = 0.5 * (a + b)
        fn, _, _, _, gn = at(surface, ox, oy, oz, dx, dy, dz, n, p)
        evals += 1
        if not finite(fn) or fn == 0.0:
            return n, evals
        if (fn < 0.0) == (fa < 0.0):
            a, fa, ga = n, fn, gn
        else:
            b, fb, gb = n, fn, gn
    return 0.5 * (a + b), evals


@_jit(inline="always")
def _ends(surface, ox, oy, oz, dx, dy, dz, p, u, v, last_t, last_f, last_g):
    """(F, ∇F·d) at u, reused when u is the last point evaluated (t, F, ∇F·d: last_*), then F, ∇F and ∇F·d
    at v, and the point evaluations that took."""
    evals = 1
    if u == last_t:
        fu, gu = last_f, last_g
    else:
        fu, _, _, _, gu = at(surface, ox, oy, oz, dx, dy, dz, u, p)
        evals += 1
    fv, vx, vy, vz, gv = at(surface, ox, oy, oz, dx, dy, dz, v, p)
    return fu, gu, fv, vx, vy, vz, gv, evals


@_jit(inline="always")
def _push(seg_a, seg_b, seg_c, n, a, b, choices):
    seg_a[n], seg_b[n] = a, b
    copy_row(seg_c, n, choices)
    return n + 1


@_jit
def solve(surface, slope, ox, oy, oz, dx, dy, dz, p, a, b, tol, ends, choices, seg_a, seg_b, seg_c, out, budget):
    """The first root of one ray in [a, b]: (kind, t, ∇F, point evals, interval evals, start of what is unproven).

    `ends` holds the ray's whole segment [t0, t1] and |F| at its ends (-1 until
    needed: `scale_of` fills it in), what a touch's |F| must be tiny beside.
    `choices` are those proven for a box holding the whole stretch (fsurf.kernels.pruned);
    seg_a, seg_b (STACK) and seg_c (STACK × choices), `out` (choices) are scratch.
    `budget` interval evaluations may be spent; after that the safe path answers
    (UNPROVEN_HIT or UNPROVEN_EMPTY, with everything before the returned start proven).
    """
    n = _push(seg_a, seg_b, seg_c, 0, a, b, choices)
    point_evals, interval_evals = 0, 0
    r, crossing, searches = math.nan, False, 0  # the candidate first root
    q = math.nan  # a sign change where F is unbounded (a pole, mostly), found by `pole`
    plain_a, plain_b = math.inf, -math.inf  # the last piece F was unbounded on without a sign change at its ends
    scale = ends[2]
    last_t, last_f, last_g = math.nan, math.nan, math.nan  # the last point evaluated, reused at the next piece
    while n > 0:
        n -= 1
        u, v = seg_a[n], seg_b[n]
        if interval_evals >= budget:
            kind, t, gx, gy, gz, e = _safe(surface, ox, oy, oz, dx, dy, dz, p, u, b, tol)
            return kind, t, gx, gy, gz, point_evals + e, interval_evals, u
        flo, fhi, slo, shi = bound(slope, ox, oy, oz, dx, dy, dz, p, u, v, seg_c[n], out)
        interval_evals += 1
        if not (flo <= 0.0 <= fhi):
            continue  # proven: no root here (or F is undefined on all of it)
        if monotone(flo, fhi, slo, shi):
            fu, gu, fv, vx, vy, vz, gv, e = _ends(surface, ox, oy, oz, dx, dy, dz, p, u, v, last_t, last_f, last_g)
            point_evals += e
            last_t, last_f, last_g = v, fv, gv
            if finite(fu) and finite(fv):
                if fu == 0.0:
                    _, ux, uy, uz, _ = at(surface, ox, oy, oz, dx, dy, dz, u, p)
                    return HIT, u, ux, uy, uz, point_evals + 1, interval_evals, v
                if fv == 0.0:
                    return HIT, v, vx, vy, vz, point_evals, interval_evals, v
                if (fu < 0.0) != (fv < 0.0):
                    t, _, tx, ty, tz, e = refine(surface, ox, oy, oz, dx, dy, dz, p, u, fu, gu, v, fv, gv, tol)
                    return HIT, t, tx, ty, tz, point_evals + e, interval_evals, v
                # no sign change: no root inside; but a double root may sit right at an end
                if scale < 0.0 and (near_zero(fu, gu, tol) or near_zero(fv, gv, tol)):
                    scale = scale_of(surface, ox, oy, oz, dx, dy, dz, p, ends)
                    point_evals += 2
                if _touches(fu, abs(gu), tol, scale):
                    _, ux, uy, uz, _ = at(surface, ox, oy, oz, dx, dy, dz, u, p)
                    return TOUCH, u, ux, uy, uz, point_evals + 1, interval_evals, v
                if _touches(fv, abs(gv), tol, scale):
                    return TOUCH, v, vx, vy, vz, point_evals, interval_evals, v
                continue
        if v - u <= tol:
            if scale < 0.0:
                scale = scale_of(surface, ox, oy, oz, dx, dy, dz, p, ends)
                point_evals += 2
            kind, t, gx, gy, gz, e = decide_small(surface, ox, oy, oz, dx, dy, dz, p, u, v, tol, scale)
            point_evals += e
            if kind != EMPTY:
                return kind, t, gx, gy, gz, point_evals, interval_evals, v
            continue
        # -- cut the piece: around the candidate root, or towards it
        if not (u < r) and searches < SEARCHES:
            searches += 1
            r, crossing, e = candidate(surface, ox, oy, oz, dx, dy, dz, p, u, v, tol)
            point_evals += e
        w = max(u, r - 2.0 * tol) if u < r < v else v  # F's sign changes at the candidate root: look before it
        jumps = not (finite(flo) and finite(fhi) and finite(slo) and finite(shi))  # a pole, or a jump (sign, a cut)
        if jumps and not (u < q < v) and not (plain_a <= u and w <= plain_b) and u < w:
            # F unbounded here, as by a pole, or its derivative, where F may jump: where F changes sign, the cuts
            # close in on it at once (they would halve their way to it, two interval evaluations a halving)
            fu, gu, fw, _, _, _, gw, e = _ends(surface, ox, oy, oz, dx, dy, dz, p, u, w, last_t, last_f, last_g)
            point_evals += e
            last_t, last_f, last_g = w, fw, gw
            if finite(fu) and finite(fw) and (fu < 0.0) != (fw < 0.0) and fu != 0.0 and fw != 0.0:
                q, e = pole(surface, ox, oy, oz, dx, dy, dz, p, u, fu, gu, w, fw, gw, tol)
                point_evals += e
            else:
                plain_a, plain_b = u, w  # no sign change to close in on: its pieces are cut as before
        aim, point = r, not crossing  # where the cuts close in; a point (a touch, a pole) goes in a piece of tol,
        if u < q and not (r < q):  # which decide_small decides
            aim, point = q, True
        h = min(0.45 * tol, 0.25 * (v - u)) if point else 0.25 * (v - u)
        if n + 3 > STACK:
            # every piece waiting lies beyond this one: the safe path answers from here (a piece dropped
            # here would be a silent miss; poor bounds, as a fourier term's Lipschitz ones, can get here)
            kind, t, gx, gy, gz, e = _safe(surface, ox, oy, oz, dx, dy, dz, p, u, b, tol)
            return kind, t, gx, gy, gz, point_evals + e, interval_evals, u
        if u < aim < v:
            lo, hi = max(u, aim - h), min(v, aim + h)
            if hi < v:
                n = _push(seg_a, seg_b, seg_c, n, hi, v, out)
            n = _push(seg_a, seg_b, seg_c, n, lo, hi, out)
            if u < lo:
                n = _push(seg_a, seg_b, seg_c, n, u, lo, out)
            continue
        m = 0.5 * (u + v)
        if v < aim < math.inf:
            g = aim - math.sqrt((aim - u) * (aim - v))  # as far from the aim as each part is long
            if u + 0.01 * (v - u) < g < v - 0.01 * (v - u):
                m = g
        n = _push(seg_a, seg_b, seg_c, n, m, v, out)
        n = _push(seg_a, seg_b, seg_c, n, u, m, out)
    return EMPTY, math.inf, math.nan, math.nan, math.nan, point_evals, interval_evals, b


@_jit
def scale_of(surface, ox, oy, oz, dx, dy, dz, p, ends):
    """The larger |F| at the ends of the ray's segment (ends[0], ends[1]), kept in ends[2]."""
    fa = at(surface, ox, oy, oz, dx, dy, dz, ends[0], p)[0]
    fb = at(surface, ox, oy, oz, dx, dy, dz, ends[1], p)[0]
    ends[2] = max(abs(fa) if finite(fa) else 0.0, abs(fb) if finite(fb) else 0.0)
    return ends[2]
