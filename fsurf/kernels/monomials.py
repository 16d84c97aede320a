"""A long polynomial as data: its monomials in `p`, evaluated by one compiled routine, so it never recompiles.

A pasted polynomial of hundreds of terms (an expanded degree-12 surface)
would be hundreds of lines of generated code, and numba types every
operation of it: ten seconds and more of compiling for each new equation.
Here its monomials are a table in the kernel's runtime array `p`, read by
`polynomial_eval` (and `ipolynomial_eval`, its interval bounds), and the
generated kernel is the same few lines for every such polynomial: compiled
once per machine, then loaded from numba's cache, like the fourier evaluator.

The table nests the monomials for Horner's rule in x, then y, then z, every
exponent descending: [groups in x, then per group: i, groups in y, then per
group: j, terms in z, then per term: k, coefficient]. F and its gradient are
evaluated together, each Horner step carrying the derivative along; the
interval evaluator takes each power of x, y, z once per box, not once per
step. Along a ray (the polynomial solver's coefficients) the same Horner
steps run on polynomials in s, which keeps the rounding error to a few ulps
a degree, however many monomials there are: measured against that bound,
rays of a 300-monomial degree-12 polynomial that fell back to marching
(8% of a 512² image, most of its time) are all solved.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np
import sympy
from numba import njit

from fsurf.fourier.evaluate import borrowed
from fsurf.kernels.inclusion import fdown, fup, imul, ipow_int, point
from fsurf.symbols import COORDINATES

# kernels that call the evaluators carry this hash in their source, which names their cache file
SOURCE_HASH = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]

_jit = functools.partial(njit, nogil=True, error_model="numpy")


def table(terms) -> np.ndarray:
    """The block for monomials ((i, j, k), coefficient) with numeric coefficients: what the evaluators read."""
    nested: dict[int, dict[int, list[tuple[int, float]]]] = {}
    for (i, j, k), c in terms:
        value = float(c)
        if value != 0.0:
            nested.setdefault(int(i), {}).setdefault(int(j), []).append((int(k), value))
    out = [float(len(nested))]
    for i in sorted(nested, reverse=True):
        out += [float(i), float(len(nested[i]))]
        for j in sorted(nested[i], reverse=True):
            ks = sorted(nested[i][j], reverse=True)
            out += [float(j), float(len(ks))]
            for k, c in ks:
                out += [float(k), c]
    return np.array(out, dtype=np.float64)


@functools.lru_cache(maxsize=64)
def terms_of(expr: sympy.Expr) -> tuple | None:
    """An expanded polynomial's monomials ((i, j, k), coefficient), sorted, read off its terms; None for any other F.

    sympy.Poly would expand F again first, which takes about a second for a
    few hundred terms; an expanded sum's terms already are its monomials.
    Coefficients may hold parameters.
    """
    axes = {c: a for a, c in enumerate(COORDINATES)}
    out: dict[tuple[int, int, int], sympy.Expr] = {}
    for term in sympy.Add.make_args(expr):
        exponents, coefficient = [0, 0, 0], []
        for factor in sympy.Mul.make_args(term):
            base, n = (factor.base, factor.exp) if factor.is_Pow else (factor, sympy.Integer(1))
            if base in axes and n.is_Integer and n > 0:
                exponents[axes[base]] += int(n)
            elif factor.free_symbols & set(COORDINATES):
                return None
            else:
                coefficient.append(factor)
        key = tuple(exponents)
        out[key] = out.get(key, sympy.Integer(0)) + sympy.Mul(*coefficient)
    return tuple(sorted((e, c) for e, c in out.items() if c != 0))


def numeric_terms(expr: sympy.Expr) -> tuple | None:
    """F's monomials ((i, j, k), coefficient) when F is an expanded polynomial of numeric coefficients, else None."""
    terms = terms_of(expr)
    return terms if terms is not None and all(c.is_Number for _, c in terms) else None


# ---- the point evaluator ---------------------------------------------------------------


@_jit(inline="always")
def polynomial_eval(p, off, x, y, z):
    """(F, ∂F/∂x, ∂F/∂y, ∂F/∂z) of the table at p[off:], inlined into the generated kernel."""
    return _evaluate(borrowed(p), off, x, y, z)  # borrowed: no reference counting of p per evaluation


@_jit(inline="always")
def _step(v, g):
    """(v^g, g v^(g-1)) for a whole g ≥ 1: one Horner step across g missing powers."""
    if g == 1:
        return v, 1.0
    below = v
    for _ in range(g - 2):
        below *= v
    return below * v, g * below


@_jit
def _evaluate(q, off, x, y, z):
    pos = off + 1
    f = fx = fy = fz = 0.0
    last_i = -1
    for _ in range(int(q[off])):
        i, groups = int(q[pos]), int(q[pos + 1])
        pos += 2
        s = sy = sz = 0.0  # Σ_j y^j Q_ij(z) and its derivatives, by Horner's rule in y
        last_j = -1
        for _ in range(groups):
            j, count = int(q[pos]), int(q[pos + 1])
            pos += 2
            t = tz = 0.0  # Q_ij(z) = Σ_k c z^k and its derivative, by Horner's rule in z
            last_k = -1
            for _ in range(count):
                k, c = int(q[pos]), q[pos + 1]
                pos += 2
                if last_k >= 0:
                    zg, dz = _step(z, last_k - k)
                    tz = tz * zg + t * dz
                    t *= zg
                t += c
                last_k = k
            if last_k > 0:
                zg, dz = _step(z, last_k)
                tz = tz * zg + t * dz
                t *= zg
            if last_j >= 0:
                yg, dy = _step(y, last_j - j)
                sy = sy * yg + s * dy
                s *= yg
                sz *= yg
            s += t
            sz += tz
            last_j = j
        if last_j > 0:
            yg, dy = _step(y, last_j)
            sy = sy * yg + s * dy
            s *= yg
            sz *= yg
        if last_i >= 0:
            xg, dx = _step(x, last_i - i)
            fx = fx * xg + f * dx
            f *= xg
            fy *= xg
            fz *= xg
        f += s
        fy += sy
        fz += sz
        last_i = i
    if last_i > 0:
        xg, dx = _step(x, last_i)
        fx = fx * xg + f * dx
        f *= xg
        fy *= xg
        fz *= xg
    return f, fx, fy, fz


# ---- the interval evaluator ----------------------------------------------------------------

# fsurf.kernels.inclusion's outward rounding by arithmetic, inlined at numba's level here (the table
# evaluator's loops are typed once per call site anyway), where the generated kernels let LLVM inline it
below = _jit(inline="always")(fdown.py_func)
above = _jit(inline="always")(fup.py_func)


@_jit(inline="always")
def _times(u, v):
    """u v, with 0 × inf as 0 (a zero factor bounds the product at zero), as fsurf.kernels.inclusion's."""
    if u == 0.0 or v == 0.0:
        return 0.0
    return u * v


@_jit(inline="always")
def _add(a, b):
    """fsurf.kernels.inclusion.iadd, rounded outward by `below`/`above`."""
    return below(a[0] + b[0]), above(a[1] + b[1])


@_jit(inline="always")
def _mul(a, b):
    """fsurf.kernels.inclusion.imul, rounded outward by `below`/`above`."""
    p1, p2 = _times(a[0], b[0]), _times(a[0], b[1])
    p3, p4 = _times(a[1], b[0]), _times(a[1], b[1])
    return below(min(p1, p2, p3, p4)), above(max(p1, p2, p3, p4))


@_jit(inline="always")
def ipolynomial_eval(p, off, x, y, z):
    """Intervals holding F, ∂F/∂x, ∂F/∂y, ∂F/∂z over the box x × y × z, for the table at p[off:].

    The same Horner steps in interval arithmetic, rounded outward (`below`,
    `above`: a libm nextafter per bound was most of the time, 140 µs of a
    1,000-monomial box against 30 µs); each coefficient is widened too, as
    it was rounded to a double from the exact one.
    """
    return _ievaluate(borrowed(p), off, x, y, z)


@_jit(inline="always")
def _istep(v, g):
    """Intervals holding v^g and g v^(g-1) over v."""
    return ipow_int(v, g), imul(point(float(g)), ipow_int(v, g - 1))


@_jit
def _tops(q, off):
    """The largest exponent of x, of y and of z in the table at q[off:]."""
    pos = off + 1
    ti = tj = tk = 0
    for _ in range(int(q[off])):
        ti = max(ti, int(q[pos]))
        groups = int(q[pos + 1])
        pos += 2
        for _ in range(groups):
            tj = max(tj, int(q[pos]))
            count = int(q[pos + 1])
            pos += 2
            if count:
                tk = max(tk, int(q[pos]))  # the first is the largest: exponents descend
            pos += 2 * count
    return ti, tj, tk


@_jit
def _isteps(v, top):
    """steps[g] = (_istep(v, g) as four numbers) for g = 1 … top: each Horner step's powers, computed once."""
    steps = np.empty((top + 1, 4))
    for g in range(1, top + 1):
        power, slope = _istep(v, g)
        steps[g, 0], steps[g, 1], steps[g, 2], steps[g, 3] = power[0], power[1], slope[0], slope[1]
    return steps


@_jit
def _ievaluate(q, off, x, y, z):
    """The Horner steps of `_evaluate` in intervals; each x^g, y^g, z^g (and g v^(g-1)) computed once, not per step."""
    ti, tj, tk = _tops(q, off)
    xs, ys, zs = _isteps(x, ti), _isteps(y, tj), _isteps(z, tk)
    zero = (0.0, 0.0)
    pos = off + 1
    f = fx = fy = fz = zero
    last_i = -1
    for _ in range(int(q[off])):
        i, groups = int(q[pos]), int(q[pos + 1])
        pos += 2
        s = sy = sz = zero
        last_j = -1
        for _ in range(groups):
            j, count = int(q[pos]), int(q[pos + 1])
            pos += 2
            t = tz = zero
            last_k = -1
            for _ in range(count):
                k, c = int(q[pos]), q[pos + 1]
                pos += 2
                if last_k >= 0:
                    g = last_k - k
                    zg, dz = (zs[g, 0], zs[g, 1]), (zs[g, 2], zs[g, 3])
                    tz = _add(_mul(tz, zg), _mul(t, dz))
                    t = _mul(t, zg)
                t = _add(t, (below(c), above(c)))
                last_k = k
            if last_k > 0:
                g = last_k
                zg, dz = (zs[g, 0], zs[g, 1]), (zs[g, 2], zs[g, 3])
                tz = _add(_mul(tz, zg), _mul(t, dz))
                t = _mul(t, zg)
            if last_j >= 0:
                g = last_j - j
                yg, dy = (ys[g, 0], ys[g, 1]), (ys[g, 2], ys[g, 3])
                sy = _add(_mul(sy, yg), _mul(s, dy))
                s = _mul(s, yg)
                sz = _mul(sz, yg)
            s = _add(s, t)
            sz = _add(sz, tz)
            last_j = j
        if last_j > 0:
            g = last_j
            yg, dy = (ys[g, 0], ys[g, 1]), (ys[g, 2], ys[g, 3])
            sy = _add(_mul(sy, yg), _mul(s, dy))
            s = _mul(s, yg)
            sz = _mul(sz, yg)
        if last_i >= 0:
            g = last_i - i
            xg, dx = (xs[g, 0], xs[g, 1]), (xs[g, 2], xs[g, 3])
            fx = _add(_mul(fx, xg), _mul(f, dx))
            f = _mul(f, xg)
            fy = _mul(fy, xg)
            fz = _mul(fz, xg)
        f = _add(f, s)
        fy = _add(fy, sy)
        fz = _add(fz, sz)
        last_i = i
    if last_i > 0:
        g = last_i
        xg, dx = (xs[g, 0], xs[g, 1]), (xs[g, 2], xs[g, 3])
        fx = _add(_mul(fx, xg), _mul(f, dx))
        f = _mul(f, xg)
        fy = _mul(fy, xg)
        fz = _mul(fz, xg)
    return f, fx, fy, fz


@_jit(inline="always")
def ipolynomial_value(p, off, x, y, z):
    """An interval holding F over the box x × y × z, for the table at p[off:]: `ipolynomial_eval`'s F alone.

    The certified marcher's `value` kernel culls boxes by F's bounds only;
    carrying the gradient along would cost it three times as much.
    """
    return _ivalue(borrowed(p), off, x, y, z)


@_jit
def _ivalue(q, off, x, y, z):
    """The F part of `_ievaluate`'s Horner steps: the same operations, so the same bounds of F, bit for bit."""
    ti, tj, tk = _tops(q, off)
    xs, ys, zs = _isteps(x, ti), _isteps(y, tj), _isteps(z, tk)
    zero = (0.0, 0.0)
    pos = off + 1
    f = zero
    last_i = -1
    for _ in range(int(q[off])):
        i, groups = int(q[pos]), int(q[pos + 1])
        pos += 2
        s = zero
        last_j = -1
        for _ in range(groups):
            j, count = int(q[pos]), int(q[pos + 1])
            pos += 2
            t = zero
            last_k = -1
            for _ in range(count):
                k, c = int(q[pos]), q[pos + 1]
                pos += 2
                if last_k >= 0:
                    g = last_k - k
                    t = _mul(t, (zs[g, 0], zs[g, 1]))
                t = _add(t, (below(c), above(c)))
                last_k = k
            if last_k > 0:
                t = _mul(t, (zs[last_k, 0], zs[last_k, 1]))
            if last_j >= 0:
                g = last_j - j
                s = _mul(s, (ys[g, 0], ys[g, 1]))
            s = _add(s, t)
            last_j = j
        if last_j > 0:
            s = _mul(s, (ys[last_j, 0], ys[last_j, 1]))
        if last_i >= 0:
            g = last_i - i
            f = _mul(f, (xs[g, 0], xs[g, 1]))
        f = _add(f, s)
        last_i = i
    if last_i > 0:
        f = _mul(f, (xs[last_i, 0], xs[last_i, 1]))
    return f


# ---- along a ray: the polynomial solver's coefficients ---------------------------------------


@_jit(inline="always")
def along_eval(p, off, bx, by, bz, dx, dy, dz, c):
    """c[e] = the coefficient of s^e in F(b + s D) for the table at p[off:]; returns the sum of |terms|.

    Horner's rule of `_evaluate` with polynomials in s for numbers: x(s) =
    bx + s dx (likewise y, z), and each step multiplies by one of them. A
    term's path to c passes through at most 3 roundings a degree (a product
    and a sum per coefficient of each multiplication, one addition), so the
    error of every coefficient is within ROUNDING * (3 degree + 6) of the sum
    of |terms| returned (`along_chain`; tests/kernels/test_monomials.py checks
    it against exact arithmetic). The generated kernel's bound, which counts
    every monomial, is hundreds of times wider for a few hundred terms.
    """
    return _along(borrowed(p), off, bx, by, bz, dx, dy, dz, c)


def along_chain(degree: int) -> int:
    """The roundings on any term's way into `along_eval`'s coefficients, for PolynomialSurface.rounding."""
    return 3 * degree + 6


@_jit(inline="always")
def _times_linear(poly, degree, b, d, times):
    """poly (of `degree`) times (b + s d)^times, in place; returns the new degree."""
    for _ in range(times):
        poly[degree + 1] = d * poly[degree]
        for e in range(degree, 0, -1):
            poly[e] = b * poly[e] + d * poly[e - 1]
        poly[0] = b * poly[0]
        degree += 1
    return degree


@_jit(inline="always")
def _pow_int(v, g):
    out = 1.0
    for _ in range(g):
        out *= v
    return out


@_jit
def _along(q, off, bx, by, bz, dx, dy, dz, c):
    top = c.shape[0] - 1  # the degree: no exponent is above it
    ax, ay, az = abs(bx) + abs(dx), abs(by) + abs(dy), abs(bz) + abs(dz)  # what each factor's size is measured by
    f = np.zeros(top + 2)  # Σ_i x(s)^i S_i(s), by Horner's rule in x
    s_ = np.zeros(top + 2)  # S_i(s) = Σ_j y(s)^j T_ij(s), by Horner's rule in y
    t = np.zeros(top + 2)  # T_ij(s) = Σ_k c z(s)^k, by Horner's rule in z
    df = -1  # their degrees (-1: zero)
    size = 0.0  # the same sums over |c|, |x|, |y|, |z| bounds: the sum of |terms|
    pos = off + 1
    last_i = -1
    for _ in range(int(q[off])):
        i, groups = int(q[pos]), int(q[pos + 1])
        pos += 2
        ds = -1
        size_s = 0.0
        last_j = -1
        for _ in range(groups):
            j, count = int(q[pos]), int(q[pos + 1])
            pos += 2
            dt = -1
            size_t = 0.0
            last_k = -1
            for _ in range(count):
                k, a = int(q[pos]), q[pos + 1]
                pos += 2
                if last_k >= 0 and dt >= 0:
                    dt = _times_linear(t, dt, bz, dz, last_k - k)
                    size_t *= _pow_int(az, last_k - k)
                if dt < 0:
                    t[0] = a
                    dt = 0
                else:
                    t[0] += a
                size_t += abs(a)
                last_k = k
            if last_k > 0:
                dt = _times_linear(t, dt, bz, dz, last_k)
                size_t *= _pow_int(az, last_k)
            if last_j >= 0 and ds >= 0:
                ds = _times_linear(s_, ds, by, dy, last_j - j)
                size_s *= _pow_int(ay, last_j - j)
            for e in range(dt + 1):
                s_[e] = t[e] if e > ds else s_[e] + t[e]
            ds = max(ds, dt)
            size_s += size_t
            last_j = j
        if last_j > 0:
            ds = _times_linear(s_, ds, by, dy, last_j)
            size_s *= _pow_int(ay, last_j)
        if last_i >= 0 and df >= 0:
            df = _times_linear(f, df, bx, dx, last_i - i)
            size *= _pow_int(ax, last_i - i)
        for e in range(ds + 1):
            f[e] = s_[e] if e > df else f[e] + s_[e]
        df = max(df, ds)
        size += size_s
        last_i = i
    if last_i > 0:
        df = _times_linear(f, df, bx, dx, last_i)
        size *= _pow_int(ax, last_i)
    for e in range(top + 1):
        c[e] = f[e] if e <= df else 0.0
    return size
