"""Interval arithmetic in compiled code: an inclusion function for every function of the language.

An interval is a pair (lo, hi). Given intervals for its arguments, each
function here returns an interval that contains every value it takes on
them. Results are widened outward by one ulp (`numpy.nextafter`), because
numba cannot switch the FPU's rounding mode, so rounding never makes a bound
too tight: by more where one ulp is not enough (libm's hyperbolic functions
and their inverses are off by up to two ulps, an n-th power by repeated
multiplication by about n, cbrt's pow(u, 1/3) by |ln u|·2e-17), and sin,
cos and tan place their peaks and poles with a margin of a few ulps of the
argument. tests/kernels/test_inclusion.py checks every result against the
exact range (fractions, mpmath) and for tightness.

- A function's domain is respected: sqrt, log, asin, acos, real powers,
  acosh, atanh clip their argument to the domain, and an argument wholly
  outside it gives the empty interval (NaN, NaN), which means "undefined
  here" and never contains a root.
- Division by an interval containing 0, tan over one of its poles, and
  atan2 across its branch cut give the whole line (or its full range).
- sin and cos know their period; min, max, abs, sign and the Heaviside step
  are exact; Piecewise takes the union of its branches.

Generated interval kernels (fsurf.kernels.interval) import these and LLVM
inlines them; the marchers use the arithmetic directly.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from fsurf.fourier import evaluate as _fourier
from fsurf.fourier.evaluate import BOUND as _FOURIER_BOUND
from fsurf.fourier.evaluate import CURVE as _FOURIER_CURVE
from fsurf.fourier.evaluate import borrowed, fourier_eval, spline_hull, spline_value
from fsurf.jitcache import cached_jit

_inline = cached_jit(nogil=True, error_model="numpy")  # LLVM inlines them into each kernel
TAU = 2.0 * math.pi
# libm's worst error in ulps for sinh, cosh, tanh and their inverses (glibc documents 2; measured up to 1.9);
# the others used here (sin, cos, tan, asin, acos, atan, atan2, exp, log, pow, sqrt) are within one
LIBM_ULPS = 2
# generated kernels inline these functions: a change here must not reuse a stale cached kernel
SOURCE_HASH = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]
HALF_PI = 0.5 * math.pi


# --- rounding and building blocks ------------------------------------------------------


@_inline
def down(v):
    return np.nextafter(v, -np.inf)


@_inline
def up(v):
    return np.nextafter(v, np.inf)


ULP = 2.0**-52  # |v| times this is at least one ulp of v
TINY = 5e-324  # the smallest subnormal: one ulp of 0
_LARGEST = 1.7976931348623157e308


@_inline
def fdown(v):
    """A double ≤ `down(v)` by arithmetic, where `nextafter` is a libm call that costs more than the rest of an
    interval addition (one to three ulps below v).

    v − (|v| 2⁻⁵² + 2⁻¹⁰⁷⁴): the amount taken off is at least an ulp of v, so
    the exact difference is at most v's lower neighbour, and rounding to
    nearest, being monotone, cannot bring it above that neighbour. A rounded
    sum or product is no further from the exact one than a neighbour, so
    `fdown` of it is a lower bound, as `down` of it is. +inf goes down to the
    largest double (an overflowed lower bound still bounds); -inf and NaN stay,
    as `down` leaves them.
    """
    if v - v == 0.0:
        return v - (abs(v) * ULP + TINY)
    return _LARGEST if v > 0.0 else v


@_inline
def fup(v):
    """A double ≥ `up(v)` by arithmetic: `fdown`'s mirror."""
    if v - v == 0.0:
        return v + (abs(v) * ULP + TINY)
    return -_LARGEST if v < 0.0 else v


@_inline
def point(v):
    """The interval holding exactly one float."""
    return (v, v)


@_inline
def empty():
    return (math.nan, math.nan)


@_inline
def _out(lo, hi):
    """(lo, hi) widened by an ulp each way; NaN bounds (undefined) stay NaN."""
    return (down(lo), up(hi))


@_inline
def _out_ulps(lo, hi, k):
    """(lo, hi) widened by at least k ulps and one more each way: for results of k rounded operations.
    Infinite ends stay as they are (inf − inf would be NaN, "undefined")."""
    if lo - lo == 0.0:
        lo = lo - abs(lo) * (k * 2.3e-16)
    if hi - hi == 0.0:
        hi = hi + abs(hi) * (k * 2.3e-16)
    return (down(lo), up(hi))


@_inline
def whole():
    return (-math.inf, math.inf)


@_inline
def contains_zero(a):
    return a[0] <= 0.0 <= a[1]


# --- arithmetic -----------------------------------------------------------------------


@_inline
def iadd(a, b):
    return _out(a[0] + b[0], a[1] + b[1])


@_inline
def isub(a, b):
    return _out(a[0] - b[1], a[1] - b[0])


@_inline
def ineg(a):
    return (-a[1], -a[0])


@_inline
def _times(u, v):
    # 0 × inf counts as 0: the bound of a product with a zero factor is zero
    if u == 0.0 or v == 0.0:
        return 0.0
    return u * v


@_inline
def imul(a, b):
    p1, p2 = _times(a[0], b[0]), _times(a[0], b[1])
    p3, p4 = _times(a[1], b[0]), _times(a[1], b[1])
    return _out(min(p1, p2, p3, p4), max(p1, p2, p3, p4))


@_inline
def iinv(b):
    """1/b; where b reaches 0 only at an end, a half-line (1/b over (0, hi] is [1/hi, inf]): an even pole
    such as z^-2 = 1/z² then keeps the sign it has on both sides, and bounds can rule its neighbourhood out."""
    if b[0] < 0.0 < b[1] or (b[0] == 0.0 and b[1] == 0.0):
        return whole()
    if b[0] == 0.0:
        return (down(1.0 / b[1]), math.inf)
    if b[1] == 0.0:
        return (-math.inf, up(1.0 / b[0]))
    return _out(1.0 / b[1], 1.0 / b[0])


@_inline
def idiv(a, b):
    return imul(a, iinv(b))


@_inline
def ipow_int(a, n):
    """a**n for a whole number n (even powers fold negative values over)."""
    if n == 0:
        return (1.0, 1.0)
    m = abs(n)
    if m == 1:  # x^-1 (1/x, as F's division is written), exact: no power loop, no widening
        return iinv(a) if n < 0 else a
    lo, hi = a[0] ** m, a[1] ** m  # repeated multiplication: up to about m rounding errors
    if m % 2 == 1 or a[0] >= 0.0:
        power = _out_ulps(lo, hi, m)
    elif a[1] <= 0.0:
        power = _out_ulps(hi, lo, m)
    else:
        power = (0.0, _out_ulps(0.0, max(lo, hi), m)[1])
    return iinv(power) if n < 0 else power


@_inline
def _nonnegative(a):
    """The part of `a` in [0, inf); empty when there is none."""
    if not a[1] >= 0.0:
        return empty()
    return (max(a[0], 0.0), a[1])


@_inline
def ipow_real(a, r):
    """a**r for a fixed non-integer r: defined for a >= 0."""
    a = _nonnegative(a)
    if r > 0.0:
        return _out(a[0] ** r, a[1] ** r)
    lo = a[1] ** r
    hi = math.inf if a[0] == 0.0 else a[0] ** r
    return _out(lo, hi)


@_inline
def ipow(a, b):
    """a**b for an interval exponent: exp(b log a), a ≥ 0 (0**b is 0, 1 or inf as b is positive, 0 or negative)."""
    if not a[1] >= 0.0:
        return empty()
    log_a = ilog(a) if a[1] > 0.0 else (-math.inf, -math.inf)
    return iexp(imul(b, log_a))


@_inline
def isqrt(a):
    a = _nonnegative(a)
    if a[0] != a[0]:
        return empty()
    return (max(0.0, down(math.sqrt(a[0]))), up(math.sqrt(a[1])))


@_inline
def _cbrt_slack(u, r):
    """How far r = |u|**(1/3), the point kernel's cube root, may be from the true one: pow's rounding
    (an ulp), and the exponent 1/3 rounded to a double (1.9e-17 short), which costs |ln |u|| × 1.9e-17
    relative (115 ulps at 1e300). The bound holds both r and the true root."""
    if r == 0.0 or not r - r == 0.0:
        return 0.0
    return abs(r) * (2.3e-16 + 2e-17 * abs(math.log(abs(u))))


@_inline
def icbrt(a):
    lo = math.copysign(abs(a[0]) ** (1.0 / 3.0), a[0])
    hi = math.copysign(abs(a[1]) ** (1.0 / 3.0), a[1])
    return (down(lo - _cbrt_slack(a[0], lo)), up(hi + _cbrt_slack(a[1], hi)))


@_inline
def iabs(a):
    if a[0] >= 0.0:
        return a
    if a[1] <= 0.0:
        return (-a[1], -a[0])
    return (0.0, max(-a[0], a[1]))


@_inline
def _sign(v):
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


@_inline
def isign(a):
    return (_sign(a[0]), _sign(a[1]))


@_inline
def _heaviside(v):
    return 1.0 if v > 0.0 else (0.0 if v < 0.0 else 0.5)


@_inline
def iheaviside(a):
    return (_heaviside(a[0]), _heaviside(a[1]))  # monotone: the ends bound it


@_inline
def imin(a, b):
    return (min(a[0], b[0]), min(a[1], b[1]))


@_inline
def imax(a, b):
    return (max(a[0], b[0]), max(a[1], b[1]))


@_inline
def straddles_zero(a):
    """Whether sign or the Heaviside step jumps inside `a` (so the gradient says nothing)."""
    return a[0] <= 0.0 <= a[1]


@_inline
def straddles_cut(y, x):
    """Whether the box meets atan2's branch cut (y = 0, x ≤ 0), where it jumps by 2π."""
    return y[0] <= 0.0 <= y[1] and x[0] <= 0.0


@_inline
def iunion(a, b):
    return (min(a[0], b[0]), max(a[1], b[1]))


# --- elementary functions ------------------------------------------------------------------


@_inline
def iexp(a):
    if a[0] != a[0]:
        return empty()
    return (max(0.0, down(math.exp(a[0]))), up(math.exp(a[1])))


@_inline
def ilog(a):
    if not a[1] > 0.0:
        return empty()
    lo = -math.inf if a[0] <= 0.0 else math.log(a[0])
    return _out(lo, math.log(a[1]))


@_inline
def _slack(lo, hi):
    """How far phase + k·period (TAU or π, each a rounded double, times k, plus the rounding of the sums)
    may be from the true point near lo and hi: a few ulps of the larger end, never less than at 1."""
    return 4e-16 * max(abs(lo), abs(hi), 1.0)


@_inline
def _between(lo, hi, phase, period):
    """True when lo <= phase + k·period <= hi for some whole k, or so nearly that rounding cannot tell
    (a peak or a pole missed by rounding would make the bound wrong; one counted needlessly only loosens it)."""
    slack = _slack(lo, hi)
    k = math.ceil((lo - slack - phase) / period)
    return phase + k * period <= hi + slack


@_inline
def _peak_between(lo, hi, phase):
    """True when lo <= phase + 2πk <= hi for some whole k (or too nearly to tell)."""
    return _between(lo, hi, phase, TAU)


@_inline
def isin(a):
    if not (a[1] - a[0] < TAU):
        return (-1.0, 1.0)
    s0, s1 = math.sin(a[0]), math.sin(a[1])
    lo, hi = down(min(s0, s1)), up(max(s0, s1))
    if _peak_between(a[0], a[1], HALF_PI):
        hi = 1.0
    if _peak_between(a[0], a[1], -HALF_PI):
        lo = -1.0
    return (max(lo, -1.0), min(hi, 1.0))


@_inline
def icos(a):
    if not (a[1] - a[0] < TAU):
        return (-1.0, 1.0)
    c0, c1 = math.cos(a[0]), math.cos(a[1])
    lo, hi = down(min(c0, c1)), up(max(c0, c1))
    if _peak_between(a[0], a[1], 0.0):
        hi = 1.0
    if _peak_between(a[0], a[1], math.pi):
        lo = -1.0
    return (max(lo, -1.0), min(hi, 1.0))


@_inline
def itan(a):
    if not (a[1] - a[0] < math.pi):
        return whole()
    if _between(a[0], a[1], HALF_PI, math.pi):
        return whole()  # a pole inside
    return _out(math.tan(a[0]), math.tan(a[1]))


@_inline
def _clip11(a):
    if not (a[1] >= -1.0 and a[0] <= 1.0):
        return empty()
    return (max(a[0], -1.0), min(a[1], 1.0))


@_inline
def iasin(a):
    a = _clip11(a)
    return _out(math.asin(a[0]), math.asin(a[1]))


@_inline
def iacos(a):
    a = _clip11(a)
    return _out(math.acos(a[1]), math.acos(a[0]))


@_inline
def iatan(a):
    return _out(math.atan(a[0]), math.atan(a[1]))


@_inline
def iatan2(y, x):
    """atan2 over a box: its full range where the box meets the origin or the branch cut."""
    if y[0] <= 0.0 <= y[1] and x[0] <= 0.0:
        return (down(-math.pi), up(math.pi))  # math.pi is π rounded down
    c1, c2 = math.atan2(y[0], x[0]), math.atan2(y[0], x[1])
    c3, c4 = math.atan2(y[1], x[0]), math.atan2(y[1], x[1])
    return _out(min(c1, c2, c3, c4), max(c1, c2, c3, c4))


@_inline
def isinh(a):
    return _out_ulps(math.sinh(a[0]), math.sinh(a[1]), LIBM_ULPS)


@_inline
def icosh(a):
    lo, hi = _out_ulps(min(math.cosh(a[0]), math.cosh(a[1])), max(math.cosh(a[0]), math.cosh(a[1])), LIBM_ULPS)
    return (1.0 if a[0] <= 0.0 <= a[1] else max(1.0, lo), hi)


@_inline
def itanh(a):
    if a[0] != a[0]:
        return empty()
    lo, hi = _out_ulps(math.tanh(a[0]), math.tanh(a[1]), LIBM_ULPS)
    return (max(-1.0, lo), min(1.0, hi))


@_inline
def iasinh(a):
    return _out_ulps(math.asinh(a[0]), math.asinh(a[1]), LIBM_ULPS)


@_inline
def iacosh(a):
    if not a[1] >= 1.0:
        return empty()
    lo, hi = _out_ulps(math.acosh(max(a[0], 1.0)), math.acosh(a[1]), LIBM_ULPS)
    return (max(0.0, lo), hi)


@_inline
def iatanh(a):
    if not (a[1] > -1.0 and a[0] < 1.0):
        return empty()
    lo = -math.inf if a[0] <= -1.0 else math.atanh(a[0])
    hi = math.inf if a[1] >= 1.0 else math.atanh(a[1])
    return _out_ulps(lo, hi, LIBM_ULPS)


@_inline
def ifourier(p, off, u, v, w):
    """A fourier term over a box from f and ∇f at its centre c, r the half diagonal: f within
    |∇f(c)|·r + H·r²/2 (Taylor, H bounding each ∇(∂f/∂x_i): fsurf.fourier.evaluate.CURVE) or the Lipschitz
    bound's L·r (BOUND), whichever is less; each ∂f/∂x_i within H·r of its value at c, and within ±L.
    A slack of 1e-12 of the terms' scale covers the evaluator's rounding. A spline with a brick pyramid
    is bounded by its coefficients' hulls instead (`_ispline`)."""
    if p[off + _fourier.MODE] == _fourier.SPLINE and p[off + _fourier.BRICKS] > 0.0:
        return _ispline(borrowed(p), off, u, v, w)
    bound, curve = p[off + _FOURIER_BOUND], p[off + _FOURIER_CURVE]
    cu, cv, cw = 0.5 * (u[0] + u[1]), 0.5 * (v[0] + v[1]), 0.5 * (w[0] + w[1])
    f, gx, gy, gz = fourier_eval(p, off, cu, cv, cw)
    hu, hv, hw = 0.5 * (u[1] - u[0]), 0.5 * (v[1] - v[0]), 0.5 * (w[1] - w[0])
    r = fup(math.sqrt(hu * hu + hv * hv + hw * hw))
    spread = fup(bound * r)
    if curve < math.inf:
        slack = 1e-12 * bound  # a gradient component's rounding
        near = fup(math.sqrt(gx * gx + gy * gy + gz * gz)) + 2.0 * slack
        spread = min(spread, fup(fup(near * r) + fup(0.5 * fup(curve * r) * r)))
        turn, most = fup(curve * r) + slack, fup(bound)
        gs = (
            (max(-most, fdown(gx - turn)), min(most, fup(gx + turn))),
            (max(-most, fdown(gy - turn)), min(most, fup(gy + turn))),
            (max(-most, fdown(gz - turn)), min(most, fup(gz + turn))),
        )
    else:
        g = (-fup(bound), fup(bound))
        gs = (g, g, g)
    spread = spread + 1e-12 * (abs(f) + bound)  # and rounding
    return (fdown(f - spread), fup(f + spread)), gs[0], gs[1], gs[2]


@_inline
def _spline_cells(p, off, axis, lo, hi):
    """A box's side along one axis → the fine cells where the spline's evaluator reads it: a range of cells,
    a second range where the side wraps round a period (else (−1, −1)), and whether a mirror may turn the
    derivative's sign there; (−1, …) where the side is not finite.

    The evaluator's coordinate (x − lo)·scale, rounded as it rounds, lies in
    [a, b], and is ≥ 0 where x is (x − lo ≥ 0 rounds to ≥ 0). Past the box it
    folds (fsurf.fourier.evaluate._fold): by the period, or mirrored back
    from the face it crossed. A side within a period (or a mirrored box) of
    the box is read in the cells it folds onto; a longer one anywhere.
    """
    q = p[off + _fourier.AUX + axis]
    origin, scale = p[off + _fourier.LO + axis], p[off + _fourier.SCALE + axis]
    a, b = fdown(fdown(lo - origin) * scale), fup(fup(hi - origin) * scale)
    if not (math.isfinite(a) and math.isfinite(b)):
        return -1, -1, -1, -1, True
    if lo >= origin:
        a = max(a, 0.0)
    last_cell, margin = int(q) - 1, 1e-12 * q  # margin: the fold's own rounding, near 2q or q
    if 0.0 <= a and b < q:
        return int(a), int(b), -1, -1, False
    if p[off + _fourier.MIRROR] == 0.0:  # periodic
        if -q <= a < 0.0 and b < q:
            return 0, max(0, int(b)), max(0, int(a + q - margin)), last_cell, False
        if 0.0 <= a and b < 2.0 * q:
            return min(int(a), last_cell), last_cell, 0, min(last_cell, int(b - q + margin)), False
        return 0, last_cell, -1, -1, False
    if a < -q or b > 2.0 * q:  # past a whole mirrored box
        return 0, last_cell, -1, -1, True
    first, last = max(a, 0.0), min(b, q)
    if a < 0.0:  # mirrored at the face u = 0: u ↦ −u
        last = max(last, -a + margin)
    if b > q:  # mirrored at u = q: u ↦ 2q − u
        first = min(first, 2.0 * q - b - margin)
    return max(0, int(first)), min(last_cell, int(last)), -1, -1, True


@_inline
def _ispline(p, off, u, v, w):
    """A spline term over a box: f within the hull of the coefficients of the cells the box meets, each
    ∂f/∂x_i within the hull of their differences along x_i (times the cells per world unit, either sign
    where a mirror may flip it), and f within f(centre) + Σ ∂f/∂x_i · [−h_i, h_i] where that is tighter.
    A slack of 1e-12 of the coefficients' size covers the evaluator's rounding (64 products, a few ulps)."""
    i0, i1, i2, i3, fold0 = _spline_cells(p, off, 0, u[0], u[1])
    j0, j1, j2, j3, fold1 = _spline_cells(p, off, 1, v[0], v[1])
    k0, k1, k2, k3, fold2 = _spline_cells(p, off, 2, w[0], w[1])
    if i0 < 0 or j0 < 0 or k0 < 0:
        return (-math.inf, math.inf), (-math.inf, math.inf), (-math.inf, math.inf), (-math.inf, math.inf)
    c0 = x0 = y0 = z0 = math.inf
    c1 = x1 = y1 = z1 = -math.inf
    for a0, a1 in ((i0, i1), (i2, i3)):  # where a side wraps round the period, the cells it wraps onto too
        for b0, b1 in ((j0, j1), (j2, j3)):
            for e0, e1 in ((k0, k1), (k2, k3)):
                if a0 >= 0 and b0 >= 0 and e0 >= 0:
                    h = spline_hull(p, off, a0, a1 + 3, b0, b1 + 3, e0, e1 + 3)
                    c0, c1, x0, x1 = min(c0, h[0]), max(c1, h[1]), min(x0, h[2]), max(x1, h[3])
                    y0, y1, z0, z1 = min(y0, h[4]), max(y1, h[5]), min(z0, h[6]), max(z1, h[7])
    slack = 1e-12 * max(abs(c0), abs(c1))
    gx = _spline_slope(x0, x1, p[off + _fourier.SCALE], slack, fold0)
    gy = _spline_slope(y0, y1, p[off + _fourier.SCALE + 1], slack, fold1)
    gz = _spline_slope(z0, z1, p[off + _fourier.SCALE + 2], slack, fold2)
    flo, fhi = fdown(c0 - slack), fup(c1 + slack)
    cu, cv, cw = 0.5 * (u[0] + u[1]), 0.5 * (v[0] + v[1]), 0.5 * (w[0] + w[1])
    f = spline_value(p, off, cu, cv, cw)
    hu, hv, hw = fup(max(u[1] - cu, cu - u[0])), fup(max(v[1] - cv, cv - v[0])), fup(max(w[1] - cw, cw - w[0]))
    reach = fup(fup(fup(_most(gx) * hu) + fup(_most(gy) * hv)) + fup(_most(gz) * hw))
    near = fup(reach + 2.0 * slack + 1e-12 * abs(f))  # f's rounding at the centre and at the point
    return (max(flo, fdown(f - near)), min(fhi, fup(f + near))), gx, gy, gz


@_inline
def _most(g):
    return max(abs(g[0]), abs(g[1]))


@_inline
def _spline_slope(lo, hi, scale, slack, folded):
    """A difference hull per fine cell → the derivative's bounds per world unit, both signs where folded."""
    if folded:
        lo, hi = min(lo, -hi), max(hi, -lo)
    return fdown(fdown(lo - slack) * scale), fup(fup(hi + slack) * scale)
