"""rays + interval kernel → per-ray [start, end] distances: the empty space no marcher need walk.

Empty-space skipping, the paper's "lower sampling rates for initial
approximations" made safe. Rays are taken in blocks of TILE×TILE (one box
bound serves them all). A block's range of t inside the box is cut into
CHUNKS pieces; the box that holds every block ray's points over a piece goes
to the interval kernel, and a piece whose bounds of F exclude 0 holds no
surface for any ray of the block (or F is undefined on all of it). From the
front, the first piece that may hold a surface is halved DEPTH times,
nearest half first, to find where the surface can first be; from the back,
the same finds where it can last be. The levels run coarse to fine (32×32,
16×16, then 8×8 blocks), each searching only what the last one left, so big
empty regions cost one coarse block and fine blocks are spent near the
surface; one parallel loop over the coarse blocks runs them all. Every ray
then marches only its [start, end] (start = inf: nothing to march). It runs
by default where it pays (`pays_off`): Fourier terms, and big images.

Safe by construction: the interval bounds are rounded outward and the boxes
widened by a few ulps, so a skipped stretch provably holds no root. Where
the bounds are loose (F varying fast across a block: a high-degree
polynomial, a Fourier term's Lipschitz bound) little is skipped and a block
costs a few interval evaluations. The kernel bounds F alone, which costs
2-3x less than F and its gradient; measured in bench/skip_empty.py.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
from numba import njit, prange, types

from fsurf import camera as cameras
from fsurf.errors import FsurfError
from fsurf.jitcache import Entry
from fsurf.kernels.cache import load_generated
from fsurf.kernels.inclusion import down, up
from fsurf.kernels.signatures import interval_type
from fsurf.march.rays import box_array, clip

# coarse to fine: blocks of TILE×TILE rays, their range of t cut into CHUNKS pieces, the first
# and last piece that may hold a surface halved DEPTH times; each level starts from the last one's
LEVELS = ((32, 32, 0), (16, 32, 0), (8, 32, 2))  # (TILE, CHUNKS, DEPTH); each TILE divides the one before
MIN_RAYS = 256 * 256  # elementary surfaces skip from this image size on (`pays_off`)
WIDEN = 4.0 * 2.0**-52  # relative widening of a box: covers the rounding of o + t d and of the clip

_jit = functools.partial(njit, nogil=True, error_model="numpy")


@_jit
def _may_hold(interval, params, ta, tb, olo, ohi, dlo, dhi, box):
    """Whether the interval kernel allows F = 0 anywhere in the box holding o + t d for every
    block ray (o in [olo, ohi], d in [dlo, dhi]) and t in [ta, tb], cut to the scene's box."""
    lo = np.empty(3)
    hi = np.empty(3)
    for c in range(3):
        a = min(ta * dlo[c], tb * dlo[c])
        b = max(ta * dhi[c], tb * dhi[c])
        lo[c] = olo[c] + a
        hi[c] = ohi[c] + b
        slack = WIDEN * (abs(olo[c]) + abs(ohi[c]) + abs(a) + abs(b))
        lo[c], hi[c] = down(lo[c] - slack), up(hi[c] + slack)
        if box[6] != 0.0:
            edge = WIDEN * (abs(box[c]) + abs(box[c + 3]))
            lo[c], hi[c] = max(lo[c], box[c] - edge), min(hi[c], box[c + 3] + edge)
            if lo[c] > hi[c]:
                return False  # the piece lies outside the box: no ray samples it
    r = interval(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], params)
    return r[0] <= 0.0 <= r[1]


@_jit
def _edge_piece(interval, params, ta, tb, olo, ohi, dlo, dhi, box, depth, from_back):
    """Where in [ta, tb] a surface may first (last, `from_back`) be, to 1/2^depth of it:
    (t, interval evals); t = nan when the whole piece provably holds none."""
    seg_a = np.empty(depth + 2)
    seg_b = np.empty(depth + 2)
    level = np.empty(depth + 2, dtype=np.int64)
    seg_a[0], seg_b[0], level[0] = ta, tb, 0
    n, evals = 1, 0
    while n > 0:
        n -= 1
        a, b, k = seg_a[n], seg_b[n], level[n]
        evals += 1
        if not _may_hold(interval, params, a, b, olo, ohi, dlo, dhi, box):
            continue
        if k == depth:
            return (b if from_back else a), evals
        m = 0.5 * (a + b)
        near_a, near_b, far_a, far_b = (m, b, a, m) if from_back else (a, m, m, b)
        seg_a[n], seg_b[n], level[n] = far_a, far_b, k + 1  # waits
        seg_a[n + 1], seg_b[n + 1], level[n + 1] = near_a, near_b, k + 1  # goes first
        n += 2
    return math.nan, evals


@_jit(inline="always")
def _piece(lo_t, hi_t, step, chunks, k, lo_s, hi_e):
    """The k-th of `chunks` pieces of [lo_t, hi_t], cut to [lo_s, hi_e] (empty: a > b)."""
    a = lo_t + k * step
    b = lo_t + (k + 1) * step if k < chunks - 1 else hi_t
    return max(a, lo_s), min(b, hi_e)


@_jit
def _block(interval, origins, directions, box, params, reach, i0, i1, j0, j1, chunks, depth, starts, ends, evals):
    """One block of rays, origins[i0:i1, j0:j1]: narrow each ray's [start, end] to what may hold a surface."""
    lo_t, hi_t = math.inf, -math.inf  # the block's range of t inside the box ...
    lo_s, hi_e = math.inf, -math.inf  # ... and what a coarser level left of it
    olo, ohi = np.full(3, math.inf), np.full(3, -math.inf)
    dlo, dhi = np.full(3, math.inf), np.full(3, -math.inf)
    for i in range(i0, i1):
        for j in range(j0, j1):
            o, d = origins[i, j], directions[i, j]
            t0, t1 = clip(o[0], o[1], o[2], d[0], d[1], d[2], box, reach)
            if t0 <= t1:
                lo_t, hi_t = min(lo_t, t0), max(hi_t, t1)
            t0, t1 = max(t0, starts[i, j]), min(t1, ends[i, j])
            if t0 <= t1:
                lo_s, hi_e = min(lo_s, t0), max(hi_e, t1)
            for c in range(3):
                olo[c], ohi[c] = min(olo[c], o[c]), max(ohi[c], o[c])
                dlo[c], dhi[c] = min(dlo[c], d[c]), max(dhi[c], d[c])
    start, end, used = math.inf, -math.inf, 0
    if lo_s <= hi_e:
        # pieces of a grid over the whole range, cut to what is left: the same resolution at every level
        step = (hi_t - lo_t) / chunks
        first = chunks
        for k in range(chunks):
            ta, tb = _piece(lo_t, hi_t, step, chunks, k, lo_s, hi_e)
            if ta <= tb:
                t, e = _edge_piece(interval, params, ta, tb, olo, ohi, dlo, dhi, box, depth, False)
                used += e
                if t == t:
                    start, first = t, k
                    break
        for k in range(chunks - 1, first - 1, -1):
            ta, tb = _piece(lo_t, hi_t, step, chunks, k, lo_s, hi_e)
            if ta <= tb:
                t, e = _edge_piece(interval, params, ta, tb, olo, ohi, dlo, dhi, box, depth, True)
                used += e
                if t == t:
                    end = t
                    break
    share = used / ((i1 - i0) * (j1 - j0))
    for i in range(i0, i1):
        for j in range(j0, j1):
            starts[i, j], ends[i, j] = max(starts[i, j], start), min(ends[i, j], end)
            evals[i, j] += share


def _tile_span(interval, origins, directions, box, params, settings, levels, starts, ends, evals):
    """All levels in one parallel loop over the coarsest blocks: each thread refines its own."""
    h, w = origins.shape[0], origins.shape[1]
    top = levels[0, 0]
    rows, cols = (h + top - 1) // top, (w + top - 1) // top
    for block in prange(rows * cols):
        bi0, bj0 = (block // cols) * top, (block % cols) * top
        bi1, bj1 = min(h, bi0 + top), min(w, bj0 + top)
        for level in range(levels.shape[0]):
            tile, chunks, depth = levels[level, 0], levels[level, 1], levels[level, 2]
            for i0 in range(bi0, bi1, tile):
                for j0 in range(bj0, bj1, tile):
                    i1, j1 = min(bi1, i0 + tile), min(bj1, j0 + tile)
                    _block(
                        interval, origins, directions, box, params, settings[4],
                        i0, i1, j0, j1, chunks, depth, starts, ends, evals,
                    )  # fmt: skip


def _signature():
    f8_3d, f8_2d, f8_1d = types.float64[:, :, ::1], types.float64[:, ::1], types.float64[::1]
    return types.void(interval_type, f8_3d, f8_3d, f8_1d, f8_1d, f8_1d, types.int64[:, ::1], f8_2d, f8_2d, f8_2d)


ENTRY = Entry("empty-space pre-pass", _tile_span, _signature, estimate_s=4.0)


def load() -> Callable:
    """The parallel pre-pass, compiled (or loaded from numba's cache) on first use."""
    return ENTRY.load()


def pays_off(expr, rays: int) -> bool:
    """Whether skipping saves more than it costs: where F has a fourier() term, or the image
    has at least MIN_RAYS pixels (`expr` None: an F known to have none, as a render plan's).

    A Fourier term's interval bound is one evaluation of its series (at the
    box's centre, ± its Lipschitz bound), about what a point evaluation costs,
    and the pre-pass saves 5-30 of those per ray: 4-7x faster at 128² and up.
    Elementary functions' bounds cost 10-60 point evaluations (every operation
    rounds outward); the steps saved repay that where blocks are narrow, in big
    images (0-40% faster at 256², 10-45% at 512²), and not in small ones (up to
    40% slower at 128², on the Barth sextic). bench/skip_empty.py measures it.
    """
    return rays >= MIN_RAYS or (expr is not None and _has_fourier(expr))


def _has_fourier(expr) -> bool:
    from fsurf.fourier.spec import Fourier  # (sympy: imported where F is at hand, not for a render plan's check)

    return bool(expr.atoms(Fourier))


def wanted(scene, expr) -> bool:
    """Whether the scene's rays get the pre-pass: `skip_empty` is on and it pays off (`pays_off`)
    and, for elementary F, the pre-pass is compiled for this machine already (`cold`)."""
    return scene.switch("skip_empty") and pays_off(expr, scene.width * scene.height) and not cold(expr)


def cold(expr) -> bool:
    """Whether the pre-pass would first have to be compiled for an F without fourier() terms.

    Compiling it takes seconds, once per machine; for elementary F it saves
    a fraction of a march that takes tenths of a second, so a machine's first
    render goes without it (and shows sooner). `fsurf warmup`, a certified
    render or a Fourier term's render compiles it, and from then on it runs.
    """
    return not ENTRY.cached() and not _has_fourier(expr)


def interval_kernel(scene, expr, parameters: tuple[str, ...]):
    """The interval kernel the pre-pass needs, or None where skipping is off (`set skip_empty=0`),
    does not pay off (`pays_off`) or F has a function with no interval bound; compiled (or
    loaded from the disk cache) only then. The pre-pass itself (`ENTRY`) loads on first use.

    It bounds F alone (its gradient bounds are 0): the pre-pass needs no more,
    and bounding ∇F too costs two to three times as much per box.
    """
    if not wanted(scene, expr):
        return None
    try:
        interval = _value_kernel(expr, tuple(parameters), scene.equation.text)
    except FsurfError:
        return None  # marching every ray from its box entry is always right
    return interval


def value_kernel(expr, parameters: tuple[str, ...], equation: str = ""):
    """The interval kernel of F alone (compiled, or loaded from the disk cache); FsurfError where F has no bounds."""
    return _value_kernel(expr, tuple(parameters), equation)


@functools.lru_cache(maxsize=64)
def _value_kernel(expr, parameters: tuple[str, ...], equation: str):
    """The interval kernel of F alone; remembered, as generating its source takes sympy a while."""
    import sympy

    from fsurf.kernels.interval import generate_source

    source = generate_source(expr, (sympy.S.Zero,) * 3, parameters, equation)
    return load_generated(source, "interval").interval


def tile_span(interval, params, origins, directions, bounds, settings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per ray: (start, end, interval evaluations) for rays shaped (H, W, 3) or (N, 3).

    Between its box entry and `start`, and between `end` and its box exit, no
    ray meets the surface; start = inf for rays whose block meets none.
    `interval evaluations` is each ray's share of its block's.
    """
    shape = origins.shape[:-1]
    o = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, shape[-1] if len(shape) > 1 else 1, 3)
    d = np.ascontiguousarray(directions, dtype=np.float64).reshape(o.shape)
    starts, ends, evals = np.full(o.shape[:2], -math.inf), np.full(o.shape[:2], math.inf), np.zeros(o.shape[:2])
    p, box, s = np.ascontiguousarray(params, dtype=np.float64), box_array(bounds), settings.array()
    load()(interval, o, d, box, p, s, np.array(LEVELS, dtype=np.int64), starts, ends, evals)
    return starts.reshape(shape), ends.reshape(shape), evals.reshape(shape)


def grid_span(interval, params, origins, directions, scene, window):
    """`tile_span` for a grid of rays: the scene's pixel centres in `window` (x0, y0, x1, y1; None: all).

    The blocks are those of the whole image: a window's partial blocks are
    bounded with all their rays, so a tile's spans, and so its pixels, are
    exactly the untiled render's. Rays that are not those pixel centres are
    blocked as they come (`tile_span`).
    """
    width, height, bounds, settings = scene.width, scene.height, scene.bounds, scene.march_settings()
    x0, y0, x1, y1 = window if window is not None else (0, 0, width, height)
    align = LEVELS[0][0]  # every level's block size divides the first's
    ax0, ay0 = x0 - x0 % align, y0 - y0 % align
    ax1, ay1 = min(width, -(-x1 // align) * align), min(height, -(-y1 // align) * align)
    if (ax0, ay0, ax1, ay1) == (x0, y0, x1, y1):
        return tile_span(interval, params, origins, directions, bounds, settings)
    all_o, all_d = cameras.rays(scene.camera, width, height, (0.5, 0.5), (ax0, ay0, ax1, ay1))
    crop = (slice(y0 - ay0, y1 - ay0), slice(x0 - ax0, x1 - ax0))
    if not (np.array_equal(all_o[crop], origins) and np.array_equal(all_d[crop], directions)):
        return tile_span(interval, params, origins, directions, bounds, settings)
    return tuple(a[crop] for a in tile_span(interval, params, all_o, all_d, bounds, settings))
