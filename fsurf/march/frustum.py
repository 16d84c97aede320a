"""camera rays + point and pruned interval kernels → proven first hits, with interval work shared across rays.

`method="certified"`, the default. The image is cut into TOP×TOP tiles of
rays (a list of rays, (N, 3), is marched ray by ray: see `march`). A tile's rays over a range of
distance [ta, tb] form a frustum cell, held in the box of every tile ray's
points o + t d for t in [ta, tb] (the tile's directions bounded ray by ray,
widened past rounding, cut to the scene's box). One evaluation of the
interval kernel over that box serves every ray of the tile, as in Keeter's
MPR and Fidget's renderer; per tile, cells go coarse to fine and near to far:

- F's bounds over the cell exclude 0: no ray of the tile meets the surface
  there (culled);
- in cells of at most MONO_RAYS rays, the slope kernel also bounds ∇F·d;
  where it excludes 0 and F is bounded, F is monotone along every ray of the
  cell: each ray holds a root there exactly when F's sign differs at its
  ends, and Newton/bisection refines it to `tol` (a proven first root);
- otherwise the cell is cut: in depth while it is more than ASPECT (2.5)
  times as deep as it is wide, else into its four sub-tiles, so cells stay
  a little deeper than wide (as deep as wide took a fifth more time: more
  cells for bounds that rule out little more); the choices each box proves
  (fsurf.kernels.pruned: which branch of each min, max and abs wins) go to the cells
  inside it, whose kernels skip the losing branches;
- a cell of one ray is that ray's own to finish (fsurf.march.proven), inside the
  cells that may hold its root, with the choices of the last shared cell.

Each ray therefore passes over only stretches proven empty, and its hit is
proven to be the first root (or decided at `tol`: a tangential touch), or,
where a proof would take more than fsurf.march.proven.BUDGET interval evaluations,
answered by dense stepping and marked unproven (`status` UNPROVEN): a budget
that runs out never turns into a silent miss.

Threads take the tiles a few at a time, each the next few when it is done
(`_on_threads`): tiles cost what their part of the surface costs, so a
thread that drew cheap ones takes more, and no core waits for the other.
Where F has a packet kernel (fsurf.kernels.packet), the rays of monotone
cells do not finish one at a time: they wait in a queue (`_wait`) until
PACKET_RAYS have gathered or a later cell needs one of them, and `_flush`
samples the ends of all their stretches in one packet-kernel call, then each
refinement iterate of all of them in one (PACKET_ENTRY, the marcher compiled
for a packet kernel; the same answers to the packet kernel's rounding).
"""

from __future__ import annotations

import functools
import math
import queue
import threading
from collections.abc import Callable

import numba
import numpy as np
from numba import njit, types

from fsurf.jitcache import Entry, borrowing
from fsurf.kernels.inclusion import fdown as down
from fsurf.kernels.inclusion import fup as up
from fsurf.kernels.pruned import slope_type, value_type
from fsurf.kernels.signatures import packet_type, pointer, surface_type
from fsurf.march import proven
from fsurf.march.lanes import admit, lanes, sample
from fsurf.march.proven import HIT, STACK, TOUCH, UNPROVEN_EMPTY, UNPROVEN_HIT, monotone, near_zero
from fsurf.march.rays import (
    REFINE_ITERS,
    Hits,
    MarchSettings,
    at,
    box_array,
    clip,
    copy_row,
    finite,
    refine,
    refine_step,
)

TOP = 16  # rays per side of a top tile
MONO_RAYS = 64  # cells of at most this many rays are bounded with ∇F·d too (the slope kernel)
LEAF_RAYS = 4  # a cell of at most this many rays, not deeper than ASPECT times wide, is finished ray by ray
SWEEP_STEPS = 24  # Lipschitz steps a ray may take through a leaf cell before fsurf.march.proven takes over
SAFE = 1.0 - 2.0**-20  # Lipschitz steps are shortened by this factor, against rounding in |F|
ASPECT = 2.5  # a cell is cut in depth while it is deeper than ASPECT times its width (1.0, as deep as wide, took
# 1.1-1.4x the march time of the marched scenes of bench.hard_scenes and the eggcrate, with the same hits)
CELL_STACK = 512  # pending cells per tile
PACKET_RAYS = 64  # rays of monotone cells that wait to be sampled together (`_wait`), when F has a packet kernel
# At most this many tiles (an image), or rays (a list), per compiled call: threads take the next chunk when done,
# and Ctrl-C and progress are checked between chunks. Each call costs about 50 µs of Python under the GIL (its 21
# arguments typed, the cell counts summed): at 8 tiles a call, a 500² eggcrate's 128 calls took 4-5 ms of its
# 49 ms march (32 tiles: 45 ms).
CHUNK_TILES = 32
CHUNK_RAYS = 2048  # a list's rays may each take a proof of thousands of evaluations: Ctrl-C must not wait long

# each pixel's answer: how much of it is proven
PROVEN, DECIDED, UNPROVEN = 0, 1, 2  # DECIDED: a touch or a pole told apart at tol, not by a proof

_jit = functools.partial(njit, nogil=True, error_model="numpy")
WIDEN = 4.0 * 2.0**-52  # relative widening of a cell's box: covers the rounding of o + t d


# --- the tile's quadtree: which rays each node holds and their bounds ----------------------------


@borrowing
def _quadtree(rows, cols, o, d, rect, kids, bounds):
    """Nodes over a rows × cols block of rays: rectangles halved until one ray each, parents before children.

    Fills rect (i0, i1, j0, j1 per node), kids (first child and count) and
    bounds (the nodes' origins' and directions' lows and highs per axis:
    12 columns), each with at least 2 rows·cols + 8 rows; returns the count.
    """
    rect[0, 0], rect[0, 1], rect[0, 2], rect[0, 3] = 0, rows, 0, cols
    kids[0, 0], kids[0, 1] = 0, 0
    count = 1
    k = 0
    while k < count:
        i0, i1, j0, j1 = rect[k, 0], rect[k, 1], rect[k, 2], rect[k, 3]
        if (i1 - i0) * (j1 - j0) > 1:
            im = i0 + (i1 - i0 + 1) // 2
            jm = j0 + (j1 - j0 + 1) // 2
            kids[k, 0] = count
            for a0, a1 in ((i0, im), (im, i1)):
                for b0, b1 in ((j0, jm), (jm, j1)):
                    if a0 < a1 and b0 < b1:
                        rect[count, 0], rect[count, 1], rect[count, 2], rect[count, 3] = a0, a1, b0, b1
                        kids[count, 0], kids[count, 1] = 0, 0
                        count += 1
            kids[k, 1] = count - kids[k, 0]
        k += 1
    for k in range(count - 1, -1, -1):
        if kids[k, 1] == 0:
            r = rect[k, 0] * cols + rect[k, 2]
            for c in range(3):
                bounds[k, c], bounds[k, 3 + c] = o[r, c], o[r, c]
                bounds[k, 6 + c], bounds[k, 9 + c] = d[r, c], d[r, c]
        else:
            first = kids[k, 0]
            for c in range(12):
                bounds[k, c] = bounds[first, c]
            for q in range(first + 1, first + kids[k, 1]):
                for c in range(3):
                    bounds[k, c] = min(bounds[k, c], bounds[q, c])
                    bounds[k, 3 + c] = max(bounds[k, 3 + c], bounds[q, 3 + c])
                    bounds[k, 6 + c] = min(bounds[k, 6 + c], bounds[q, 6 + c])
                    bounds[k, 9 + c] = max(bounds[k, 9 + c], bounds[q, 9 + c])
    return count


@borrowing
def _cell_box(bounds, k, ta, tb, box, lo, hi):
    """The box of node k's rays' points for t in [ta, tb] (t ≥ 0), widened and cut to the scene's box,
    into lo and hi; False when it lies outside the scene's box."""
    for c in range(3):
        olo, ohi, dlo, dhi = bounds[k, c], bounds[k, 3 + c], bounds[k, 6 + c], bounds[k, 9 + c]
        a = min(ta * dlo, tb * dlo)
        b = max(ta * dhi, tb * dhi)
        slack = WIDEN * (abs(olo) + abs(ohi) + abs(a) + abs(b))
        lo[c] = down(olo + a - slack)
        hi[c] = up(ohi + b + slack)
        if box[6] != 0.0:
            edge = WIDEN * (abs(box[c]) + abs(box[c + 3]))
            lo[c], hi[c] = max(lo[c], box[c] - edge), min(hi[c], box[c + 3] + edge)
            if lo[c] > hi[c]:
                return False
    return True


# --- one tile --------------------------------------------------------------------------------

# columns of a tile's per-ray state: the segment in the box and |F|'s scale (fsurf.march.proven's `ends`), the
# last point evaluated (reused by the next cell), whether the ray is done, and whether it waits in the packet queue
T0, T1, SCALE, LAST_T, LAST_F, LAST_G, DONE, WAITING = range(8)
# columns of the per-ray work: point evaluations, own interval evaluations, shares of the cells' ones,
# and the length of the ray that shared cells proved empty (at the end: its share of the searched length)
POINT, OWN, SHARED, CULLED = range(4)
# what became of the cells of a tile, per level (cells of more than 64 rays, 17-64, 5-16, 2-4, 1): bounded by the
# value kernel, by the slope kernel, culled, proven monotone, finished ray by ray (leaves), cut
VALUE_CELLS, SLOPE_CELLS, CULLED_CELLS, MONOTONE_CELLS, LEAF_CELLS, CUT_CELLS = range(6)
LEVELS = (64, 16, 4, 1, 0)  # a cell of more rays than LEVELS[i] (and at most LEVELS[i - 1]) is on level i
# columns of the packet queue's record of each waiting ray (`_wait`): its monotone cell's stretch [a, b] with F and
# ∇F·d at its ends, which becomes rays.refine's bracket, then the bracket's best point c (F, ∇F·d, ∇F) and the
# evaluations; and of its slot: the ray, the lanes of its stretch's ends (-1: known), the row of its cell's choices
RA, RFA, RGA, RB, RFB, RGB, RC, RFC, RGC, RCX, RCY, RCZ, REVALS = range(13)
RECORD = 13
S_RAY, S_LANE_A, S_LANE_B, S_CELL = range(4)


@_jit
def _scratch(rays, nchoices):
    """A tile's working arrays, made once per compiled call for tiles of up to `rays` rays and reused by each:
    `_tile` then allocates nothing, and is compiled without reference counting (fsurf.jitcache.borrowing)."""
    nodes = 2 * rays + 8
    return (
        np.zeros((rays, 8)),  # the per-ray state (T0 … WAITING)
        np.empty((nodes, 4), dtype=np.int64),  # the quadtree: rect, kids, bounds
        np.empty((nodes, 2), dtype=np.int64),
        np.empty((nodes, 12)),
        np.empty(CELL_STACK, dtype=np.int64),  # the cell stack: node, depth range, choices
        np.empty(CELL_STACK),
        np.empty(CELL_STACK),
        np.zeros((CELL_STACK, nchoices), dtype=np.int8),
        np.zeros(nchoices, dtype=np.int8),  # the choices a cell's kernel proves
        np.empty(STACK),  # the per-ray solver's (fsurf.march.proven.solve)
        np.empty(STACK),
        np.zeros((STACK, nchoices), dtype=np.int8),
        np.zeros(nchoices, dtype=np.int8),
        np.empty(3),  # a cell's box
        np.empty(3),
        lanes(2 * rays),  # the packet queue (`_wait`): its points, two a ray at most
        np.empty((rays, 4), dtype=np.int64),  # its slots
        np.empty((rays, RECORD)),  # its rays' stretches and refinements
        np.empty(rays, dtype=np.int64),  # those still refining
        np.zeros((rays, nchoices), dtype=np.int8),  # the choices of their cells
        np.empty(rays, dtype=np.int64),  # the rays still searching in a cell (`_searching`)
    )


@borrowing
def _tile(surface, packet, value, slope, o, d, n, rows, box, p, tol, reach, nchoices, share, budget, shape, out_t,
          out_g, work, out_status, cells, scratch):  # fmt: skip
    """The first n rays of o, d (n, 3: one tile, `rows` rows of them one after another) into the out arrays.
    `scratch` is `_scratch`'s; `packet` the packet kernel of F (fsurf.kernels.packet), or None."""
    cols = n // rows
    mono_rays, leaf_rays, aspect, sweep = shape[0], shape[1], shape[2], int(shape[3])
    state, rect, kids, bounds, cell_k, cell_a, cell_b, cell_c, out_c = scratch[:9]
    seg_a, seg_b, seg_c, seg_out, lo, hi, lane, slot, record, refining, queue_c, live = scratch[9:]
    packing = packet is not None  # monotone cells' rays wait to be sampled in packets (`_wait`), else one at a time
    waiting, lanes_used, queued_cells = 0, 0, 0  # the packet queue: its rays, their points, their cells
    lo_all, hi_all = math.inf, -math.inf
    for r in range(n):
        t0, t1 = clip(o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], box, reach)
        state[r, T0], state[r, T1], state[r, SCALE] = t0, t1, -1.0
        state[r, LAST_T], state[r, DONE], state[r, WAITING] = math.nan, 0.0 if t0 <= t1 else 1.0, 0.0
        out_t[r], out_status[r] = math.inf, PROVEN
        out_g[r, 0], out_g[r, 1], out_g[r, 2] = math.nan, math.nan, math.nan
        work[r, POINT], work[r, OWN], work[r, SHARED], work[r, CULLED] = 0.0, 0.0, 0.0, 0.0
        if t0 <= t1:
            lo_all, hi_all = min(lo_all, t0), max(hi_all, t1)
    if not lo_all <= hi_all:
        return
    _quadtree(rows, cols, o, d, rect, kids, bounds)
    pixel = 0.0  # the angle between neighbouring rays: how wide a one-ray cell is, per unit of distance
    for c in range(3):
        pixel = max(pixel, (bounds[0, 9 + c] - bounds[0, 6 + c]) / max(1, max(rows, cols) - 1))
    cell_k[0], cell_a[0], cell_b[0] = 0, lo_all, hi_all
    for c in range(nchoices):
        cell_c[0, c] = 0  # the whole tile: no choice proven yet
    top = 1
    # the node whose searching rays `live` lists (-1: none), and what `_searching` found there: while the cells
    # since were only culled or cut, no ray changed, and the node's next cell need not look at its rays again
    scanned, active, min0, max0, min1, max1, every = -1, 0, math.inf, -math.inf, math.inf, -math.inf, False
    while top > 0:
        top -= 1
        k, ta, tb = cell_k[top], cell_a[top], cell_b[top]
        i0, i1, j0, j1 = rect[k, 0], rect[k, 1], rect[k, 2], rect[k, 3]
        # -- the rays still searching in this cell, and the part of [ta, tb] they cover
        if not (k == scanned and every and max0 <= tb and min1 >= ta):  # (else: the same rays, none waiting)
            active, min0, max0, min1, max1, every, queued = _searching(state, i0, i1, j0, j1, cols, ta, tb, live)
            scanned = k
            if queued:  # one of them waits in the packet queue, for a nearer stretch: those answers first
                _flush(surface, packet, slope, o, d, p, tol, state, queue_c, seg_a, seg_b, seg_c, seg_out, budget,
                       out_t, out_g, work, out_status, lane, slot, record, refining, waiting, lanes_used)  # fmt: skip
                waiting, lanes_used, queued_cells = 0, 0, 0
                active, min0, max0, min1, max1, every, queued = _searching(state, i0, i1, j0, j1, cols, ta, tb, live)
        if active == 0:
            continue
        ta, tb = max(ta, min0), min(tb, max1)
        if not share:
            scanned = -1
            for q in range(active):
                r = live[q]
                a, b = max(ta, state[r, T0]), min(tb, state[r, T1])
                _ray(surface, slope, o, d, p, r, a, b, tol, state, cell_c[top], seg_a, seg_b, seg_c,
                     seg_out, budget, out_t, out_g, work, out_status)  # fmt: skip
            continue
        # -- the cell's bounds, shared by its rays
        if not _cell_box(bounds, k, ta, tb, box, lo, hi):
            continue
        width = pixel * tb
        for c in range(3):
            width = max(width, tb * (bounds[k, 9 + c] - bounds[k, 6 + c]) + bounds[k, 3 + c] - bounds[k, c])
        deep = tb - ta > aspect * width and tb - ta > 16.0 * tol
        rays = (i1 - i0) * (j1 - j0)
        leaf = rays <= leaf_rays and not deep
        level = 0
        while rays <= LEVELS[level]:
            level += 1
        if rays <= mono_rays:
            cells[level, SLOPE_CELLS] += 1
            flo, fhi, slo, shi = slope(
                lo[0], hi[0], lo[1], hi[1], lo[2], hi[2],
                bounds[k, 6], bounds[k, 9], bounds[k, 7], bounds[k, 10], bounds[k, 8], bounds[k, 11],
                p, cell_c[top], out_c,
            )  # fmt: skip
        else:
            cells[level, VALUE_CELLS] += 1
            flo, fhi = value(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], p, cell_c[top], out_c)
            slo, shi = -math.inf, math.inf
        culled = not (flo <= 0.0 <= fhi)
        mono = not culled and monotone(flo, fhi, slo, shi)
        # a bound on |dF/dt| along every ray of the cell, where F is finite there (no pole): Lipschitz steps
        steep = max(abs(slo), abs(shi)) if -math.inf < flo and fhi < math.inf else math.inf
        if mono or (leaf and not culled):
            scanned = -1  # its rays change (they wait in the queue, or finish)
        if mono and packing:  # its rays join the packet queue, which is sampled when full (or as they are needed)
            if waiting > 0 and waiting + active > PACKET_RAYS:
                _flush(surface, packet, slope, o, d, p, tol, state, queue_c, seg_a, seg_b, seg_c, seg_out, budget,
                       out_t, out_g, work, out_status, lane, slot, record, refining, waiting, lanes_used)  # fmt: skip
                waiting, lanes_used, queued_cells = 0, 0, 0
            copy_row(queue_c, queued_cells, out_c)
            queued_cells += 1
        shared = 1.0 / active  # each searching ray's share of the cell's interval evaluation
        for q in range(active):
            r = live[q]
            work[r, SHARED] += shared
            a, b = max(ta, state[r, T0]), min(tb, state[r, T1])
            if culled:
                work[r, CULLED] += b - a
                # F has the cell's sign at b (where it is defined): the next cell need not evaluate it
                known = flo > 0.0 or fhi < 0.0
                state[r, LAST_T] = b if known else math.nan
                state[r, LAST_F], state[r, LAST_G] = math.copysign(math.inf, flo), math.nan
            elif mono and packing:
                waiting, lanes_used = _wait(o, d, r, a, b, state, lane, slot, record, waiting, lanes_used,
                                            queued_cells - 1)  # fmt: skip
            elif mono:
                _monotone_ray(surface, slope, o, d, p, r, a, b, tol, state, out_c, seg_a, seg_b, seg_c,
                              seg_out, budget, out_t, out_g, work, out_status)  # fmt: skip
            elif leaf:
                _lipschitz_ray(surface, slope, o, d, p, r, a, b, tol, steep, sweep, state, out_c, seg_a,
                               seg_b, seg_c, seg_out, budget, out_t, out_g, work, out_status)  # fmt: skip
        if culled or mono or leaf:
            cells[level, CULLED_CELLS if culled else (MONOTONE_CELLS if mono else LEAF_CELLS)] += 1
            continue
        cells[level, CUT_CELLS] += 1
        # -- cut the cell: in depth while it is deeper than ASPECT times its width, else into its sub-tiles
        if top + 8 > CELL_STACK:
            # (a stack this deep needs a tile far larger than TOP²): its rays go on alone, which is always safe
            scanned = -1
            for q in range(active):
                r = live[q]
                a, b = max(ta, state[r, T0]), min(tb, state[r, T1])
                _ray(surface, slope, o, d, p, r, a, b, tol, state, out_c, seg_a, seg_b, seg_c, seg_out,
                     budget, out_t, out_g, work, out_status)  # fmt: skip
            continue
        if deep or kids[k, 1] == 0:
            m = 0.5 * (ta + tb)
            for a, b in ((m, tb), (ta, m)):  # the far half waits, the near half goes first
                cell_k[top], cell_a[top], cell_b[top] = k, a, b
                copy_row(cell_c, top, out_c)
                top += 1
        else:
            # into the sub-tiles, and in depth too when theirs would be too deep (an octree's step):
            # the far halves wait, the near ones go first
            m = 0.5 * (ta + tb) if tb - ta > aspect * 0.5 * width and tb - ta > 16.0 * tol else tb
            for a, b in ((m, tb), (ta, m)):
                if a < b:
                    for q in range(kids[k, 0] + kids[k, 1] - 1, kids[k, 0] - 1, -1):
                        cell_k[top], cell_a[top], cell_b[top] = q, a, b
                        copy_row(cell_c, top, out_c)
                        top += 1
    if waiting > 0:
        _flush(surface, packet, slope, o, d, p, tol, state, queue_c, seg_a, seg_b, seg_c, seg_out, budget, out_t,
               out_g, work, out_status, lane, slot, record, refining, waiting, lanes_used)  # fmt: skip
    for r in range(n):
        searched = min(out_t[r], state[r, T1]) - state[r, T0]
        work[r, CULLED] = min(1.0, work[r, CULLED] / searched) if searched > 0.0 else 0.0


@borrowing
def _finish(r, kind, t, gx, gy, gz, state, out_t, out_g, out_status):
    """Record what one stretch of ray r came to; a hit ends its search."""
    if kind == UNPROVEN_EMPTY or kind == UNPROVEN_HIT:
        out_status[r] = UNPROVEN
    elif kind == TOUCH and out_status[r] == PROVEN:
        out_status[r] = DECIDED
    if kind == HIT or kind == TOUCH or kind == UNPROVEN_HIT:
        state[r, DONE] = 1.0
        out_t[r] = t
        out_g[r, 0], out_g[r, 1], out_g[r, 2] = gx, gy, gz


@borrowing
def _ray(surface, slope, o, d, p, r, a, b, tol, state, choices, seg_a, seg_b, seg_c, seg_out, budget, out_t, out_g,
         work, out_status):  # fmt: skip
    """Ray r's own proof on [a, b] (fsurf.march.proven), within what is left of its budget."""
    left = max(1, budget - int(work[r, OWN]))
    kind, t, gx, gy, gz, pe, ie, _ = proven.solve(
        surface, slope, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], p, a, b, tol, state[r, T0 : SCALE + 1],
        choices, seg_a, seg_b, seg_c, seg_out, left,
    )  # fmt: skip
    work[r, POINT] += pe
    work[r, OWN] += ie
    state[r, LAST_T] = math.nan
    _finish(r, kind, t, gx, gy, gz, state, out_t, out_g, out_status)


@_jit(inline="always")
def _start(surface, o, d, p, r, a, state, work, known):
    """F and ∇F·d at a, reused from the last cell when it ended there. Where that cell was culled only F's
    sign is known: ±inf stands for it, accepted when `known` (a bracket needs no more), else evaluated."""
    if state[r, LAST_T] == a and (known or finite(state[r, LAST_F])):
        return state[r, LAST_F], state[r, LAST_G]
    fa, _, _, _, ga = at(surface, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], a, p)
    work[r, POINT] += 1.0
    return fa, ga


# what a stretch of a ray where F is monotone holds, from F at its ends (`_verdict`)
AT_A, AT_B, BRACKET, EMPTY, SOLVE = range(5)


@_jit(inline="always")
def _verdict(fa, fb, gb, tol):
    """A root at a or b, one inside (a sign change to refine), none, or the ray's own proof to decide
    (SOLVE: F undefined at an end, or within tol of zero at b, where a double root may sit). fa may be ±inf:
    only its sign known (the cell before was culled)."""
    if fa == fa and finite(fb):
        if fa == 0.0:
            return AT_A
        if fb == 0.0:
            return AT_B
        if (fa < 0.0) != (fb < 0.0):
            return BRACKET
        if not near_zero(fb, gb, tol):
            return EMPTY
    return SOLVE


@borrowing
def _monotone_ray(surface, slope, o, d, p, r, a, b, tol, state, choices, seg_a, seg_b, seg_c, seg_out, budget, out_t,
                  out_g, work, out_status):  # fmt: skip
    """Ray r on [a, b], where F is proven monotone along it: a root exactly where the ends' signs differ."""
    ox, oy, oz, dx, dy, dz = o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2]
    fa, ga = _start(surface, o, d, p, r, a, state, work, True)
    fb, bx, by, bz, gb = at(surface, ox, oy, oz, dx, dy, dz, b, p)
    work[r, POINT] += 1.0
    state[r, LAST_T], state[r, LAST_F], state[r, LAST_G] = b, fb, gb
    verdict = _verdict(fa, fb, gb, tol)
    if verdict == AT_A:
        _, ax, ay, az, _ = at(surface, ox, oy, oz, dx, dy, dz, a, p)
        work[r, POINT] += 1.0
        _finish(r, HIT, a, ax, ay, az, state, out_t, out_g, out_status)
    elif verdict == AT_B:
        _finish(r, HIT, b, bx, by, bz, state, out_t, out_g, out_status)
    elif verdict == BRACKET:
        t, _, tx, ty, tz, e = refine(surface, ox, oy, oz, dx, dy, dz, p, a, fa, ga, b, fb, gb, tol)
        work[r, POINT] += e
        _finish(r, HIT, t, tx, ty, tz, state, out_t, out_g, out_status)
    elif verdict == SOLVE:
        _ray(surface, slope, o, d, p, r, a, b, tol, state, choices, seg_a, seg_b, seg_c, seg_out, budget, out_t,
             out_g, work, out_status)  # fmt: skip


@_jit(inline="always")
def _searching(state, i0, i1, j0, j1, cols, ta, tb, live):
    """Of a cell's rays, how many still search in [ta, tb] (listed in `live`); the least and greatest T0 and
    T1 of those (the part of [ta, tb] they cover is [max(ta, least T0), min(tb, greatest T1)]); whether every
    ray of the cell that is not done searches there (none lies outside [ta, tb]); and whether one of them waits
    in the packet queue. (T0 and T1 of a ray not done are numbers, never NaN.)"""
    active, queued, every = 0, False, True
    min0, max0, min1, max1 = math.inf, -math.inf, math.inf, -math.inf
    for i in range(i0, i1):
        for j in range(j0, j1):
            r = i * cols + j
            if state[r, DONE] == 0.0:
                t0, t1 = state[r, T0], state[r, T1]
                if t0 <= tb and t1 >= ta:
                    live[active] = r
                    active += 1
                    min0, max0 = t0 if t0 < min0 else min0, t0 if t0 > max0 else max0
                    min1, max1 = t1 if t1 < min1 else min1, t1 if t1 > max1 else max1
                    queued = queued or state[r, WAITING] != 0.0
                else:
                    every = False
    return active, min0, max0, min1, max1, every, queued


@_jit(inline="always")
def _wait(o, d, r, a, b, state, lane, slot, record, waiting, lanes_used, cell):
    """Ray r's stretch [a, b] of a monotone cell (whose choices are row `cell`) joins the packet queue: the points
    of its ends that are not known from the cell before become lanes. Returns the queue's new counts."""
    m, n = waiting, lanes_used
    slot[m, S_RAY], slot[m, S_LANE_A], slot[m, S_CELL] = r, -1, cell
    record[m, RA], record[m, RB] = a, b
    if state[r, LAST_T] == a:  # (F's sign alone, ±inf, is enough here: `_start`'s `known`)
        record[m, RFA], record[m, RGA] = state[r, LAST_F], state[r, LAST_G]
    else:
        slot[m, S_LANE_A] = n
        admit(lane, n, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], a)
        n += 1
    slot[m, S_LANE_B] = n
    admit(lane, n, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], b)
    state[r, WAITING] = 1.0
    return m + 1, n + 1


@borrowing
def _flush(surface, packet, slope, o, d, p, tol, state, queue_c, seg_a, seg_b, seg_c, seg_out, budget, out_t, out_g,
           work, out_status, lane, slot, record, refining, waiting, lanes_used):  # fmt: skip
    """`_monotone_ray` for every ray in the packet queue, their samples taken together by the packet kernel.

    Rays of monotone cells wait there (`_wait`) until PACKET_RAYS of them
    have gathered, or a cell of one of them is next: the ends of all their
    stretches are one packet, then each iterate of all their refinements is
    one. Each ray's cells are still taken in its own order, and the rules
    are `_monotone_ray`'s and rays.refine's step for step, so the answers
    differ from the point kernel's only by the packet kernel's rounding
    (fsurf.kernels.vecmath).
    """
    if packet is None:
        return
    sample(packet, p, lane, lanes_used)
    f, gx, gy, gz, g = lane[10], lane[11], lane[12], lane[13], lane[14]
    count = 0  # the rays whose stretch holds a sign change: their refinements go on together
    for q in range(waiting):
        r, ka, kb, a, b = slot[q, S_RAY], slot[q, S_LANE_A], slot[q, S_LANE_B], record[q, RA], record[q, RB]
        state[r, WAITING] = 0.0
        if ka >= 0:
            record[q, RFA], record[q, RGA] = f[ka], g[ka]
            work[r, POINT] += 1.0
        fa, ga, fb, gb = record[q, RFA], record[q, RGA], f[kb], g[kb]
        work[r, POINT] += 1.0
        state[r, LAST_T], state[r, LAST_F], state[r, LAST_G] = b, fb, gb
        verdict = _verdict(fa, fb, gb, tol)
        if verdict == AT_A and ka >= 0:
            _finish(r, HIT, a, gx[ka], gy[ka], gz[ka], state, out_t, out_g, out_status)
        elif verdict == AT_A:  # (F at a came from the cell before, without its gradient)
            _, ax, ay, az, _ = at(surface, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], a, p)
            work[r, POINT] += 1.0
            _finish(r, HIT, a, ax, ay, az, state, out_t, out_g, out_status)
        elif verdict == AT_B:
            _finish(r, HIT, b, gx[kb], gy[kb], gz[kb], state, out_t, out_g, out_status)
        elif verdict == BRACKET:  # rays.refine's start: from the end where |F| is smaller
            record[q, RFB], record[q, RGB] = fb, gb
            near_a = abs(fa) < abs(fb)
            record[q, RC], record[q, RFC], record[q, RGC] = (a, fa, ga) if near_a else (b, fb, gb)
            record[q, RCX], record[q, RCY], record[q, RCZ], record[q, REVALS] = 0.0, 0.0, 0.0, 0.0
            refining[count] = q
            count += 1
        elif verdict == SOLVE:
            _ray(surface, slope, o, d, p, r, a, b, tol, state, queue_c[slot[q, S_CELL]], seg_a, seg_b, seg_c,
                 seg_out, budget, out_t, out_g, work, out_status)  # fmt: skip
    # -- the refinements, an iterate of each in one packet: rays.refine's rules (the points formed as `at` forms them)
    ts, xs, ys, zs = lane[6], lane[7], lane[8], lane[9]
    for _ in range(REFINE_ITERS):
        if count == 0:
            return
        for k in range(count):
            q, r = refining[k], slot[refining[k], S_RAY]
            gc = record[q, RGC]
            t = record[q, RC] - record[q, RFC] / gc if gc != 0.0 else math.nan
            if not (record[q, RA] < t < record[q, RB]):
                t = 0.5 * (record[q, RA] + record[q, RB])
            ts[k], xs[k], ys[k], zs[k] = t, o[r, 0] + t * d[r, 0], o[r, 1] + t * d[r, 1], o[r, 2] + t * d[r, 2]
        packet(xs[:count], ys[:count], zs[:count], p, f[:count], gx[:count], gy[:count], gz[:count])
        going = 0
        for k in range(count):
            q, t, fn = refining[k], ts[k], f[k]
            record[q, REVALS] += 1.0
            record[q, RA], record[q, RFA], record[q, RB], record[q, RFB], shrank, stop = refine_step(
                record[q, RA], record[q, RFA], record[q, RB], record[q, RFB], record[q, RC], record[q, RFC], t, fn, tol
            )
            if finite(fn):
                r = slot[q, S_RAY]
                gn = gx[k] * d[r, 0] + gy[k] * d[r, 1] + gz[k] * d[r, 2] if shrank else 0.0
                record[q, RC], record[q, RFC], record[q, RGC] = t, fn, gn
                record[q, RCX], record[q, RCY], record[q, RCZ] = gx[k], gy[k], gz[k]
            if stop:
                _refined(surface, o, d, p, slot[q, S_RAY], q, record, state, out_t, out_g, work, out_status)
            else:
                refining[going] = q
                going += 1
        count = going
    for k in range(count):  # the iterations ran out: the best point so far, as rays.refine ends
        q = refining[k]
        _refined(surface, o, d, p, slot[q, S_RAY], q, record, state, out_t, out_g, work, out_status)


@borrowing
def _refined(surface, o, d, p, r, q, record, state, out_t, out_g, work, out_status):
    """Ray r's refinement (record row q) is over: its hit at the best point, as rays.refine returns it."""
    c, cx, cy, cz = record[q, RC], record[q, RCX], record[q, RCY], record[q, RCZ]
    if record[q, REVALS] == 0.0 or not finite(record[q, RFC]):
        c = record[q, RA]
        _, cx, cy, cz, _ = at(surface, o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2], c, p)
        work[r, POINT] += 1.0
    work[r, POINT] += record[q, REVALS]
    _finish(r, HIT, c, cx, cy, cz, state, out_t, out_g, out_status)


@borrowing
def _lipschitz_ray(surface, slope, o, d, p, r, a, b, tol, steep, sweep, state, choices, seg_a, seg_b, seg_c, seg_out,
                   budget, out_t, out_g, work, out_status):  # fmt: skip
    """Ray r on [a, b], where |dF/dt| ≤ `steep` along it (the cell's bound): point steps that prove emptiness.

    A point where |F| = f rules out (t − f/steep, t + f/steep): from both ends
    first, then forward from a (sphere tracing with a proven bound). When
    Newton's step says a root is near, the ray's own slope bound over the
    stretch up to just past it proves the root unique (monotone) in one
    interval evaluation. What the steps cannot finish goes to fsurf.march.proven.
    """
    ox, oy, oz, dx, dy, dz = o[r, 0], o[r, 1], o[r, 2], d[r, 0], d[r, 1], d[r, 2]
    fa, ga = _start(surface, o, d, p, r, a, state, work, False)
    fb, _, _, _, gb = at(surface, ox, oy, oz, dx, dy, dz, b, p)
    work[r, POINT] += 1.0
    state[r, LAST_T], state[r, LAST_F], state[r, LAST_G] = b, fb, gb
    if not (finite(fa) and finite(fb) and 0.0 < steep < math.inf) or fa == 0.0:
        _ray(surface, slope, o, d, p, r, a, b, tol, state, choices, seg_a, seg_b, seg_c, seg_out, budget, out_t,
             out_g, work, out_status)  # fmt: skip
        return
    end = b - abs(fb) / steep * SAFE  # (end, b] holds no root
    t, f, g = a, fa, ga
    tried = math.inf  # the predicted distance of the last failed attempt at a proof by monotonicity
    for _ in range(sweep):
        step = abs(f) / steep * SAFE
        if t + step >= end:
            if (f < 0.0) != (fb < 0.0):
                break  # the bounds disagree with the signs (rounding at a root): let the solver decide
            return  # [a, b] holds no root
        if f * g < 0.0:
            ahead = -f / g  # Newton: a root about this far ahead
            if ahead < 0.5 * tried and t + 2.0 * ahead < b and ahead < 8.0 * step:
                u = t + 2.0 * ahead
                flo, fhi, slo, shi = proven.bound(slope, ox, oy, oz, dx, dy, dz, p, t, u, choices, seg_out)
                work[r, OWN] += 1.0
                if monotone(flo, fhi, slo, shi):
                    fu, _, _, _, gu = at(surface, ox, oy, oz, dx, dy, dz, u, p)
                    work[r, POINT] += 1.0
                    if finite(fu) and (fu < 0.0) != (f < 0.0):
                        root, _, rx, ry, rz, e = refine(surface, ox, oy, oz, dx, dy, dz, p, t, f, g, u, fu, gu, tol)
                        work[r, POINT] += e
                        _finish(r, HIT, root, rx, ry, rz, state, out_t, out_g, out_status)
                        return
                    if finite(fu) and fu != 0.0:
                        t, f, g = u, fu, gu  # monotone without a sign change: no root up to u
                        continue
                elif not (flo <= 0.0 <= fhi):
                    f, _, _, _, g = at(surface, ox, oy, oz, dx, dy, dz, u, p)
                    t = u
                    work[r, POINT] += 1.0
                    continue
                tried = ahead
        t += step
        f, _, _, _, g = at(surface, ox, oy, oz, dx, dy, dz, t, p)
        work[r, POINT] += 1.0
        if not finite(f) or f == 0.0 or (f < 0.0) != (fa < 0.0):
            break  # (only rounding can make F change sign within a proven step): the solver decides
    _ray(surface, slope, o, d, p, r, t, b, tol, state, choices, seg_a, seg_b, seg_c, seg_out, budget, out_t, out_g,
         work, out_status)  # fmt: skip


# --- every tile, in parallel -------------------------------------------------------------------


def _march_tiles(surface, packet, value, slope, origins, directions, tiles, tile_rows, tile_cols, box, params, settings,
                 nchoices, share, budget, shape, t_out, grad_out, work_out, status_out, cells):  # fmt: skip
    """The tiles listed (indices into the grid of tile_rows × tile_cols tiles over the rays), in turn."""
    h, w = origins.shape[0], origins.shape[1]
    per_row = (w + tile_cols - 1) // tile_cols
    tol, reach = settings[2], settings[4]
    most = tile_rows * tile_cols
    o, d, t, g = np.empty((most, 3)), np.empty((most, 3)), np.empty(most), np.empty((most, 3))
    work, status, scratch = np.empty((most, 4)), np.empty(most, dtype=np.int8), _scratch(most, nchoices)
    for q in range(tiles.shape[0]):
        tile = tiles[q]
        i0, j0 = (tile // per_row) * tile_rows, (tile % per_row) * tile_cols
        i1, j1 = min(h, i0 + tile_rows), min(w, j0 + tile_cols)
        rows, n = i1 - i0, (i1 - i0) * (j1 - j0)
        for i in range(i0, i1):
            for j in range(j0, j1):
                r = (i - i0) * (j1 - j0) + (j - j0)
                for c in range(3):
                    o[r, c], d[r, c] = origins[i, j, c], directions[i, j, c]
        _tile(surface, packet, value, slope, o, d, n, rows, box, params, tol, reach, nchoices, share, budget, shape, t,
              g, work, status, cells[q], scratch)  # fmt: skip
        for i in range(i0, i1):
            for j in range(j0, j1):
                r = (i - i0) * (j1 - j0) + (j - j0)
                t_out[i, j], status_out[i, j] = t[r], status[r]
                for c in range(3):
                    grad_out[i, j, c] = g[r, c]
                for c in range(4):
                    work_out[i, j, c] = work[r, c]


def _signature(packet=types.none):
    f8_3d, f8_2d, f8_1d, i8_1d = types.float64[:, :, ::1], types.float64[:, ::1], types.float64[::1], types.int64[::1]
    return types.void(
        surface_type, packet, value_type, slope_type, f8_3d, f8_3d, i8_1d, types.int64, types.int64, f8_1d, f8_1d,
        f8_1d, types.int64, types.boolean, types.int64, f8_1d, f8_2d, f8_3d, f8_3d, types.int8[:, ::1],
        types.int64[:, :, ::1],
    )  # fmt: skip


ENTRY = Entry("certified marcher", _march_tiles, _signature, estimate_s=35.0, parallel=False)
# the same, with monotone cells' rays sampled in packets by F's packet kernel (fsurf.kernels.packet)
PACKET_ENTRY = Entry(
    "certified marcher in packets", _march_tiles, lambda: _signature(packet_type), estimate_s=40.0, parallel=False
)


def load(packets: bool = False) -> Callable:
    """The marcher (`packets`: the one that takes a packet kernel), compiled or loaded from numba's cache."""
    return (PACKET_ENTRY if packets else ENTRY).load()


def hierarchy() -> np.ndarray:
    """The hierarchy's shape as the compiled code reads it (at each call: benchmarks may change the constants)."""
    return np.array([MONO_RAYS, LEAF_RAYS, ASPECT, SWEEP_STEPS], dtype=np.float64)


def budget(settings: MarchSettings) -> int:
    """Interval evaluations a ray may spend on proofs: proven.BUDGET, or fewer where `set max_steps` asks."""
    return max(1, min(proven.BUDGET, settings.max_steps))


def _on_threads(chunks: list, march_chunk: Callable, threads: int, progress: Callable[[float], None] | None) -> None:
    """march_chunk(chunk) for every chunk, on `threads` threads that each take the next chunk when done.

    The compiled marcher releases the GIL, so the threads march side by side.
    Ctrl-C (KeyboardInterrupt in this thread) lets each thread finish its
    chunk, takes no more, and goes on up; so does a thread's error.
    """
    done = 0
    if threads <= 1 or len(chunks) <= 1:
        for chunk in chunks:
            march_chunk(chunk)
            done += 1
            if progress is not None:
                progress(done / len(chunks))
        return
    pending, finished, stop = queue.SimpleQueue(), queue.SimpleQueue(), threading.Event()
    for chunk in chunks:
        pending.put(chunk)

    def work():
        try:
            while not stop.is_set():
                try:
                    chunk = pending.get_nowait()
                except queue.Empty:
                    return
                march_chunk(chunk)
                finished.put(None)
        except BaseException as error:  # noqa: BLE001 — handed to the caller's thread
            stop.set()
            finished.put(error)

    workers = [threading.Thread(target=work, name=f"fsurf-march-{k}", daemon=True) for k in range(threads)]
    for worker in workers:
        worker.start()
    try:
        while done < len(chunks):
            try:
                message = finished.get(timeout=0.1)
            except queue.Empty:  # (a thread may have said it finished just after the wait gave up)
                if any(worker.is_alive() for worker in workers) or not finished.empty():
                    continue
                raise RuntimeError("fsurf's marcher threads ended before the march") from None
            if message is not None:
                raise message
            done += 1
            if progress is not None:
                progress(done / len(chunks))
    finally:
        stop.set()
        for worker in workers:
            worker.join()


CELL_FIGURES = ("value_bounded", "slope_bounded", "culled", "monotone", "finished_per_ray", "cut")


def march(
    surface,
    kernels,
    params: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    bounds,
    settings: MarchSettings,
    progress: Callable[[float], None] | None = None,
    share: bool = True,
    packet=None,
) -> Hits:
    """March rays shaped (H, W, 3) (an image: tiles of TOP × TOP) or (N, 3) (each ray alone).

    `kernels` are the equation's pruned kernels (fsurf.kernels.pruned);
    `packet`, where given, F's packet kernel (fsurf.kernels.packet), which
    samples the rays of monotone cells together (the same hits to its rounding). A
    list of rays (supersamples, the polynomial solver's fallbacks) comes in an
    order that depends on who asks (a window, a selection of pixels), and a
    ray's answer depends on the cells it shared; so each of those rays is its
    own one-ray tile and proves its own segment (as with `share=False`:
    `set skip_empty=0`), and its answer is the same whoever asks. Tiles go to
    the compiled marcher CHUNK_TILES (or CHUNK_RAYS) at a time, so Ctrl-C (KeyboardInterrupt)
    stops a render between calls and `progress` hears the fraction done.
    The calls run on numba's number of threads (numba.set_num_threads,
    NUMBA_NUM_THREADS), each thread taking the next chunk when it is done
    with one (`_on_threads`).

    The Hits carry `proof` (PROVEN, DECIDED or UNPROVEN per ray),
    `interval_evals` (own ones plus shares of the shared cells'),
    `shared_evals` (those shares alone), `culled` (the share of each ray's
    searched length that shared cells proved empty) and `cells` (per level:
    CELL_FIGURES).
    """
    entry = load(packet is not None)
    shape = origins.shape[:-1]
    grid = origins.ndim == 3
    o = np.ascontiguousarray(origins if grid else origins.reshape(-1, 1, 3), dtype=np.float64)
    d = np.ascontiguousarray(directions if grid else directions.reshape(-1, 1, 3), dtype=np.float64)
    share = share and grid
    h, w = o.shape[:2]
    tile_rows, tile_cols = (TOP, TOP) if grid else (1, 1)
    count = (-(-h // tile_rows)) * (-(-w // tile_cols))
    t, grad = np.empty((h, w)), np.empty((h, w, 3))
    work, status = np.empty((h, w, 4)), np.empty((h, w), dtype=np.int8)
    cells = np.zeros((len(LEVELS), 6), dtype=np.int64)
    box, p, s = box_array(bounds), np.ascontiguousarray(params, dtype=np.float64), settings.array()
    threads = numba.get_num_threads()
    # a few chunks per thread at least, so that a thread that drew cheap tiles takes more
    chunk = max(1, min(CHUNK_TILES if grid else CHUNK_RAYS, count // (8 * threads)))
    chunks = [np.arange(start, min(count, start + chunk), dtype=np.int64) for start in range(0, count, chunk)]
    shape_now, depth_budget = hierarchy(), budget(settings)
    cells_lock = threading.Lock()
    # the kernels typed and addressed once, not converted by numba at each of the calls (fsurf.kernels.signatures)
    surface, packet = pointer(surface, surface_type), pointer(packet, packet_type)
    value, slope = pointer(kernels.value, value_type), pointer(kernels.slope, slope_type)

    def march_chunk(tiles):
        counts = np.zeros((len(tiles), len(LEVELS), 6), dtype=np.int64)
        entry(surface, packet, value, slope, o, d, tiles, tile_rows, tile_cols, box, p, s,
              kernels.choices, share, depth_budget, shape_now, t, grad, work, status, counts)  # fmt: skip
        with cells_lock:
            cells[...] += counts.sum(axis=0)

    _on_threads(chunks, march_chunk, threads, progress)
    t, grad, work, status = t.reshape(shape), grad.reshape(*shape, 3), work.reshape(*shape, 4), status.reshape(shape)
    hits = Hits(t, grad, np.rint(work[..., POINT]).astype(np.int64))
    hits.interval_evals = work[..., OWN] + work[..., SHARED]
    hits.shared_evals = work[..., SHARED]
    hits.culled = work[..., CULLED]
    hits.proof = status.astype(np.uint8)
    hits.certified = status == PROVEN  # (read where t is finite: hits proven the first root)
    hits.cells = cells
    return hits


def grid_march(surface, kernels, params, origins, directions, scene, window, progress=None, share=True,
               packet=None) -> Hits:  # fmt: skip
    """`march` for a grid of rays: the scene's pixel centres in `window` (x0, y0, x1, y1; None: all).

    Tiles are those of the whole image: a window's partial tiles are marched
    with all their rays, so a window's pixels are exactly the untiled render's
    (a ray's answer depends on the cells it shared). Rays that are not those
    pixel centres are tiled as they come (`march`).
    """
    from fsurf import camera as cameras

    width, height, bounds, settings = scene.width, scene.height, scene.bounds, scene.march_settings()
    x0, y0, x1, y1 = window if window is not None else (0, 0, width, height)
    ax0, ay0 = x0 - x0 % TOP, y0 - y0 % TOP
    ax1, ay1 = min(width, -(-x1 // TOP) * TOP), min(height, -(-y1 // TOP) * TOP)
    if (ax0, ay0, ax1, ay1) == (x0, y0, x1, y1):
        return march(surface, kernels, params, origins, directions, bounds, settings, progress, share, packet)
    all_o, all_d = cameras.rays(scene.camera, width, height, (0.5, 0.5), (ax0, ay0, ax1, ay1))
    crop = (slice(y0 - ay0, y1 - ay0), slice(x0 - ax0, x1 - ax0))
    if not (np.array_equal(all_o[crop], origins) and np.array_equal(all_d[crop], directions)):
        return march(surface, kernels, params, origins, directions, bounds, settings, progress, share, packet)
    m = march(surface, kernels, params, all_o, all_d, bounds, settings, progress, share, packet)
    for name in ("t", "grad", "evals", "interval_evals", "shared_evals", "culled", "proof", "certified"):
        setattr(m, name, np.ascontiguousarray(getattr(m, name)[crop]))
    return m
