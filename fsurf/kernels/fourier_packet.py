"""A fourier block in `p` → (f, ∂f/∂x, ∂f/∂y, ∂f/∂z) at every point of a packet: the packet kernels' evaluator.

fsurf.fourier.evaluate evaluates one point per call; its direct sums are
loops over terms around a few values, which LLVM cannot vectorise, and its
per-axis exponentials start from libm's sin and cos. Here the loops are the
other way round: over terms outside, over the packet's points inside, with
unit-stride structure-of-arrays rows, so every inner loop is straight-line
arithmetic that the loop vectoriser takes (2 lanes with SSE2, 4 with AVX2,
fused multiply-adds where the machine has them). The per-axis e^{iθ} come
from fsurf.kernels.vecmath's sincos (one reduction for the pair, within 1
ulp), libm's for the rare point outside its range (NaN, inf, huge).

The series is real, so its coefficients come in conjugate pairs C₋ₖ = C̄ₖ:
the dense block holds only the half with k_z ≥ 0, the k_z > 0 terms doubled
(fsurf.fourier.series), and only the real part of the nested sum is formed
(f = Re Σ_a e_a Σ_b e_b Σ_c C_abc e_c, ∂f/∂x = −Im Σ k_a (…)): each pair is
summed once. The separable nesting is kept: for each (a, b) the sum over c
is taken four terms at a time in registers and multiplied by e_a e_b at
once, so the loop over the points updates only f and ∇f. Rows are indexed
through slices with the loop's own index: an index such as `start + i`
makes numba test for negative indices, which turns the loads into gathers
and keeps LLVM from vectorising (6-10× slower here). The sparse block
(kept terms) is one product of three table rows per term. Splines (a
4 × 4 × 4 gather per point, 4-wide vectors already in
fsurf.fourier.evaluate) are evaluated point by point, inlined.

All scratch space is one allocation per call. The results equal
fsurf.fourier.evaluate's to the rounding of a differently ordered sum
(tests/kernels/test_packet.py holds them to 1e-12 of the field's scale).
"""

from __future__ import annotations

import functools
import hashlib
import math
from pathlib import Path

import numpy as np
from numba import njit

from fsurf.fourier.evaluate import AUX, COUNT, DENSE, HEADER, LO, MODE, SCALE, SHAPE, SPARSE, fourier_eval
from fsurf.kernels import vecmath as vm

_jit = functools.partial(njit, nogil=True, error_model="numpy", fastmath={"contract"})

SOURCE_HASH = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]  # in packet kernels' headers


@_jit(inline="always")
def _axis(p, off, axis, coords, m, table, start, n, work):
    """table[start + (2j)·n + i], table[start + (2j+1)·n + i] = cos, sin of (k0 + j)·θ_i, θ_i the point's angle.

    e^{ikθ} is (e^{iθ})^|k|, conjugated for k < 0, by repeated multiplication
    as fsurf.fourier.evaluate._powers does; the rows are written as k passes them. `work`: 4n floats of scratch.
    """
    k0 = p[off + AUX + axis]
    lo, scale = p[off + LO + axis], p[off + SCALE + axis]
    c1, s1, er, ei = work[:n], work[n : 2 * n], work[2 * n : 3 * n], work[3 * n : 4 * n]
    outside = 0
    for i in range(n):
        theta = (coords[i] - lo) * scale
        s1[i], c1[i] = vm.sincos(theta)
        outside += 0 if vm.trig_in_range(theta) else 1
    if outside:  # rare: NaN, inf or a huge angle, as libm gives them
        for i in range(n):
            theta = (coords[i] - lo) * scale
            if not vm.trig_in_range(theta):
                s1[i], c1[i] = math.sin(theta), math.cos(theta)
    for i in range(n):
        er[i], ei[i] = 1.0, 0.0
    for k in range(int(max(-k0, k0 + m - 1)) + 1):
        if k0 <= k < k0 + m:
            cr, ci = _row(table, start + 2 * int(k - k0) * n, 0, n), _row(table, start + 2 * int(k - k0) * n, 1, n)
            for i in range(n):
                cr[i] = er[i]
                ci[i] = ei[i]
        if k > 0 and k0 <= -k < k0 + m:
            cr, ci = _row(table, start + 2 * int(-k - k0) * n, 0, n), _row(table, start + 2 * int(-k - k0) * n, 1, n)
            for i in range(n):
                cr[i] = er[i]
                ci[i] = -ei[i]
        for i in range(n):
            r, s = er[i], ei[i]
            er[i] = r * c1[i] - s * s1[i]
            ei[i] = r * s1[i] + s * c1[i]


@_jit(inline="always")
def _row(scratch, start, r, n):
    return scratch[start + r * n : start + (r + 1) * n]


@_jit(inline="always")
def _coefficient(p, t, c, mz, za, n):
    """(re, im, k offset, table row) of the c-th term of a z row; beyond the row's end, a zero term on row 0."""
    if c < mz:
        return p[t + 2 * c], p[t + 2 * c + 1], float(c), za + 2 * c * n
    return 0.0, 0.0, 0.0, za


@_jit(inline="always")
def _four_terms(p, t, c0, mz, za, n, kz0, table, ar, ai, br, bi, ka, kb, f, fx, fy, fz):
    """Terms c0 … c0+3 of the z row at p[t:], times e_a e_b, added to f and ∇f at every point."""
    c0r, c0i, k0, r0 = _coefficient(p, t, c0, mz, za, n)
    c1r, c1i, k1, r1 = _coefficient(p, t, c0 + 1, mz, za, n)
    c2r, c2i, k2, r2 = _coefficient(p, t, c0 + 2, mz, za, n)
    c3r, c3i, k3, r3 = _coefficient(p, t, c0 + 3, mz, za, n)
    k0, k1, k2, k3 = k0 + kz0, k1 + kz0, k2 + kz0, k3 + kz0
    z0r, z0i, z1r, z1i = _row(table, r0, 0, n), _row(table, r0, 1, n), _row(table, r1, 0, n), _row(table, r1, 1, n)
    z2r, z2i, z3r, z3i = _row(table, r2, 0, n), _row(table, r2, 1, n), _row(table, r3, 0, n), _row(table, r3, 1, n)
    for i in range(n):  # plain [i] on row slices: affine loads, no negative-index wraparound, so it vectorises
        e0r, e0i = z0r[i], z0i[i]
        e1r, e1i = z1r[i], z1i[i]
        e2r, e2i = z2r[i], z2i[i]
        e3r, e3i = z3r[i], z3i[i]
        t0r, t0i = c0r * e0r - c0i * e0i, c0r * e0i + c0i * e0r
        t1r, t1i = c1r * e1r - c1i * e1i, c1r * e1i + c1i * e1r
        t2r, t2i = c2r * e2r - c2i * e2i, c2r * e2i + c2i * e2r
        t3r, t3i = c3r * e3r - c3i * e3i, c3r * e3i + c3i * e3r
        sr = (t0r + t1r) + (t2r + t3r)
        si = (t0i + t1i) + (t2i + t3i)
        kr = (k0 * t0r + k1 * t1r) + (k2 * t2r + k3 * t3r)
        ki = (k0 * t0i + k1 * t1i) + (k2 * t2i + k3 * t3i)
        _add(ar[i], ai[i], br[i], bi[i], sr, si, kr, ki, ka, kb, f, fx, fy, fz, i)


@_jit(inline="always")
def _three_terms(p, t, c0, mz, za, n, kz0, table, ar, ai, br, bi, ka, kb, f, fx, fy, fz):
    """Terms c0 … c0+2 of the z row at p[t:] (past its end, zero terms), as `_four_terms`."""
    c0r, c0i, k0, r0 = _coefficient(p, t, c0, mz, za, n)
    c1r, c1i, k1, r1 = _coefficient(p, t, c0 + 1, mz, za, n)
    c2r, c2i, k2, r2 = _coefficient(p, t, c0 + 2, mz, za, n)
    k0, k1, k2 = k0 + kz0, k1 + kz0, k2 + kz0
    z0r, z0i, z1r, z1i = _row(table, r0, 0, n), _row(table, r0, 1, n), _row(table, r1, 0, n), _row(table, r1, 1, n)
    z2r, z2i = _row(table, r2, 0, n), _row(table, r2, 1, n)
    for i in range(n):
        e0r, e0i = z0r[i], z0i[i]
        e1r, e1i = z1r[i], z1i[i]
        e2r, e2i = z2r[i], z2i[i]
        t0r, t0i = c0r * e0r - c0i * e0i, c0r * e0i + c0i * e0r
        t1r, t1i = c1r * e1r - c1i * e1i, c1r * e1i + c1i * e1r
        t2r, t2i = c2r * e2r - c2i * e2i, c2r * e2i + c2i * e2r
        sr = (t0r + t1r) + t2r
        si = (t0i + t1i) + t2i
        kr = (k0 * t0r + k1 * t1r) + k2 * t2r
        ki = (k0 * t0i + k1 * t1i) + k2 * t2i
        _add(ar[i], ai[i], br[i], bi[i], sr, si, kr, ki, ka, kb, f, fx, fy, fz, i)


@_jit(inline="always")
def _add(xr, xi, yr, yi, sr, si, kr, ki, ka, kb, f, fx, fy, fz, i):
    """e_a e_b (Σ_c C e_c) into f, ∂x, ∂y at point i, and e_a e_b (Σ_c k_c C e_c) into ∂z."""
    wr, wi = xr * yr - xi * yi, xr * yi + xi * yr  # e_a e_b
    ur, ui = wr * sr - wi * si, wr * si + wi * sr  # e_a e_b Σ_c C e_c
    f[i] += ur
    fx[i] += ka * ui
    fy[i] += kb * ui
    fz[i] += wr * ki + wi * kr


@_jit
def _dense(p, off, xs, ys, zs, f, fx, fy, fz):
    """The Hermitian half, nested: Σ_a e_a Σ_b e_b Σ_c C_abc e_c, vectorised over the points.

    For each (a, b) the sum over c is taken four terms at a time in
    registers, the row's last one to three terms as three (padded with zero
    terms: a 5-wide series' Hermitian half has z rows of 3), and multiplied
    by e_a e_b at once, so the loop over the points reads table rows and
    updates f, ∂x, ∂y and ∂z, nothing else.
    """
    n = xs.size
    mx, my, mz = int(p[off + SHAPE]), int(p[off + SHAPE + 1]), int(p[off + SHAPE + 2])
    kx0, ky0, kz0 = p[off + AUX], p[off + AUX + 1], p[off + AUX + 2]
    ya, za = 2 * mx * n, 2 * (mx + my) * n
    table = np.empty(2 * (mx + my + mz) * n + 4 * n)
    work = table[2 * (mx + my + mz) * n :]
    _axis(p, off, 0, xs, mx, table, 0, n, work)
    _axis(p, off, 1, ys, my, table, ya, n, work)
    _axis(p, off, 2, zs, mz, table, za, n, work)
    for i in range(n):
        f[i] = fx[i] = fy[i] = fz[i] = 0.0
    t = off + HEADER
    for a in range(mx):
        ka = kx0 + a
        ar, ai = _row(table, 2 * a * n, 0, n), _row(table, 2 * a * n, 1, n)
        for b in range(my):
            kb = ky0 + b
            br, bi = _row(table, ya + 2 * b * n, 0, n), _row(table, ya + 2 * b * n, 1, n)
            full = mz - mz % 4
            for c0 in range(0, full, 4):
                _four_terms(p, t, c0, mz, za, n, kz0, table, ar, ai, br, bi, ka, kb, f, fx, fy, fz)
            if full < mz:  # the row's last 1-3 terms, as three (a zero term pads): the Hermitian half's z rows
                _three_terms(p, t, full, mz, za, n, kz0, table, ar, ai, br, bi, ka, kb, f, fx, fy, fz)
            t += 2 * mz
    sx, sy, sz = -p[off + SCALE], -p[off + SCALE + 1], -p[off + SCALE + 2]
    for i in range(n):
        fx[i] *= sx
        fy[i] *= sy
        fz[i] *= sz


@_jit
def _sparse(p, off, xs, ys, zs, f, fx, fy, fz):
    """The kept terms, each a product of three table rows and its coefficient, over the points."""
    n = xs.size
    mx, my, mz = int(p[off + SHAPE]), int(p[off + SHAPE + 1]), int(p[off + SHAPE + 2])
    kx0, ky0, kz0 = p[off + AUX], p[off + AUX + 1], p[off + AUX + 2]
    ya, za = 2 * mx * n, 2 * (mx + my) * n
    scratch = np.empty(2 * (mx + my + mz) * n + 4 * n)
    work = scratch[2 * (mx + my + mz) * n : 2 * (mx + my + mz) * n + 4 * n]  # the accumulators' space, used first
    _axis(p, off, 0, xs, mx, scratch, 0, n, work)
    _axis(p, off, 1, ys, my, scratch, ya, n, work)
    _axis(p, off, 2, zs, mz, scratch, za, n, work)
    for i in range(n):
        f[i] = fx[i] = fy[i] = fz[i] = 0.0
    t = off + HEADER
    for _ in range(int(p[off + COUNT])):
        a, b, c = int(p[t]), int(p[t + 1]), int(p[t + 2])
        cr, ci = p[t + 3], p[t + 4]
        ka, kb, kc = kx0 + a, ky0 + b, kz0 + c
        ra, rb, rc = 2 * a * n, ya + 2 * b * n, za + 2 * c * n
        ar, ai, br, bi = (
            _row(scratch, ra, 0, n),
            _row(scratch, ra, 1, n),
            _row(scratch, rb, 0, n),
            _row(scratch, rb, 1, n),
        )
        zr_, zi_ = _row(scratch, rc, 0, n), _row(scratch, rc, 1, n)
        for i in range(n):
            xr, xi = ar[i], ai[i]
            yr, yi = br[i], bi[i]
            zr, zi = zr_[i], zi_[i]
            ur, ui = cr * xr - ci * xi, cr * xi + ci * xr
            ur, ui = ur * yr - ui * yi, ur * yi + ui * yr
            tr, ti = ur * zr - ui * zi, ur * zi + ui * zr
            f[i] += tr
            fx[i] -= ka * ti
            fy[i] -= kb * ti
            fz[i] -= kc * ti
        t += 5
    sx, sy, sz = p[off + SCALE], p[off + SCALE + 1], p[off + SCALE + 2]
    for i in range(n):
        fx[i] *= sx
        fy[i] *= sy
        fz[i] *= sz


@_jit
def fourier_packet(p, off, xs, ys, zs):
    """(f, ∂f/∂x, ∂f/∂y, ∂f/∂z) of the block at p[off:] at every point of a packet, as four new arrays."""
    n = xs.size
    out = np.empty(4 * n)
    f, fx, fy, fz = out[:n], out[n : 2 * n], out[2 * n : 3 * n], out[3 * n :]
    mode = p[off + MODE]
    if mode == DENSE:
        _dense(p, off, xs, ys, zs, f, fx, fy, fz)
    elif mode == SPARSE:
        _sparse(p, off, xs, ys, zs, f, fx, fy, fz)
    else:  # the spline: a gather per point, 4-wide already
        for i in range(n):
            f[i], fx[i], fy[i], fz[i] = fourier_eval(p, off, xs[i], ys[i], zs[i])
    return f, fx, fy, fz
