"""A sampled 3-D array → its exact trigonometric interpolant: the block the compiled evaluator reads.

The paper (§4) evaluated `fftn`'s coefficients at uncentred frequencies 0 … N−1,
which agrees with the data at the samples and oscillates wildly between them,
and it broadcast points × terms, which took gigabytes. Here:

- The series uses centred frequencies −N/2 … N/2 with the Nyquist coefficient
  split between ±N/2, so it is real and passes through every sample. Data that
  is not periodic (the default) is mirrored first (even extension, period
  2(N−1)), so the box faces do not ring; `periodic=true` takes the data as one
  period and the surface tiles.
- The gradient is the series with coefficients i·k·F: exact, no differences.
  `Fourier` is a sympy function whose derivatives are `FourierGradient`, so a
  fourier term combines with any expression and sympy's chain rule.
- The data reaches the compiled kernel through its runtime array `p`: a block
  (a header, then coefficients or a spline grid) at an offset that `p` itself
  holds, read by `fourier_eval`. New data never recompiles a kernel, and
  nothing large is baked into code.
- Evaluation never materialises points × terms. `direct` sums the series per
  point with separable exponentials (per-axis recurrences, nested sums, or a
  sparse list after truncation); `spline` resamples the exact interpolant once
  onto a grid S× finer (zero-padding in frequency, one axis at a time),
  prefilters it for cubic B-splines (a division in frequency space) and
  evaluates a tricubic B-spline with its analytic gradient.

Everything a file needs is computed once and kept in memory, keyed by the
file's path, modification time, size and the options.

Sampling convention (what `fsurf sample` writes and what `fourier` reads):
array index (i, j, k) is (x, y, z); periodic data has N samples per period,
x_i = lo + i·(hi−lo)/N; other data includes both ends, x_i = lo + i·(hi−lo)/(N−1).
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from fsurf.errors import FsurfError
from fsurf.fourier import evaluate
from fsurf.fourier.evaluate import (
    _AUX,
    _COUNT,
    _LO,
    _MIRROR,
    _MODE,
    _SCALE,
    _SHAPE,
    BOUND,
    BRICK,
    BRICKS,
    CURVE,
    DENSE,
    HEADER,
    HULL,
    SPARSE,
    SPLINE,
)
from fsurf.fourier.files import Data, load
from fsurf.fourier.options import Box, FourierSpec
from fsurf.memory import free_memory, gib

DIRECT_MAX_TERMS = 9**3  # series this small are summed exactly by default
# The spline grid's default refinement: the finest of 4×, 3×, 2× whose grid
# stays within SPLINE_NODES (64 MiB of float64). On the octahedron distance
# field (`python -m bench.fourier_costs`) the error in f relative to max |f| is
# about 4e-6 at 4×, 6e-6 (64³) to 1.4e-5 (32³) at 3×, and 4e-5 (64³) to 1e-4
# (32³) at 2×. So: 4× up to 51 samples an axis, 3× up to 67 (54 MiB at 64³),
# 2× above (130 MiB at 128³, where 3× would take 430 MiB).
DEFAULT_UPSAMPLES = (4, 3, 2)
SPLINE_NODES = 2**23
# Data so large that even a 2× grid would pass SPLINE_MAX_NODES (256 MiB; above 203 samples an axis)
# is splined at its own resolution (1×): its samples are already fine, and the grid stays the size of the
# file, so preparing it takes a small multiple of the file's memory (a 296³ float64 file: 207 MB → 212 MB).
SPLINE_MAX_NODES = 2**25
MAX_UPSAMPLE = 16
MAX_TERMS = 10**8
SLAB_BYTES = 2**25  # the spline passes transform the grid a slab of about this many input bytes at a time
SLAB_COPIES = 8  # temporaries per slab: the mirrored slab, its spectrum and the padded one (complex), the result
# choosing `terms=` by size needs every coefficient: measured 23.5 GB for a 296³ file's 590³ terms (115 B each)
PREPARE_BYTES_PER_TERM = 120
LARGE_PREPARE = 2**24  # nodes or terms from which preparing takes seconds: a note says so while it runs


def _to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


announce: Callable[[str], None] | None = _to_stderr  # where the note about a long preparation goes (None: nowhere)
prepare_seconds = 0.0  # time spent preparing data in this process, so far: renders report their share of it


# ---- the series -----------------------------------------------------------------------


def extend(values: np.ndarray, periodic: bool) -> np.ndarray:
    """One period of the series' samples: the data itself, or its even extension (period 2(N−1))."""
    if periodic:
        return values
    out = values
    for axis in range(values.ndim):
        n = out.shape[axis]
        inner = np.flip(np.take(out, np.arange(1, n - 1), axis=axis), axis=axis)
        out = np.concatenate([out, inner], axis=axis)
    return out


def frequencies(m: int) -> np.ndarray:
    """The centred frequencies for a period of m samples: −m/2 … m/2 (both ends when m is even)."""
    return np.arange(-(m // 2), m // 2 + 1)


def centred_coefficients(values: np.ndarray, periodic: bool) -> tuple[list[np.ndarray], np.ndarray]:
    """(ks, c): f(t) = Σ_k c_k exp(2πi k·t), t in periods from the box's low corner.

    `ks[a]` are axis a's centred frequencies; for an even period the Nyquist
    coefficient is split between ±m/2, so c_{−k} = conj(c_k), the series is
    real and reproduces every sample. Works for any number of dimensions.
    """
    ext = extend(np.asarray(values, dtype=np.float64), periodic)
    spectrum = np.fft.fftn(ext) / ext.size
    ks = [frequencies(m) for m in ext.shape]
    c = spectrum[np.ix_(*[k % m for k, m in zip(ks, ext.shape, strict=True)])]
    for axis, (k, m) in enumerate(zip(ks, ext.shape, strict=True)):
        if m % 2 == 0:
            shape = [1] * ext.ndim
            shape[axis] = len(k)
            c = c * np.where(np.abs(k) == m // 2, 0.5, 1.0).reshape(shape)
    return ks, c


def periods(values_shape, periodic: bool) -> tuple[int, ...]:
    """Samples per period along each axis: N, or 2(N−1) for mirrored data."""
    return tuple(n if periodic else 2 * (n - 1) for n in values_shape)


def truncate(ks, c: np.ndarray, m, periodic: bool, terms: int, select: str) -> np.ndarray:
    """A mask over the centred set keeping `terms` terms: the largest |c| or the lowest frequencies.

    Terms go in whole orbits (k with −k; for mirrored data every sign flip;
    both halves of a split Nyquist pair), so the series stays real and
    mirrored data stays even: an odd cut keeps a few more than asked.
    Lowest means by the largest |k_i|, then |k|: 125 lowest = −2 … 2 on each axis.
    """
    grid = np.stack(np.meshgrid(*ks, indexing="ij"), axis=-1).reshape(-1, len(ks))
    m = np.asarray(m)  # samples per period, per axis
    if periodic:
        nyquist = (m % 2 == 0) & (np.abs(grid) == m // 2)
        a = np.where(nyquist, np.abs(grid), grid)
        b = np.where(nyquist, np.abs(grid), -grid)
        diff = a - b
        first = np.argmax(diff != 0, axis=1)
        larger = diff[np.arange(len(diff)), first] >= 0
        rep = np.where(larger[:, None], a, b)
    else:
        rep = np.abs(grid)
    span = rep.max(axis=0) - rep.min(axis=0) + 1
    code = np.ravel_multi_index(tuple((rep - rep.min(axis=0)).T), tuple(span))  # one integer per orbit
    _, index, inverse = np.unique(code, return_index=True, return_inverse=True)
    reps, inverse = rep[index], inverse.ravel()
    count = np.bincount(inverse, minlength=len(reps))
    magnitude = np.zeros(len(reps))
    np.maximum.at(magnitude, inverse, np.abs(c).ravel())
    low = (np.abs(reps).max(axis=1), (reps**2).sum(axis=1))
    lex = tuple(reps[:, a] for a in reversed(range(reps.shape[1])))
    if select == "lowest":
        order = np.lexsort((*lex, -magnitude, low[1], low[0]))
    else:
        order = np.lexsort((*lex, low[1], low[0], -magnitude))
    total = np.cumsum(count[order])
    n = min(int(np.searchsorted(total, terms)) + 1, len(order))
    keep = np.zeros(len(reps), dtype=bool)
    keep[order[:n]] = True
    return keep[inverse].reshape(c.shape)


def lanczos(ks, c: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """c times Lanczos' σ-factors Π sinc(k_a / (K_a + 1)), K_a the highest |k_a| kept."""
    out = c
    for axis, k in enumerate(ks):
        kept = k if mask is None else k[np.moveaxis(mask, axis, 0).reshape(len(k), -1).any(axis=1)]
        top = np.abs(kept).max() if len(kept) else 0
        shape = [1] * c.ndim
        shape[axis] = len(k)
        out = out * np.sinc(k / (top + 1)).reshape(shape)
    return out


MODE_NAMES = {DENSE: "direct", SPARSE: "direct, sparse", SPLINE: "spline"}


@dataclass(frozen=True, eq=False)
class Prepared:
    """What a file and its options become, independent of the box.

    mode DENSE: Hermitian half of the centred series, complex (re, im) pairs,
    shape (m0, m1, m2) with k from `aux` (k2 from 0). SPARSE: `count` rows of
    (i0, i1, i2, re, im), indices into per-axis frequency tables of `shape`
    starting at `aux`. SPLINE: cubic B-spline coefficients of shape `shape` =
    Q + 3 nodes an axis (node −1 … Q+1), Q = `aux` fine cells across the box.
    """

    mode: float
    periodic: bool
    samples: tuple[int, int, int]
    shape: tuple[int, int, int]
    aux: tuple[float, float, float]
    count: int
    data: np.ndarray
    terms: int  # exponentials in the series that is evaluated
    upsample: int | None
    slope: tuple[float, float, float] | None  # spline: max |Δc| per axis, per fine cell
    bricks: np.ndarray | None = None  # spline: the brick pyramid of c's and Δc's hulls (`brick_pyramid`)


def _prepare(spec: FourierSpec, data: Data, periodic: bool) -> Prepared:
    st = os.stat(spec.file)
    key = (spec.file, st.st_mtime_ns, st.st_size, periodic, spec.terms, spec.select, spec.eval_mode)
    return _prepare_cached(*key, spec.upsample, spec.damping, data, spec.text())


@functools.lru_cache(maxsize=8)
def _prepare_cached(file, mtime_ns, size, periodic, terms, select, eval_mode, upsample, damping, data, text):
    global prepare_seconds
    start = time.perf_counter()
    try:
        return _prepare_now(periodic, terms, select, eval_mode, upsample, damping, data, text)
    finally:
        prepare_seconds += time.perf_counter() - start


def _prepare_now(periodic, terms, select, eval_mode, upsample, damping, data, text):
    values = data.values
    samples = tuple(int(n) for n in values.shape)
    m = periods(samples, periodic)
    series = math.prod(m)
    if eval_mode is None:
        small = terms is not None or (series <= DIRECT_MAX_TERMS and upsample is None)
        eval_mode = "direct" if small else "spline"
    damp = damping == "lanczos"
    free = free_memory()
    if eval_mode == "direct" or terms is not None:
        lowest = terms is not None and select == "lowest" and eval_mode == "direct"
        cube = _lowest_cube(m, terms) if lowest else None
        if cube is None:
            need = series * PREPARE_BYTES_PER_TERM
            shape = " × ".join(map(str, m))
            _check_memory(need, free, text, f"to weigh all {series:,} terms of its series ({shape})")
            _note(series, f"preparing {text}: weighing {series:,} terms")
            ks, c = centred_coefficients(values, periodic)
        else:
            ks, c = lowest_coefficients(values, periodic, cube)  # only the frequencies that can be kept
        mask = None
        if terms is not None:
            mask = truncate(ks, c, m, periodic, terms, select or "largest")
            c = np.where(mask, c, 0)
        if damp:
            c = lanczos(ks, c, mask)
        if eval_mode == "direct":
            return _direct(ks, c, mask, periodic, samples)
        values = _samples_of(ks, c, m, periodic, samples)  # the truncated series, to spline
        damp = False
    s = upsample or default_upsample(samples, periodic)
    q = tuple(s * (n if periodic else n - 1) for n in samples)
    nodes = math.prod(n + 3 for n in q)
    grid_text = " × ".join(str(n + 3) for n in q)
    _check_memory(spline_bytes(samples, q), free, text, f"for its {s}× spline grid of {grid_text} nodes")
    _note(nodes, f"preparing {text}: a {s}× spline grid of {grid_text} nodes")
    grid = values
    for axis in range(3):
        grid = _spline_axis_slabs(grid, axis, periodic, s, damp)
    slope = tuple(_largest_step(grid, a) for a in range(3))
    n_terms = int(np.count_nonzero(mask)) if terms is not None else math.prod(len(frequencies(k)) for k in m)
    bricks = brick_pyramid(grid)
    return Prepared(SPLINE, periodic, samples, grid.shape, tuple(map(float, q)), 0, grid.ravel(), n_terms, s, slope,
                    bricks)  # fmt: skip


def default_upsample(samples, periodic: bool) -> int:
    """The finest refinement in DEFAULT_UPSAMPLES whose spline grid has at most SPLINE_NODES nodes.

    When none has, 2× up to SPLINE_MAX_NODES nodes, and 1× beyond (data that fine).
    """

    def nodes(s):
        return math.prod(s * (n if periodic else n - 1) + 3 for n in samples)

    for s in DEFAULT_UPSAMPLES:
        if nodes(s) <= SPLINE_NODES:
            return s
    return DEFAULT_UPSAMPLES[-1] if nodes(DEFAULT_UPSAMPLES[-1]) <= SPLINE_MAX_NODES else 1


def spline_bytes(samples, q) -> int:
    """Peak memory of the spline passes: the data, a pass's input and output grids, a slab's temporaries.

    The grid a pass makes is at most the final one (each pass only refines), and the
    kernel's array `p` later holds one more copy of it.
    """
    final = 8 * math.prod(n + 3 for n in q)
    return 8 * math.prod(samples) + 3 * final + SLAB_COPIES * SLAB_BYTES


def _check_memory(need: int, free: int | None, text: str, what: str = "") -> None:
    if free is not None and need > free:
        raise FsurfError(
            f"{text} needs about {gib(need)} of memory {what or 'to prepare'}, and {gib(free)} is free: "
            "use a lower upsample= or fewer terms= (select=lowest needs only those)"
        )


def _note(size: int, line: str) -> None:
    if size >= LARGE_PREPARE and announce is not None:
        announce(line + " (once per file and options, kept in memory)")


def _lowest_cube(m, terms: int) -> int | None:
    """K such that the frequencies −K … K on every axis hold the `terms` lowest; None when that is not small."""
    k = max(0, math.ceil((round(terms ** (1 / 3), 9) - 1) / 2))
    while (2 * k + 1) ** 3 < terms:
        k += 1
    if any(2 * k + 1 >= n for n in m):  # near the Nyquist frequency: the full series is small anyway
        return None
    return k


def lowest_coefficients(values: np.ndarray, periodic: bool, cube: int) -> tuple[list[np.ndarray], np.ndarray]:
    """`centred_coefficients` for the frequencies −cube … cube alone: one small matrix product per axis.

    No spectrum of the whole data, so `terms=125, select=lowest` of a 296³ file
    takes a few MB, not the 23 GB of weighing every term.
    """
    ks = frequencies(2 * cube + 1)
    c = np.asarray(values, dtype=np.float64)
    for axis in range(3):
        n = c.shape[axis]
        period = n if periodic else 2 * (n - 1)
        idx = np.arange(n)
        if periodic:
            matrix = np.exp(-2j * np.pi * np.outer(ks, idx) / period) / period
        else:  # the even extension, folded: the ends once, the inner samples twice
            weights = np.where((idx == 0) | (idx == n - 1), 1.0, 2.0)
            matrix = np.cos(2 * np.pi * np.outer(ks, idx) / period) * weights / period
        c = np.moveaxis(np.tensordot(matrix, c, axes=([1], [axis])), 0, axis)
    return [ks] * 3, np.asarray(c, dtype=np.complex128)


def _direct(ks, c, mask, periodic, samples) -> Prepared:
    """The series for `direct`: the Hermitian half as a dense block, or the kept terms as a sparse list.

    The block spans the kept frequencies (k2 ≥ 0, doubled where k2 > 0); a
    truncation is stored sparse only when that block would be mostly zeros
    (the lowest terms make a cube, the largest may be scattered).
    """
    zero = len(ks[2]) // 2  # index of k2 = 0
    terms = c.size if mask is None else int(mask.sum())
    kept = np.ones(c.shape, dtype=bool) if mask is None else mask
    used = [np.flatnonzero(np.moveaxis(kept, a, 0).reshape(len(ks[a]), -1).any(axis=1)) for a in range(3)]
    lo0, hi0, lo1, hi1, hi2 = used[0][0], used[0][-1], used[1][0], used[1][-1], used[2][-1]
    half = c[lo0 : hi0 + 1, lo1 : hi1 + 1, zero : hi2 + 1] * np.where(ks[2][zero : hi2 + 1] > 0, 2.0, 1.0)
    idx = np.argwhere(kept)
    k = np.stack([ks[a][idx[:, a]] for a in range(3)], axis=1)
    positive = (k[:, 2] > 0) | ((k[:, 2] == 0) & ((k[:, 1] > 0) | ((k[:, 1] == 0) & (k[:, 0] >= 0))))
    if half.size <= 2 * positive.sum():
        data = np.empty(half.size * 2)
        data[0::2], data[1::2] = half.real.ravel(), half.imag.ravel()
        aux = (float(ks[0][lo0]), float(ks[1][lo1]), 0.0)
        return Prepared(DENSE, periodic, samples, half.shape, aux, 0, data, terms, None, None)
    values = c[kept][positive]
    k = k[positive]
    values = values * np.where((k == 0).all(axis=1), 1.0, 2.0)
    lo, hi = k.min(axis=0), k.max(axis=0)
    rows = np.column_stack([k - lo, values.real, values.imag]).astype(np.float64)
    shape = tuple(int(n) for n in hi - lo + 1)
    aux = tuple(float(v) for v in lo)
    return Prepared(SPARSE, periodic, samples, shape, aux, len(rows), rows.ravel(), terms, None, None)


def _samples_of(ks, c, m, periodic, samples) -> np.ndarray:
    """Samples at the data's nodes of the series with coefficients c (a truncated one)."""
    spectrum = np.zeros(m, dtype=np.complex128)
    index = np.ix_(*[k % n for k, n in zip(ks, m, strict=True)])
    np.add.at(spectrum, index, c)  # the halves of a split Nyquist pair land together
    values = np.fft.ifftn(spectrum).real * spectrum.size
    return np.ascontiguousarray(values[: samples[0], : samples[1], : samples[2]])


def _spline_axis_slabs(g: np.ndarray, axis: int, periodic: bool, s: int, damp: bool) -> np.ndarray:
    """`_spline_axis` a slab at a time (across another axis), into one output: temporaries stay small."""
    across = max((a for a in range(3) if a != axis), key=lambda a: g.shape[a])
    n = g.shape[axis]
    q = s * (n if periodic else n - 1)
    shape = list(g.shape)
    shape[axis] = q + 3
    out = np.empty(shape)
    width = max(1, int(SLAB_BYTES // max(1, g.nbytes // g.shape[across])))
    for start in range(0, g.shape[across], width):
        part = (slice(None),) * across + (slice(start, start + width),)
        out[part] = _spline_axis(g[part], axis, periodic, s, damp)
    return out


def brick_pyramid(grid: np.ndarray) -> np.ndarray:
    """The spline grid → the hulls `evaluate.spline_hull` reads: for each brick of BRICK³ nodes, the min and max
    of c and of c's forward differences along each axis (from the brick's nodes), then the same for bricks of
    2³ bricks, level after level, down to one brick holding the whole grid. Flat, C order, HULL floats a brick.

    Built a slab of SLAB_BRICKS bricks' planes at a time (and the next plane, for the differences along x),
    so the temporaries stay a few planes of the grid.
    """
    m = tuple(-(-k // BRICK) for k in grid.shape)
    level = np.empty((*m, HULL))
    for b in range(0, m[0], SLAB_BRICKS):
        planes = grid[b * BRICK : (b + SLAB_BRICKS) * BRICK + 1]
        own = planes[: SLAB_BRICKS * BRICK]
        along_x = np.diff(planes, axis=0)[: SLAB_BRICKS * BRICK]
        if along_x.shape[0] == 0:  # a last slab of one plane (32k + 1 nodes): no difference starts there
            along_x = np.diff(grid[-2:], axis=0)  # the last one stands in: a hull of more, never fewer
        parts = (own, along_x, np.diff(own, axis=1), np.diff(own, axis=2))
        slab = min(SLAB_BRICKS, m[0] - b)
        for k, part in enumerate(parts):
            level[b : b + slab, :, :, 2 * k], level[b : b + slab, :, :, 2 * k + 1] = _brick_hull(part, slab, m)
    levels = [level.reshape(-1)]
    while max(level.shape[:3]) > 1:
        level = _pooled(level)
        levels.append(level.reshape(-1))
    return np.concatenate(levels)


SLAB_BRICKS = 8


def _brick_hull(part: np.ndarray, slab: int, m) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) over each brick of a slab of `slab` bricks' planes, as (slab, m1, m2) arrays. Bricks past the
    last node (of c, or of a difference, which has one node fewer) are padded with copies of the nodes at the
    edge: hulls of nodes that exist, a few more than asked for at most."""
    pad = ((0, slab * BRICK - part.shape[0]), (0, m[1] * BRICK - part.shape[1]), (0, m[2] * BRICK - part.shape[2]))
    padded = np.pad(part, pad, mode="edge")
    out = []
    for pick in (np.minimum, np.maximum):  # one axis at a time, the contiguous one first
        a = _across(pick, padded.reshape(slab * BRICK, m[1] * BRICK, m[2], BRICK), 3)
        a = _across(pick, a.reshape(slab * BRICK, m[1], BRICK, m[2]), 2)
        out.append(_across(pick, a.reshape(slab, BRICK, m[1], m[2]), 1))
    return out[0], out[1]


def _across(pick, a: np.ndarray, axis: int) -> np.ndarray:
    """pick (np.minimum or np.maximum) over one short axis, as elementwise operations on its slices: numpy's
    reduce over an axis of 4 loops in C once an element, several times slower."""
    out = a.take(0, axis)
    for i in range(1, a.shape[axis]):
        pick(out, a.take(i, axis), out=out)
    return out


def _pooled(level: np.ndarray) -> np.ndarray:
    """A level of brick hulls → the next: each brick the hull of 2 × 2 × 2 (fewer at the far faces)."""
    m = level.shape[:3]
    half = tuple(-(-k // 2) for k in m)
    padded = np.empty((*(2 * h for h in half), HULL))
    padded[..., 0::2], padded[..., 1::2] = np.inf, -np.inf
    padded[: m[0], : m[1], : m[2]] = level
    blocks = padded.reshape(half[0], 2, half[1], 2, half[2], 2, HULL)
    out = np.empty((*half, HULL))
    out[..., 0::2] = blocks[..., 0::2].min(axis=(1, 3, 5))
    out[..., 1::2] = blocks[..., 1::2].max(axis=(1, 3, 5))
    return out


def _largest_step(grid: np.ndarray, axis: int) -> float:
    """max |Δ| between neighbouring nodes along `axis`, a slab at a time."""
    across = (axis + 1) % 3
    width = max(1, int(SLAB_BYTES // max(1, grid.nbytes // grid.shape[across])))
    largest = 0.0
    for start in range(0, grid.shape[across], width):
        part = grid[(slice(None),) * across + (slice(start, start + width),)]
        largest = max(largest, float(np.abs(np.diff(part, axis=axis)).max()))
    return largest


def _spline_axis(g: np.ndarray, axis: int, periodic: bool, s: int, damp: bool) -> np.ndarray:
    """Along one axis: the interpolant resampled s× finer, as cubic B-spline coefficients.

    Zero-padding the centred spectrum resamples the exact interpolant; dividing
    by the B-spline's symbol (2 + cos ω)/3 is the interpolating prefilter. The
    result keeps nodes −1 … Q+1 (Q = s·N, or s·(N−1) across a mirrored box).
    """
    n = g.shape[axis]
    ext = g if periodic else np.concatenate([g, np.flip(np.take(g, np.arange(1, n - 1), axis=axis), axis=axis)], axis)
    m = ext.shape[axis]
    fine = s * m
    spectrum = np.fft.rfft(ext, axis=axis)
    del ext
    k = np.arange(m // 2 + 1)
    weight = np.ones(len(k))
    if m % 2 == 0 and s > 1:
        weight[-1] = 0.5  # the Nyquist pair, split: its halves become ±m/2 on the finer grid
    if damp:
        weight = weight * np.sinc(k / (m // 2 + 1))
    omega = 2 * np.pi * k / fine
    weight = weight * s / ((2 + np.cos(omega)) / 3)
    shape = [1] * g.ndim
    shape[axis] = len(k)
    spectrum *= weight.reshape(shape)
    padded_shape = list(spectrum.shape)
    padded_shape[axis] = fine // 2 + 1
    padded = np.zeros(padded_shape, dtype=np.complex128)
    padded[(slice(None),) * axis + (slice(0, len(k)),)] = spectrum
    del spectrum
    coefficients = np.fft.irfft(padded, n=fine, axis=axis)
    del padded
    q = s * (n if periodic else n - 1)
    return np.take(coefficients, np.arange(-1, q + 2) % fine, axis=axis)


@dataclass(frozen=True, eq=False)
class FourierTerm:
    """A prepared fourier term with its box: the block the kernel reads, and a bound on |∇f|."""

    spec: FourierSpec
    prepared: Prepared
    box: Box

    @cached_property
    def block(self) -> np.ndarray:
        """Header and data as one float64 array: what `fourier_eval` reads at its offset."""
        pr = self.prepared
        header = np.zeros(HEADER)
        header[_MODE] = pr.mode
        header[_LO : _LO + 3] = [lo for lo, _ in self.box]
        header[_SCALE : _SCALE + 3] = self.scale
        header[_SHAPE : _SHAPE + 3] = pr.shape
        header[_AUX : _AUX + 3] = pr.aux
        header[_MIRROR] = 0.0 if pr.periodic else 1.0
        header[_COUNT] = pr.count
        header[BOUND] = self.gradient_bound  # for interval bounds (fsurf.kernels.inclusion.ifourier)
        header[CURVE] = self.curvature_bound
        if pr.bricks is None:
            return np.concatenate([header, pr.data])
        header[BRICKS] = HEADER + pr.data.size
        return np.concatenate([header, pr.data, pr.bricks])

    @cached_property
    def scale(self) -> tuple[float, float, float]:
        """Per axis: radians per world unit (direct), or fine cells per world unit (spline)."""
        pr = self.prepared
        out = []
        for a, (lo, hi) in enumerate(self.box):
            if pr.mode == SPLINE:
                out.append(pr.aux[a] / (hi - lo))
            else:
                out.append(2 * math.pi / ((hi - lo) * (1 if pr.periodic else 2)))
        return tuple(out)

    @cached_property
    def gradient_bound(self) -> float:
        """A bound on |∇f| everywhere: Σ|k||c_k| for a series, the spline's largest slopes for a grid."""
        pr = self.prepared
        if pr.mode == SPLINE:
            return float(np.sqrt(np.sum((np.array(pr.slope) * np.array(self.scale)) ** 2)))
        c, k2 = self._spectrum()
        return float(np.sum(c * np.sqrt(k2)))

    @cached_property
    def curvature_bound(self) -> float:
        """A bound on |∇(∂f/∂x_i)| everywhere, each i: Σ|k|²|c_k| for a series (each term's |k_i||k| ≤ |k|²),
        inf for a grid (its B-spline's is not worked out). With it the interval kernels bound f and ∇f over
        a small box by their Taylor expansion at its centre, far tighter than the Lipschitz bound alone."""
        if self.prepared.mode == SPLINE:
            return math.inf
        c, k2 = self._spectrum()
        return float(np.sum(c * k2))

    def _spectrum(self) -> tuple[np.ndarray, np.ndarray]:
        """(|c_k|, |k|²) of a series' stored terms, k in radians per world unit."""
        pr, scale = self.prepared, np.array(self.scale)
        if pr.mode == DENSE:
            c = np.abs(pr.data[0::2] + 1j * pr.data[1::2]).reshape(pr.shape)
            k = np.meshgrid(*[pr.aux[a] + np.arange(pr.shape[a]) for a in range(3)], indexing="ij")
        else:
            rows = pr.data.reshape(-1, 5)
            c = np.abs(rows[:, 3] + 1j * rows[:, 4])
            k = [rows[:, a] + pr.aux[a] for a in range(3)]
        return c, sum((k[a] * scale[a]) ** 2 for a in range(3))

    def describe(self) -> str:
        pr = self.prepared
        how = MODE_NAMES[pr.mode]
        if pr.mode == SPLINE:
            how += f", {pr.upsample}× grid of {' × '.join(str(n) for n in pr.shape)} nodes"
        return f"{self.spec.text()}: {' × '.join(map(str, pr.samples))} samples, {pr.terms} terms, {how}"

    def evaluate(self, points) -> tuple[np.ndarray, np.ndarray]:
        """(f, ∇f) at an (n, 3) array of points, by the compiled evaluator (for tests and benchmarks)."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        out = np.empty((len(pts), 4))
        evaluate.evaluate_points(self.block, 0, pts, out)
        return out[:, 0], out[:, 1:]


def prepare(spec: FourierSpec) -> FourierTerm:
    """The term for `spec`: its file loaded and prepared (both cached), its box resolved."""
    data = load(spec.file, spec.path)
    box = spec.box or data.box or spec.default_box
    if box is None:
        raise FsurfError(
            f"{spec.text()} has no box and the scene is unbounded: give one, as in "
            f'fourier("{spec.path}", box=-1:1), or set bounds'
        )
    periodic = spec.periodic if spec.periodic is not None else bool(data.periodic)
    return _term(spec, _prepare(spec, data, periodic), box)


@functools.lru_cache(maxsize=16)
def _term(spec: FourierSpec, prepared: Prepared, box: Box) -> FourierTerm:
    return FourierTerm(spec, prepared, box)  # one per render setting: its block and bound are computed once


def series(path, **options) -> FourierTerm:
    """A prepared term from Python: series("a.npz", box=((-1, 1),) * 3, eval="direct", terms=125)."""
    box = options.pop("box", None)
    if box is not None:
        box = tuple(map(tuple, np.broadcast_to(np.asarray(box, dtype=float), (3, 2))))
    if "eval" in options:
        options["eval_mode"] = options.pop("eval")
    spec = FourierSpec(str(path), os.path.abspath(os.path.expanduser(str(path))), box=box, **options)
    return prepare(spec)
