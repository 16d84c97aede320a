"""fourier(file) terms: a sampled 3-D array → its exact trigonometric interpolant, compiled.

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

import contextlib
import functools
import hashlib
import math
import os
import stat
import tempfile
import threading
import zipfile
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import sympy
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

from fsurf.errors import FsurfError
from fsurf.jitcache import compile_parallel
from fsurf.symbols import COORDINATES

# A changed evaluator must never reuse a kernel compiled against the old one:
# kernels that call it carry this hash in their source, which names their file.
SOURCE_HASH = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]

OPTIONS = ("box", "periodic", "terms", "select", "eval", "upsample", "damping")
SELECTS = ("largest", "lowest")
EVALS = ("spline", "direct")
DAMPINGS = ("none", "lanczos")
DIRECT_MAX_TERMS = 9**3  # series this small are summed exactly by default
# The spline grid's default refinement: the finest of 4×, 3×, 2× whose grid
# stays within SPLINE_NODES (64 MiB of float64). On the octahedron distance
# field (`python -m bench.fourier_costs`) the error in f relative to max |f| is
# about 4e-6 at 4×, 6e-6 (64³) to 1.4e-5 (32³) at 3×, and 4e-5 (64³) to 1e-4
# (32³) at 2×. So: 4× up to 51 samples an axis, 3× up to 67 (54 MiB at 64³),
# 2× above (130 MiB at 128³, where 3× would take 430 MiB).
DEFAULT_UPSAMPLES = (4, 3, 2)
SPLINE_NODES = 2**23
MAX_UPSAMPLE = 16
MAX_TERMS = 10**8
PREPARE_BYTES_PER_NODE = 56  # spline grid passes: complex padded spectrum + real output + result
PREPARE_BYTES_PER_TERM = 80  # full spectrum, centred copy, frequencies for truncation

Box = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


# ---- what a fourier(...) term asks for -----------------------------------------------


@dataclass(frozen=True)
class FourierSpec:
    """One `fourier(...)` as written: the file and its options (None: not given).

    `file` is the absolute path (relative paths resolve against the current
    directory when parsed). `default_box` is the scene's bounds, filled in at
    render time; it is used when neither `box=` nor the file gives a box.
    """

    path: str
    file: str
    box: Box | None = None
    periodic: bool | None = None
    terms: int | None = None
    select: str | None = None
    eval_mode: str | None = None
    upsample: int | None = None
    damping: str | None = None
    default_box: Box | None = None

    def text(self) -> str:
        """The term as the language writes it (options that were given only)."""
        quote = "'" if '"' in self.path else '"'
        parts = [f"{quote}{self.path}{quote}"]
        if self.box is not None:
            ranges = [f"{lo:g}:{hi:g}" for lo, hi in self.box]
            parts.append("box=" + (ranges[0] if len(set(ranges)) == 1 else "(" + ", ".join(ranges) + ")"))
        if self.periodic is not None:
            parts.append(f"periodic={'true' if self.periodic else 'false'}")
        for key, value in (
            ("terms", self.terms),
            ("select", self.select),
            ("eval", self.eval_mode),
            ("upsample", self.upsample),
            ("damping", self.damping),
        ):
            if value is not None:
                parts.append(f"{key}={value}")
        return f"fourier({', '.join(parts)})"


# Specs are interned: a sympy expression names one by an integer tag.
_specs: list[FourierSpec] = []
_tags: dict[FourierSpec, int] = {}
_specs_lock = threading.Lock()


def _tag(spec: FourierSpec) -> sympy.Integer:
    with _specs_lock:
        if spec not in _tags:
            _tags[spec] = len(_specs)
            _specs.append(spec)
        return sympy.Integer(_tags[spec])


# ---- the sympy functions -------------------------------------------------------------


class Fourier(sympy.Function):
    """A fourier term at (u, v, w); args (tag, u, v, w), the tag naming its FourierSpec.

    Its derivative along argument u, v or w is `FourierGradient`, so sympy's
    chain rule differentiates any expression that contains it.
    """

    nargs = 4
    is_real = True

    @property
    def spec(self) -> FourierSpec:
        return _specs[int(self.args[0])]

    def fdiff(self, argindex=1):
        if argindex == 1:
            raise sympy.core.function.ArgumentIndexError(self, argindex)  # the tag is a constant
        return FourierGradient(sympy.Integer(argindex - 2), *self.args)

    def _sympystr(self, printer):
        return self.spec.text() + _call_args(self.args[1:], printer)


class FourierGradient(sympy.Function):
    """∂/∂u, ∂/∂v or ∂/∂w of a fourier term; args (axis 0–2, tag, u, v, w)."""

    nargs = 5
    is_real = True

    @property
    def spec(self) -> FourierSpec:
        return _specs[int(self.args[1])]

    def _sympystr(self, printer):
        axis = "xyz"[int(self.args[0])]
        return f"d{axis}({self.spec.text()}{_call_args(self.args[2:], printer)})"


def _call_args(args, printer) -> str:
    if tuple(args) == COORDINATES:
        return ""
    return "(" + ", ".join(printer._print(a) for a in args) + ")"


def term(spec: FourierSpec) -> Fourier:
    """The sympy expression for `spec` at the coordinates: Fourier(tag, x, y, z)."""
    return Fourier(_tag(spec), *COORDINATES)


def resolve_boxes(expr: sympy.Expr, bounds: Box | None) -> sympy.Expr:
    """`expr` with the scene's bounds as the default box of every fourier term in it."""
    if not expr.has(Fourier):
        return expr
    bounds = None if bounds is None else tuple((float(lo), float(hi)) for lo, hi in bounds)

    def rebuild(tag, u, v, w):
        spec = _specs[int(tag)]
        if spec.box is None and spec.default_box != bounds:
            spec = replace(spec, default_box=bounds)
        return Fourier(_tag(spec), u, v, w)

    return expr.replace(Fourier, rebuild)


# ---- files ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Data:
    """A validated data file: float64 samples (read-only), and its box and periodic if it says."""

    values: np.ndarray
    box: Box | None
    periodic: bool | None


def load(file: str, shown: str | None = None) -> Data:
    """The file's data, validated; cached by path, modification time and size.

    `.npy` holds the array; `.npz` holds `data` and optionally `box` (lo, hi
    or three pairs) and `periodic`. Pickled objects are never loaded. Every
    problem is one FsurfError naming the file as `shown`.
    """
    shown = shown or file
    try:
        st = os.stat(file)
    except OSError as err:
        raise FsurfError(f"cannot read '{shown}': {err.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise FsurfError(f"'{shown}' is a folder, not a .npy or .npz file")
    return _load(file, st.st_mtime_ns, st.st_size, shown)


@functools.lru_cache(maxsize=8)
def _load(file: str, mtime_ns: int, size: int, shown: str) -> Data:
    try:
        with open(file, "rb") as fh:
            magic = fh.read(6)
            fh.seek(0)
            if magic == b"\x93NUMPY":
                _check_header(fh, shown)
                values, box, periodic = _read(file, shown), None, None
            elif magic.startswith(b"PK"):
                values, box, periodic = _read_npz(file, shown)
            else:
                raise FsurfError(f"'{shown}' is not a NumPy .npy or .npz file")
    except OSError as err:
        raise FsurfError(f"cannot read '{shown}': {err.strerror or err}") from None
    values = _check_values(values, shown)
    return Data(values, box, periodic)


def _check_header(fh, shown: str, what: str = "") -> None:
    """Shape, type and size from the .npy header, before reading any data."""
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            return  # a newer header: np.load checks it
    except (ValueError, OSError, EOFError) as err:
        raise FsurfError(f"'{shown}'{what} is damaged: {err}") from None
    _check_kind(dtype, shown)
    _check_shape(shape, shown)
    samples = math.prod(shape)
    need = samples * (dtype.itemsize + 8)
    free = _free_memory()
    if free is not None and need > free:
        dims = " × ".join(map(str, shape))
        raise FsurfError(
            f"'{shown}' is too large for memory: {dims} samples need {_gib(need)} to load, and {_gib(free)} is free"
        )


def _check_kind(dtype: np.dtype, shown: str) -> None:
    if dtype.hasobject:
        raise FsurfError(f"'{shown}' holds Python objects (a pickled array), which fsurf does not load")
    if dtype.kind == "c":
        raise FsurfError(f"'{shown}' holds complex numbers; fourier() needs real numbers")
    if dtype.kind not in "biuf":
        raise FsurfError(f"'{shown}' holds {dtype} values, not real numbers")


def _check_shape(shape, shown: str) -> None:
    if len(shape) != 3:
        raise FsurfError(
            f"'{shown}' holds a {len(shape)}-D array of shape {tuple(shape)}; fourier() needs a 3-D array (x, y, z)"
        )
    if min(shape) < 2:
        raise FsurfError(f"'{shown}' has shape {tuple(shape)}; fourier() needs at least 2 samples along each axis")


@contextlib.contextmanager
def _load_errors(shown: str):
    """NumPy's load failures as one clear sentence each."""
    try:
        yield
    except MemoryError:
        raise FsurfError(f"'{shown}' is too large for memory") from None
    except (ValueError, EOFError) as err:
        if "Object arrays" in str(err) or "pickled" in str(err):
            raise FsurfError(f"'{shown}' holds Python objects (a pickled array), which fsurf does not load") from None
        raise FsurfError(f"'{shown}' is damaged: {err}") from None


def _read(file: str, shown: str) -> np.ndarray:
    with _load_errors(shown):
        return np.load(file, allow_pickle=False)


def _read_npz(file: str, shown: str):
    try:
        with _load_errors(shown):
            with zipfile.ZipFile(file) as zf:
                names = [n[:-4] for n in zf.namelist() if n.endswith(".npy")]
                if "data" not in names:
                    held = ", ".join(sorted(names)) or "nothing"
                    raise FsurfError(f"'{shown}' has no array named 'data' (it holds {held})")
                with zf.open("data.npy") as fh:
                    _check_header(fh, shown, "")
            with np.load(file, allow_pickle=False) as npz:
                values = npz["data"]
                box = npz["box"] if "box" in npz.files else None
                periodic = npz["periodic"] if "periodic" in npz.files else None
    except zipfile.BadZipFile:
        raise FsurfError(f"'{shown}' is damaged: not a valid .npz (zip) file") from None
    if box is not None:
        box = _file_box(box, shown)
    if periodic is not None:
        if periodic.shape != () or periodic.dtype.kind not in "biu":
            raise FsurfError(f"'{shown}': periodic must be one true/false value, got {periodic!r}")
        periodic = bool(periodic)
    return values, box, periodic


def _file_box(box: np.ndarray, shown: str) -> Box:
    if box.dtype.kind not in "biuf":
        raise FsurfError(f"'{shown}': box must hold numbers, got {box.dtype}")
    box = np.asarray(box, dtype=np.float64)
    if box.shape == (2,):
        box = np.stack([box] * 3)
    if box.shape != (3, 2):
        raise FsurfError(f"'{shown}': box must be lo, hi or three pairs (3 × 2), got shape {box.shape}")
    for axis, (lo, hi) in zip("xyz", box, strict=True):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise FsurfError(f"'{shown}': box needs min < max, got {lo:g}:{hi:g} for {axis}")
    return tuple((float(lo), float(hi)) for lo, hi in box)


def _check_values(values: np.ndarray, shown: str) -> np.ndarray:
    _check_kind(values.dtype, shown)
    _check_shape(values.shape, shown)
    values = np.array(values, dtype=np.float64, order="C")
    bad = ~np.isfinite(values)
    if bad.any():
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        raise FsurfError(
            f"'{shown}' has {int(bad.sum())} NaN or infinite value{'s' if bad.sum() > 1 else ''} (the first at {first})"
        )
    values.setflags(write=False)
    return values


def _free_memory() -> int | None:
    """Bytes of memory available to a new allocation, where the system says."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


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


# ---- preparing a file: the block the kernel reads -----------------------------------------

HEADER = 16  # floats before a block's data
_MODE, _LO, _SCALE, _SHAPE, _AUX, _MIRROR, _COUNT, BOUND = 0, 1, 4, 7, 10, 13, 14, 15  # BOUND: |∇f| ≤ it
DENSE, SPARSE, SPLINE = 0.0, 1.0, 2.0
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


def _prepare(spec: FourierSpec, data: Data, periodic: bool) -> Prepared:
    st = os.stat(spec.file)
    key = (spec.file, st.st_mtime_ns, st.st_size, periodic, spec.terms, spec.select, spec.eval_mode)
    return _prepare_cached(*key, spec.upsample, spec.damping, data, spec.text())


@functools.lru_cache(maxsize=8)
def _prepare_cached(file, mtime_ns, size, periodic, terms, select, eval_mode, upsample, damping, data, text):
    values = data.values
    samples = tuple(int(n) for n in values.shape)
    m = periods(samples, periodic)
    series = math.prod(m)
    if eval_mode is None:
        small = terms is not None or (series <= DIRECT_MAX_TERMS and upsample is None)
        eval_mode = "direct" if small else "spline"
    damp = damping == "lanczos"
    free = _free_memory()
    if eval_mode == "direct" or terms is not None:
        _check_memory(series * PREPARE_BYTES_PER_TERM, free, text)
        ks, c = centred_coefficients(values, periodic)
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
    _check_memory(math.prod(n + 3 for n in q) * PREPARE_BYTES_PER_NODE, free, text)
    grid = values
    for axis in range(3):
        grid = _spline_axis(grid, axis, periodic, s, damp)
    grid = np.ascontiguousarray(grid)
    slope = tuple(float(np.abs(np.diff(grid, axis=a)).max()) for a in range(3))
    n_terms = int(np.count_nonzero(mask)) if terms is not None else math.prod(len(frequencies(k)) for k in m)
    return Prepared(SPLINE, periodic, samples, grid.shape, tuple(map(float, q)), 0, grid.ravel(), n_terms, s, slope)


def default_upsample(samples, periodic: bool) -> int:
    """The finest refinement in DEFAULT_UPSAMPLES whose spline grid has at most SPLINE_NODES nodes."""
    for s in DEFAULT_UPSAMPLES:
        if math.prod(s * (n if periodic else n - 1) + 3 for n in samples) <= SPLINE_NODES:
            return s
    return DEFAULT_UPSAMPLES[-1]


def _check_memory(need: int, free: int | None, text: str) -> None:
    if free is not None and need > free:
        raise FsurfError(
            f"{text} needs about {_gib(need)} of memory to prepare, and {_gib(free)} is free: "
            "use a lower upsample= or fewer terms="
        )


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
        header[BOUND] = self.gradient_bound  # for interval bounds (fsurf.interval.ifourier)
        return np.concatenate([header, pr.data])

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
        scale = np.array(self.scale)
        if pr.mode == SPLINE:
            return float(np.sqrt(np.sum((np.array(pr.slope) * scale) ** 2)))
        if pr.mode == DENSE:
            c = np.abs(pr.data[0::2] + 1j * pr.data[1::2]).reshape(pr.shape)
            k = np.meshgrid(*[pr.aux[a] + np.arange(pr.shape[a]) for a in range(3)], indexing="ij")
        else:
            rows = pr.data.reshape(-1, 5)
            c = np.abs(rows[:, 3] + 1j * rows[:, 4])
            k = [rows[:, a] + pr.aux[a] for a in range(3)]
        return float(np.sum(c * np.sqrt(sum((k[a] * scale[a]) ** 2 for a in range(3)))))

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
        _evaluate_points(self.block, 0, pts, out)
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


# ---- the compiled evaluator ---------------------------------------------------------------

# contract: fused multiply-adds. No other fast-math: NaN must stay NaN.
_jit = functools.partial(njit, nogil=True, error_model="numpy", fastmath={"contract"})
SIXTH = 1.0 / 6.0
# Unsigned offsets index the spline grid: numba then skips the negative-index
# wraparound, and the loads are about a third cheaper.
_U1, _U2 = np.uint64(1), np.uint64(2)


@_jit(inline="always")
def fourier_eval(p, off, x, y, z):
    """(f, ∂f/∂x, ∂f/∂y, ∂f/∂z) of the block at p[off:], at the world point (x, y, z).

    Inlined into each caller (the generated kernels): a test of the block's
    mode and one call that gets a borrowed view of `p`, so an evaluation counts
    no references to `p` (atomic updates that a render's threads would fight
    over; they cost about a third of a spline evaluation even on one thread).
    """
    mode = p[off + _MODE]
    q = _borrowed(p)  # passing p itself to a call would count references to it on every evaluation
    if mode == SPLINE:
        return _spline(q, off, x, y, z)
    if mode == DENSE:
        return _dense(q, off, x, y, z)
    return _sparse(q, off, x, y, z)


@intrinsic
def _borrowed(typingctx, array):
    """`array` without its reference count, for calls that only read it while the caller holds it."""

    def codegen(context, builder, signature, args):
        view = context.make_array(signature.args[0])(context, builder, args[0])
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        return view._getvalue()

    return array(array), codegen


@_jit(inline="always")
def _powers(table, start, n, k0, theta):
    """table[start + 2j : start + 2j + 2] = cos, sin of (k0 + j)θ for j < n: e^{ikθ} = (e^{iθ})^k."""
    c1, s1 = math.cos(theta), math.sin(theta)
    er, ei = 1.0, 0.0
    for k in range(int(max(-k0, k0 + n - 1)) + 1):
        if k0 <= k < k0 + n:
            j = start + 2 * int(k - k0)
            table[j], table[j + 1] = er, ei
        if k > 0 and k0 <= -k < k0 + n:
            j = start + 2 * int(-k - k0)
            table[j], table[j + 1] = er, -ei
        er, ei = er * c1 - ei * s1, er * s1 + ei * c1


@_jit(inline="always")
def _tables(p, off, x, y, z, mx, my, mz):
    """The per-axis exponentials at (x, y, z), one array: x's, then y's, then z's."""
    table = np.empty(2 * (mx + my + mz))
    _powers(table, 0, mx, p[off + _AUX], (x - p[off + _LO]) * p[off + _SCALE])
    _powers(table, 2 * mx, my, p[off + _AUX + 1], (y - p[off + _LO + 1]) * p[off + _SCALE + 1])
    _powers(table, 2 * (mx + my), mz, p[off + _AUX + 2], (z - p[off + _LO + 2]) * p[off + _SCALE + 2])
    return table


@_jit
def _dense(p, off, x, y, z):
    """The series block: nested sums over separable per-axis exponentials, in real arithmetic.

    f = Re Σ_a e_a Σ_b e_b Σ_c C_abc e_c, and ∂f/∂x = −Im Σ k_a (…) times the
    axis's scale; only the parts that reach the result are accumulated.
    """
    mx, my, mz = int(p[off + _SHAPE]), int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    kx0, ky0, kz0 = p[off + _AUX], p[off + _AUX + 1], p[off + _AUX + 2]
    table = _tables(p, off, x, y, z, mx, my, mz)
    zs = np.uint64(2 * (mx + my))
    f = gx = gy = gz = 0.0
    i = np.uint64(off + HEADER)
    for a in range(mx):
        rr = ri = yr = yi = zr = zi = 0.0  # Σ_b e_b (·), for f, ∂y and ∂z
        for b in range(my):
            sr = si = kr = ki = 0.0  # Σ_c C e_c and Σ_c k_c C e_c
            j = zs
            for c in range(mz):
                cr, ci = p[i], p[i + _U1]
                er, ei = table[j], table[j + _U1]
                tr = cr * er - ci * ei
                ti = cr * ei + ci * er
                sr += tr
                si += ti
                kr += (kz0 + c) * tr
                ki += (kz0 + c) * ti
                i += _U2
                j += _U2
            er, ei = table[2 * (mx + b)], table[2 * (mx + b) + 1]
            ur = er * sr - ei * si
            ui = er * si + ei * sr
            rr += ur
            ri += ui
            yr += (ky0 + b) * ur
            yi += (ky0 + b) * ui
            zr += er * kr - ei * ki
            zi += er * ki + ei * kr
        er, ei = table[2 * a], table[2 * a + 1]
        f += er * rr - ei * ri
        gx += (kx0 + a) * (er * ri + ei * rr)
        gy += er * yi + ei * yr
        gz += er * zi + ei * zr
    return f, -gx * p[off + _SCALE], -gy * p[off + _SCALE + 1], -gz * p[off + _SCALE + 2]


@_jit
def _sparse(p, off, x, y, z):
    """A truncated series: the kept terms, each a product of per-axis exponentials."""
    mx, my, mz = int(p[off + _SHAPE]), int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    kx0, ky0, kz0 = p[off + _AUX], p[off + _AUX + 1], p[off + _AUX + 2]
    table = _tables(p, off, x, y, z, mx, my, mz)
    f = gx = gy = gz = 0.0
    i = off + HEADER
    for _ in range(int(p[off + _COUNT])):
        a, b, c = int(p[i]), int(p[i + 1]), int(p[i + 2])
        ja, jb, jc = 2 * a, 2 * (mx + b), 2 * (mx + my + c)
        xr, xi = table[ja], table[ja + 1]
        yr, yi = table[jb], table[jb + 1]
        zr, zi = table[jc], table[jc + 1]
        cr, ci = p[i + 3], p[i + 4]
        ur, ui = cr * xr - ci * xi, cr * xi + ci * xr
        ur, ui = ur * yr - ui * yi, ur * yi + ui * yr
        tr, ti = ur * zr - ui * zi, ur * zi + ui * zr
        f += tr
        gx -= (kx0 + a) * ti
        gy -= (ky0 + b) * ti
        gz -= (kz0 + c) * ti
        i += 5
    return f, gx * p[off + _SCALE], gy * p[off + _SCALE + 1], gz * p[off + _SCALE + 2]


@_jit
def _fold(u, q, mirrored):
    """A fine-grid coordinate outside 0 ≤ u < q → (cell, t, dr/du), folded by the period (and mirror)."""
    period = 2.0 * q if mirrored else q
    r = u - math.floor(u / period) * period
    sign = 1.0
    if r > q:  # the mirrored half of the period
        r = period - r
        sign = -1.0
    j = min(max(int(r), 0), int(q) - 1)
    t = min(max(r - j, 0.0), 1.0)
    return j, t, sign


@_jit(inline="always")
def _cell(u, q, mirrored):
    """Fine-grid coordinate → (cell j in 0 … q−1, t in [0, 1], dr/du); inside the box needs no folding."""
    if 0.0 <= u < q:
        j = int(u)
        return j, u - j, 1.0
    return _fold(u, q, mirrored)


@_jit(inline="always")
def _weights(t):
    """Cubic B-spline weights at t in [0, 1] for nodes j−1 … j+2, and their derivatives."""
    s = 1.0 - t
    t2 = t * t
    t3 = t2 * t
    w = (
        s * s * s * SIXTH,
        (3.0 * t3 - 6.0 * t2 + 4.0) * SIXTH,
        (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) * SIXTH,
        t3 * SIXTH,
    )
    d = (-0.5 * s * s, 1.5 * t2 - 2.0 * t, -1.5 * t2 + t + 0.5, 0.5 * t2)
    return w, d


_VECTOR4 = ir.VectorType(ir.DoubleType(), 4)
_CONTRACT = ("contract",)  # fused multiply-adds where the machine has them; nothing else is reordered


@intrinsic
def _tricubic(typingctx, p, i, plane, row, wx, dx, wy, dy, wz, dz):
    """(f, ∂f/∂u, ∂f/∂v, ∂f/∂w) of the 4 × 4 × 4 nodes from p[i] (strides plane, row, 1) and per-axis weights.

    Written in LLVM vectors because numba does not run LLVM's SLP vectoriser:
    each of the 16 rows along z is one 4-wide load, summed over y with wy and
    dy, then over x with wx and dx (4-wide multiply-adds), and only the last
    step, over z with wz and dz, is horizontal. Nothing is bounds-checked: the
    caller's cell must have all 4 × 4 × 4 nodes in the block.
    """
    weights = types.UniTuple(types.float64, 4)
    sig = types.UniTuple(types.float64, 4)(p, types.intp, types.intp, types.intp, *(weights,) * 6)

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        start, plane_stride, row_stride = (
            context.cast(builder, v, t, types.intp) for v, t in zip(args[1:4], signature.args[1:4], strict=True)
        )
        wx_, dx_, wy_, dy_, wz_, dz_ = (cgutils.unpack_tuple(builder, t, 4) for t in args[4:])
        zero = ir.Constant(ir.IntType(32), 0)
        undefined = ir.Constant(_VECTOR4, ir.Undefined)
        broadcast = ir.Constant(ir.VectorType(ir.IntType(32), 4), [0, 0, 0, 0])

        def splat(value):
            return builder.shuffle_vector(builder.insert_element(undefined, value, zero), undefined, broadcast)

        def pairwise(terms):
            """terms[0] + … + terms[3] summed in pairs: a shorter chain of dependent operations."""
            first, second = (builder.fadd(terms[k], terms[k + 1], flags=_CONTRACT) for k in (0, 2))
            return builder.fadd(first, second, flags=_CONTRACT)

        def weighted_sum(weights, vectors):
            """Σ weights[k] · vectors[k] for 4-vectors: the weights broadcast."""
            return pairwise([builder.fmul(splat(w), v, flags=_CONTRACT) for w, v in zip(weights, vectors, strict=True)])

        def row(a, b):
            offset = builder.add(
                builder.mul(plane_stride, context.get_constant(types.intp, a)),
                builder.mul(row_stride, context.get_constant(types.intp, b)),
            )
            pointer = cgutils.gep_inbounds(builder, data, builder.add(start, offset))
            return builder.load(builder.bitcast(pointer, _VECTOR4.as_pointer()), align=8)

        planes = [[row(a, b) for b in range(4)] for a in range(4)]
        over_y = [weighted_sum(wy_, rows) for rows in planes]  # per x plane: Σ wy c and Σ dy c along z
        over_dy = [weighted_sum(dy_, rows) for rows in planes]
        value = weighted_sum(wx_, over_y)  # Σ wx wy c, Σ dx wy c, Σ wx dy c: 4-vectors along z
        along_x = weighted_sum(dx_, over_y)
        along_y = weighted_sum(wx_, over_dy)

        def dot(weights, vector):
            """Σ weights[k] · vector[k]: the one horizontal step."""
            elements = [builder.extract_element(vector, context.get_constant(types.int32, k)) for k in range(4)]
            return pairwise([builder.fmul(w, e, flags=_CONTRACT) for w, e in zip(weights, elements, strict=True)])

        out = (dot(wz_, value), dot(wz_, along_x), dot(wz_, along_y), dot(dz_, value))
        return context.make_tuple(builder, signature.return_type, out)

    return sig, codegen


@_jit
def _spline(p, off, x, y, z):
    """The tricubic B-spline of the resampled interpolant, with its analytic gradient.

    The grid holds nodes −1 … Q+1 on each axis, so a cell inside the box
    reads its 4 × 4 × 4 nodes without wrapping; only points outside fold.
    """
    sx, sy, sz = p[off + _SCALE], p[off + _SCALE + 1], p[off + _SCALE + 2]
    u, v, w = (x - p[off + _LO]) * sx, (y - p[off + _LO + 1]) * sy, (z - p[off + _LO + 2]) * sz
    if not (u - u == 0.0 and v - v == 0.0 and w - w == 0.0):
        return math.nan, math.nan, math.nan, math.nan
    mirrored = p[off + _MIRROR] != 0.0
    jx, tx, gx = _cell(u, p[off + _AUX], mirrored)
    jy, ty, gy = _cell(v, p[off + _AUX + 1], mirrored)
    jz, tz, gz = _cell(w, p[off + _AUX + 2], mirrored)
    ny, nz = int(p[off + _SHAPE + 1]), int(p[off + _SHAPE + 2])
    wx, dx = _weights(tx)
    wy, dy = _weights(ty)
    wz, dz = _weights(tz)
    i = off + HEADER + (jx * ny + jy) * nz + jz
    f, fx, fy, fz = _tricubic(p, i, ny * nz, nz, wx, dx, wy, dy, wz, dz)
    return f, fx * (gx * sx), fy * (gy * sy), fz * (gz * sz)


@_jit(cache=True)
def _evaluate_points(p, off, points, out):
    for n in range(points.shape[0]):
        f, fx, fy, fz = fourier_eval(p, off, points[n, 0], points[n, 1], points[n, 2])
        out[n, 0] = f
        out[n, 1] = fx
        out[n, 2] = fy
        out[n, 3] = fz


# ---- what the kernel generator needs ------------------------------------------------------


@dataclass(frozen=True)
class Call:
    """One distinct fourier term in a kernel: `q, qx, qy, qz = fourier_eval(p, ..., u, v, w)`."""

    spec: FourierSpec
    args: tuple  # (u, v, w), inner fourier terms already replaced by their symbols
    names: tuple[str, str, str, str]
    symbols: tuple


def extract(exprs: list, reserved=()) -> tuple[list, list[Call]]:
    """Each distinct fourier term and its derivatives in `exprs` → symbols, and the calls that set them.

    Calls come inner first (a term inside another's arguments is computed
    before it), then by their text, so the same equation gives the same code.
    """
    nodes = set()
    for e in exprs:
        nodes |= e.atoms(Fourier, FourierGradient)
    if not nodes:
        return list(exprs), []
    distinct = {Fourier(*(n.args if isinstance(n, Fourier) else n.args[1:])) for n in nodes}
    ordered = sorted(distinct, key=lambda n: (sum(len(a.atoms(Fourier)) for a in n.args[1:]), sympy.sstr(n)))
    prefix = "q"
    while any(str(name).startswith(prefix) for name in reserved):
        prefix += "_"
    mapping, calls = {}, []
    for j, node in enumerate(ordered):
        names = (f"{prefix}{j}", f"{prefix}{j}x", f"{prefix}{j}y", f"{prefix}{j}z")
        symbols = tuple(sympy.Dummy(n, real=True) for n in names)
        args = tuple(a.xreplace(mapping) for a in node.args[1:])
        calls.append(Call(node.spec, args, names, symbols))
        mapping[node] = symbols[0]
        for axis in range(3):
            mapping[FourierGradient(sympy.Integer(axis), *node.args)] = symbols[1 + axis]
    return [e.xreplace(mapping) for e in exprs], calls


def gradient_bound(expr: sympy.Expr, terms: dict[FourierSpec, FourierTerm]) -> float | None:
    """A bound on |∇F| when F is a constant plus numbers times fourier terms at (x, y, z), else None."""
    _, rest = expr.as_independent(*COORDINATES, as_Add=True)
    total = 0.0
    for part in sympy.Add.make_args(rest):
        coeff, node = part.as_coeff_Mul()
        if not (isinstance(node, Fourier) and tuple(node.args[1:]) == COORDINATES and node.spec in terms):
            return None
        total += abs(float(coeff)) * terms[node.spec].gradient_bound
    return total


# ---- making data: sampling an expression ----------------------------------------------------


def grid_axes(box: Box, shape, periodic: bool) -> list[np.ndarray]:
    """The sample coordinates along each axis, by the sampling convention in the module docstring."""
    axes = []
    for (lo, hi), n in zip(box, shape, strict=True):
        step = (hi - lo) / (n if periodic else n - 1)
        axes.append(lo + step * np.arange(n, dtype=np.float64))
    return axes


_surface_type = types.FunctionType(
    types.UniTuple(types.float64, 4)(types.float64, types.float64, types.float64, types.float64[::1])
)


def _sample_loop(surface, p, xs, ys, zs, out):
    for i in prange(xs.shape[0]):
        for j in range(ys.shape[0]):
            for k in range(zs.shape[0]):
                out[i, j, k] = surface(xs[i], ys[j], zs[k], p)[0]


@functools.cache
def _sampler():
    f8 = types.float64[::1]
    signature = types.void(_surface_type, f8, f8, f8, f8, types.float64[:, :, ::1])
    return compile_parallel(signature, _sample_loop)


def sample(surface, p: np.ndarray, box: Box, shape, periodic: bool) -> np.ndarray:
    """F of a compiled kernel at every grid node: the array `fsurf sample` writes."""
    xs, ys, zs = grid_axes(box, shape, periodic)
    free = _free_memory()
    if free is not None and 8 * math.prod(shape) > free:
        raise FsurfError(f"a {' × '.join(map(str, shape))} grid needs {_gib(8 * math.prod(shape))}; that is not free")
    out = np.empty(tuple(shape))
    _sampler()(surface, np.ascontiguousarray(p, dtype=np.float64), xs, ys, zs, out)
    return out


def save(path, data: np.ndarray, box: Box, periodic: bool) -> None:
    """Write samples atomically: .npz holds data, box and periodic; .npy holds the array only."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".npy"):
        raise FsurfError(f"write samples to a .npz (data, box, periodic) or .npy (data only) file, not '{path}'")
    folder = path.parent
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as fh:
            if suffix == ".npz":
                np.savez(fh, data=data, box=np.asarray(box, dtype=np.float64), periodic=np.asarray(bool(periodic)))
            else:
                np.save(fh, data)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    except OSError as err:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise FsurfError(f"cannot write '{path}': {err.strerror or err}") from None
