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
summed once. The separable nesting is kept: the innermost sum over c is the
only one with a product per term; the sums over b and a multiply once per
row. The sparse block (kept terms) is one product of three table entries
per term. Splines (a 4 × 4 × 4 gather per point, already 4-wide vectors in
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

from fsurf.fourier.evaluate import _AUX, _COUNT, _LO, _MODE, _SCALE, _SHAPE, DENSE, HEADER, SPARSE, fourier_eval
from fsurf.kernels import vecmath as vm

_jit = functools.partial(njit, nogil=True, error_model="numpy", fastmath={"contract"})

SOURCE_HASH = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]  # in packet kernels' headers


@_jit(inline="always")
def _axis(p, off, axis, coords, m, table, start, n, work):
    """table[start + (2j)·n + i], table[start + (2j+1)·n + i] = cos, sin of (k0 + j)·θ_i, θ_i the point's angle.

    e^{ikθ} is (e^{iθ})^|k|, conjugated for k < 0, by repeated multiplication
    as fsurf.fourier.evaluate._powers does; the rows are written as k passes them. `work`: 4n floats of scratch.
    """
    k0 = p[off + _AUX + axis]
    lo, scale = p[off + _LO + axis], p[off + _SCALE + axis]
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
            row = start + 2 * int(k - k0) * n
            for i in range(n):
                table[row + i] = er[i]
                table[row + n + i] = ei[i]
        if k > 0 and k0 <= -k < k0 + m:
            row = start + 2 * int(-k - k0) * n
            for i in range(n):
                table[row + i] = er[i]
                table[row + n + i] = -ei[i]
        for i in range(n):
            r, s = er[i], ei[i]
            er[i] = r * c1[i] - s * s1[i]
            ei[i] = r * s1[i] + s * c1[i]


@_jit(inline="always")
def _row(scratch, start, r, n):
    return scratch[start + r * n : start + (r + 1) * n]


@_jit
def _dense(p, off, xs, ys, zs, f, fx, fy, fz):
    """The Hermitian half, nested: Σ_c over the points for each (a, b), then each b row, then each a row."""
    n = xs.size
    mx, my, mz = int(p[off + _SHAPE]), int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    kx0, ky0, kz0 = p[off + _AUX], p[off + _AUX + 1], p[off + _AUX + 2]
    ya, za = 2 * mx * n, 2 * (mx + my) * n
    scratch = np.empty(2 * (mx + my + mz) * n + 10 * n)
    work = scratch[2 * (mx + my + mz) * n : 2 * (mx + my + mz) * n + 4 * n]  # the accumulators' space, used first
    _axis(p, off, 0, xs, mx, scratch, 0, n, work)
    _axis(p, off, 1, ys, my, scratch, ya, n, work)
    _axis(p, off, 2, zs, mz, scratch, za, n, work)
    acc = 2 * (mx + my + mz) * n
    sr, si, kr, ki = (
        _row(scratch, acc, 0, n),
        _row(scratch, acc, 1, n),
        _row(scratch, acc, 2, n),
        _row(scratch, acc, 3, n),
    )
    rr, ri, yr, yi = (
        _row(scratch, acc, 4, n),
        _row(scratch, acc, 5, n),
        _row(scratch, acc, 6, n),
        _row(scratch, acc, 7, n),
    )
    zr, zi = _row(scratch, acc, 8, n), _row(scratch, acc, 9, n)
    for i in range(n):
        f[i] = fx[i] = fy[i] = fz[i] = 0.0
    t = off + HEADER
    for a in range(mx):
        for i in range(n):
            rr[i] = ri[i] = yr[i] = yi[i] = zr[i] = zi[i] = 0.0
        for b in range(my):
            for i in range(n):
                sr[i] = si[i] = kr[i] = ki[i] = 0.0
            for c in range(mz):
                cr, ci = p[t], p[t + 1]
                kc = kz0 + c
                row = za + 2 * c * n
                for i in range(n):
                    er, ei = scratch[row + i], scratch[row + n + i]
                    tr = cr * er - ci * ei
                    ti = cr * ei + ci * er
                    sr[i] += tr
                    si[i] += ti
                    kr[i] += kc * tr
                    ki[i] += kc * ti
                t += 2
            kb = ky0 + b
            row = ya + 2 * b * n
            for i in range(n):
                er, ei = scratch[row + i], scratch[row + n + i]
                ur = er * sr[i] - ei * si[i]
                ui = er * si[i] + ei * sr[i]
                rr[i] += ur
                ri[i] += ui
                yr[i] += kb * ur
                yi[i] += kb * ui
                zr[i] += er * kr[i] - ei * ki[i]
                zi[i] += er * ki[i] + ei * kr[i]
        ka = kx0 + a
        row = 2 * a * n
        for i in range(n):
            er, ei = scratch[row + i], scratch[row + n + i]
            f[i] += er * rr[i] - ei * ri[i]
            fx[i] += ka * (er * ri[i] + ei * rr[i])
            fy[i] += er * yi[i] + ei * yr[i]
            fz[i] += er * zi[i] + ei * zr[i]
    sx, sy, sz = -p[off + _SCALE], -p[off + _SCALE + 1], -p[off + _SCALE + 2]
    for i in range(n):
        fx[i] *= sx
        fy[i] *= sy
        fz[i] *= sz


@_jit
def _sparse(p, off, xs, ys, zs, f, fx, fy, fz):
    """The kept terms, each a product of three table rows and its coefficient, over the points."""
    n = xs.size
    mx, my, mz = int(p[off + _SHAPE]), int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    kx0, ky0, kz0 = p[off + _AUX], p[off + _AUX + 1], p[off + _AUX + 2]
    ya, za = 2 * mx * n, 2 * (mx + my) * n
    scratch = np.empty(2 * (mx + my + mz) * n + 4 * n)
    work = scratch[2 * (mx + my + mz) * n : 2 * (mx + my + mz) * n + 4 * n]  # the accumulators' space, used first
    _axis(p, off, 0, xs, mx, scratch, 0, n, work)
    _axis(p, off, 1, ys, my, scratch, ya, n, work)
    _axis(p, off, 2, zs, mz, scratch, za, n, work)
    for i in range(n):
        f[i] = fx[i] = fy[i] = fz[i] = 0.0
    t = off + HEADER
    for _ in range(int(p[off + _COUNT])):
        a, b, c = int(p[t]), int(p[t + 1]), int(p[t + 2])
        cr, ci = p[t + 3], p[t + 4]
        ka, kb, kc = kx0 + a, ky0 + b, kz0 + c
        ra, rb, rc = 2 * a * n, ya + 2 * b * n, za + 2 * c * n
        for i in range(n):
            xr, xi = scratch[ra + i], scratch[ra + n + i]
            yr, yi = scratch[rb + i], scratch[rb + n + i]
            zr, zi = scratch[rc + i], scratch[rc + n + i]
            ur, ui = cr * xr - ci * xi, cr * xi + ci * xr
            ur, ui = ur * yr - ui * yi, ur * yi + ui * yr
            tr, ti = ur * zr - ui * zi, ur * zi + ui * zr
            f[i] += tr
            fx[i] -= ka * ti
            fy[i] -= kb * ti
            fz[i] -= kc * ti
        t += 5
    sx, sy, sz = p[off + _SCALE], p[off + _SCALE + 1], p[off + _SCALE + 2]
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
    mode = p[off + _MODE]
    if mode == DENSE:
        _dense(p, off, xs, ys, zs, f, fx, fy, fz)
    elif mode == SPARSE:
        _sparse(p, off, xs, ys, zs, f, fx, fy, fz)
    else:  # the spline: a gather per point, 4-wide already
        for i in range(n):
            f[i], fx[i], fy[i], fz[i] = fourier_eval(p, off, xs[i], ys[i], zs[i])
    return f, fx, fy, fz
