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
evaluated together, each Horner step carrying the derivative along.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np
import sympy
from numba import njit

from fsurf.fourier.evaluate import borrowed
from fsurf.kernels.inclusion import iadd, imul, ipow_int, point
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


@_jit(inline="always")
def ipolynomial_eval(p, off, x, y, z):
    """Intervals holding F, ∂F/∂x, ∂F/∂y, ∂F/∂z over the box x × y × z, for the table at p[off:].

    The same Horner steps in interval arithmetic (fsurf.kernels.inclusion,
    outward rounding); each coefficient is widened by an ulp, as it was
    rounded to a double from the exact one.
    """
    return _ievaluate(borrowed(p), off, x, y, z)


@_jit(inline="always")
def _istep(v, g):
    """Intervals holding v^g and g v^(g-1) over v."""
    return ipow_int(v, g), imul(point(float(g)), ipow_int(v, g - 1))


@_jit
def _ievaluate(q, off, x, y, z):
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
                    zg, dz = _istep(z, last_k - k)
                    tz = iadd(imul(tz, zg), imul(t, dz))
                    t = imul(t, zg)
                t = iadd(t, (np.nextafter(c, -np.inf), np.nextafter(c, np.inf)))
                last_k = k
            if last_k > 0:
                zg, dz = _istep(z, last_k)
                tz = iadd(imul(tz, zg), imul(t, dz))
                t = imul(t, zg)
            if last_j >= 0:
                yg, dy = _istep(y, last_j - j)
                sy = iadd(imul(sy, yg), imul(s, dy))
                s = imul(s, yg)
                sz = imul(sz, yg)
            s = iadd(s, t)
            sz = iadd(sz, tz)
            last_j = j
        if last_j > 0:
            yg, dy = _istep(y, last_j)
            sy = iadd(imul(sy, yg), imul(s, dy))
            s = imul(s, yg)
            sz = imul(sz, yg)
        if last_i >= 0:
            xg, dx = _istep(x, last_i - i)
            fx = iadd(imul(fx, xg), imul(f, dx))
            f = imul(f, xg)
            fy = imul(fy, xg)
            fz = imul(fz, xg)
        f = iadd(f, s)
        fy = iadd(fy, sy)
        fz = iadd(fz, sz)
        last_i = i
    if last_i > 0:
        xg, dx = _istep(x, last_i)
        fx = iadd(imul(fx, xg), imul(f, dx))
        f = imul(f, xg)
        fy = imul(fy, xg)
        fz = imul(fz, xg)
    return f, fx, fy, fz


# ---- along a ray: the polynomial solver's coefficients ---------------------------------------


@_jit(inline="always")
def along_eval(p, off, bx, by, bz, dx, dy, dz, c):
    """c[e] = the coefficient of s^e in F(b + s D) for the table at p[off:]; returns the sum of |terms|.

    What fsurf.kernels.polynomial generates per equation, read from the
    table instead: the same products in the same grouping (z^k summed per
    x^i y^j, times x^i y^j), so the same rounding bound holds
    (PolynomialSurface.rounding), and a new polynomial compiles nothing.
    """
    return _along(borrowed(p), off, bx, by, bz, dx, dy, dz, c)


@_jit(inline="always")
def _ray_powers(b, d, top):
    """powers[i, k] = the coefficient of s^k in (b + s d)^i, for i ≤ top."""
    powers = np.zeros((top + 1, top + 1))
    powers[0, 0] = 1.0
    for i in range(1, top + 1):
        for k in range(i + 1):
            value = b * powers[i - 1, k] if k < i else 0.0
            if k > 0:
                value += d * powers[i - 1, k - 1]
            powers[i, k] = value
    return powers


@_jit
def _along(q, off, bx, by, bz, dx, dy, dz, c):
    top = c.shape[0] - 1  # the degree: no exponent is above it
    px, py, pz = _ray_powers(bx, dx, top), _ray_powers(by, dy, top), _ray_powers(bz, dz, top)
    sizes = np.empty((3, top + 1))  # (|b| + |d|)^i per axis: what each factor's size is measured by
    for axis, a in enumerate((abs(bx) + abs(dx), abs(by) + abs(dy), abs(bz) + abs(dz))):
        sizes[axis, 0] = 1.0
        for i in range(1, top + 1):
            sizes[axis, i] = sizes[axis, i - 1] * a
    c[:] = 0.0
    qz = np.empty(top + 1)  # Σ_k a z(s)^k for one x^i y^j
    w = np.empty(top + 1)  # x(s)^i y(s)^j
    size = 0.0
    pos = off + 1
    for _ in range(int(q[off])):
        i, groups = int(q[pos]), int(q[pos + 1])
        pos += 2
        for _ in range(groups):
            j, count = int(q[pos]), int(q[pos + 1])
            pos += 2
            deepest = int(q[pos])  # the terms' exponents of z descend
            qz[: deepest + 1] = 0.0
            scale = sizes[0, i] * sizes[1, j]
            for _ in range(count):
                k, a = int(q[pos]), q[pos + 1]
                pos += 2
                for e in range(k + 1):
                    qz[e] += a * pz[k, e]
                size += abs(a) * scale * sizes[2, k]
            for u in range(i + j + 1):
                s = 0.0
                for t in range(max(0, u - j), min(i, u) + 1):
                    s += px[i, t] * py[j, u - t]
                w[u] = s
            for u in range(i + j + 1):
                for v in range(deepest + 1):
                    c[u + v] += w[u] * qz[v]
    return size
