"""rays + packet kernel → first hits: the robust method with packets of rays stepped together.

fsurf.march.robust marches one ray at a time, and every sample is one call of
the point kernel. Here each thread steps LANES rays at once
(fsurf.march.lanes): every lane has its own t, and one packet kernel call
samples them all, so the kernel's vector loop runs over the packet. A ray's
march is written as a state machine whose every state ends in "sample at t
next": a forward step, an iterate of the bracket's refinement, a bisection
point inside a dip of |F|, the point just past a pole. So refinement and dips,
where a scalar march spends half its evaluations, are sampled in packets too;
only the domain edges (F stops being defined) are worked out one ray at a time
with the point kernel (`robust._edge`), as they are rare. A lane whose ray is
done takes the next ray of the thread's block at once; blocks are handed out
to threads in small chunks (numba's parallel chunk size), so threads stay
busy where the image is uneven.

Every rule is the robust marcher's (`robust._robust`, `rays.refine`,
`robust._dip`), step for step: with a packet kernel that computes exactly what
the point kernel computes (`fsurf.kernels.packet.generate_packet(...,
vector=False)`) the results equal the robust marcher's bit for bit, and with
the vecmath packet kernel they differ only by its rounding
(tests/march/test_packets.py).
"""

from __future__ import annotations

import functools
import math
import os
import re
from collections.abc import Callable

import numba
import numpy as np
from numba import njit, prange, types

from fsurf.jitcache import Entry, borrowing
from fsurf.kernels.signatures import packet_type, pointer, surface_type
from fsurf.march.lanes import LANES, admit, borrowed, borrowed_lanes, keep, lanes, move, sample
from fsurf.march.rays import (
    REFINE_ITERS,
    Hits,
    MarchSettings,
    RayBatch,
    at,
    clip,
    copy_row,
    finite,
    fixed_arguments,
    refine_step,
)
from fsurf.march.robust import DIP_ITERS, OVERSHOOT, TOUCH, _edge, turned_twice

BLOCK = 256  # rays a thread takes at a time: small, so that blocks can be handed out evenly
CHUNK_BLOCKS = 1  # blocks per hand-out (numba.set_parallel_chunksize): threads take work as they finish

_jit = functools.partial(njit, nogil=True, error_model="numpy")

# What a lane's next sample is for
_FIRST, _STEP, _JUMP, _DIP, _TOUCH, _REFINE, _REFINE_END = range(7)
_RUNNING, _HIT, _MISS, _RAN_OUT = 0, 1, 2, 3  # _RAN_OUT: a miss whose max_steps ran out first (`exhausted`)

# A lane's state, one row of a (LANES, FIELDS) array:
# the march (where it stands, its previous sample, the pole it approaches, its evaluations, its end, its ray),
_T, _F, _GX, _GY, _GZ, _G, _OK, _FP, _GP, _POLE, _CREEP, _EVALS, _T1, _RAY, _MODE = range(15)
# the forward sample under examination (tn …), and the end of the pair examined (tb …: tn, or a domain edge),
_TN, _FN, _NX, _NY, _NZ, _GN, _OKN, _TB, _FB, _GB = range(15, 25)
# a bracket's refinement (a, b and their F, the best point c with its F, F·d and ∇F, the iterations),
_A, _FA, _B, _FBR, _C, _FC, _GC, _CX, _CY, _CZ, _ITER, _HI, _FHI = range(25, 38)
# a dip's bisection (its ends at the start, the coarse width, the stage, the last midpoint and its sample),
_DTA, _DTB, _DFA, _DFB, _COARSE, _STAGE, _M, _FM, _MX, _MY, _MZ, _GM = range(38, 50)
# the hit, when there is one
_HT, _HX, _HY, _HZ = range(50, 54)
_FIELDS = 54


@_jit(inline="always")
def _next_t(s, k, min_step, max_step):
    """robust._robust's step: Newton's distance when heading towards the root, else the largest step;
    towards a pole (|∇F·d / F| rising), no further than |F / ∇F·d|."""
    t, f, g, fp, gp = s[k, _T], s[k, _F], s[k, _G], s[k, _FP], s[k, _GP]
    ok = s[k, _OK] != 0.0
    largest = s[k, _CREEP] if t < s[k, _POLE] else max_step
    step = largest
    if ok and f * g < 0.0:
        step = min(largest, max(min_step, -f / g * OVERSHOOT))
    elif ok and f * g > 0.0 and abs(g * fp) > abs(gp * f):
        step = min(largest, max(min_step, f / g))
    return min(t + step, s[k, _T1])


@_jit(inline="always")
def _step(s, k, min_step, max_step, max_steps):
    """March on from the state: the next forward sample, or a miss when the segment ran out (_MISS) or the
    steps did first (_RAN_OUT)."""
    if s[k, _EVALS] < max_steps and s[k, _T] < s[k, _T1]:
        s[k, _TN] = _next_t(s, k, min_step, max_step)
        s[k, _MODE] = _STEP
        return _RUNNING, s[k, _TN]
    return (_RAN_OUT if s[k, _T] < s[k, _T1] else _MISS), 0.0


@_jit(inline="always")
def _hit(s, k, t, gx, gy, gz):
    s[k, _HT], s[k, _HX], s[k, _HY], s[k, _HZ] = t, gx, gy, gz
    return _HIT, 0.0


@_jit(inline="always")
def _take_step(s, k, min_step, max_step, max_steps):
    """The plain end of an examination: the forward sample becomes the state, the state the previous sample."""
    s[k, _FP], s[k, _GP] = s[k, _F], s[k, _G]
    s[k, _T], s[k, _F], s[k, _GX], s[k, _GY], s[k, _GZ], s[k, _G] = (
        s[k, _TN],
        s[k, _FN],
        s[k, _NX],
        s[k, _NY],
        s[k, _NZ],
        s[k, _GN],
    )
    s[k, _OK] = s[k, _OKN]
    return _step(s, k, min_step, max_step, max_steps)


@_jit(inline="always")
def _start_refine(s, k, hi, fhi, ghi):
    """rays.refine on [t, hi]: start from the end where |F| is smaller."""
    s[k, _A], s[k, _FA], s[k, _B], s[k, _FBR], s[k, _HI], s[k, _FHI] = s[k, _T], s[k, _F], hi, fhi, hi, fhi
    if abs(s[k, _F]) < abs(fhi):
        s[k, _C], s[k, _FC], s[k, _GC] = s[k, _T], s[k, _F], s[k, _G]
    else:
        s[k, _C], s[k, _FC], s[k, _GC] = hi, fhi, ghi
    s[k, _CX] = s[k, _CY] = s[k, _CZ] = 0.0
    s[k, _ITER] = 0.0
    return _refine_next(s, k)


@_jit(inline="always")
def _refine_next(s, k):
    """The next iterate of rays.refine: Newton from c when it stays inside (a, b), else the midpoint."""
    a, b, gc = s[k, _A], s[k, _B], s[k, _GC]
    n = s[k, _C] - s[k, _FC] / gc if gc != 0.0 else math.nan
    if not (a < n < b):
        n = 0.5 * (a + b)
    s[k, _MODE] = _REFINE
    return _RUNNING, n


@_jit(forceinline=True)
def _refined(s, k, r, fr, rx, ry, rz, min_step, max_step, tol, max_steps):
    """After the refinement, as robust._robust: a root, a pole to creep up to, or a step past the pole."""
    t, f, fhi, hi = s[k, _T], s[k, _F], s[k, _FHI], s[k, _HI]
    if abs(fr) <= min(abs(f), abs(fhi)):
        return _hit(s, k, r, rx, ry, rz)
    pole, creep = s[k, _POLE], s[k, _CREEP]
    if not (t < pole and abs(r - pole) < creep) and r - t > 8.0 * tol:
        s[k, _POLE], s[k, _CREEP] = r, max(min_step, (r - t) / 8.0)
        return _step(s, k, min_step, max_step, max_steps)
    s[k, _POLE] = -math.inf
    tp = r + max(tol, 1e-6 * (hi - t))
    if tp < s[k, _TN]:
        s[k, _MODE] = _JUMP
        return _RUNNING, tp
    return _take_step(s, k, min_step, max_step, max_steps)


@_jit(forceinline=True)
def _examine(surface, ox, oy, oz, dx, dy, dz, p, s, k, min_step, max_step, tol, max_steps):
    """A forward sample that is not a plain step, as robust._robust examines it: a domain edge (worked out
    here with the point kernel), a zero, a dip to look into, or a sign change to refine."""
    tn, fn, nx, ny, nz, gn = s[k, _TN], s[k, _FN], s[k, _NX], s[k, _NY], s[k, _NZ], s[k, _GN]
    ok, okn = s[k, _OK] != 0.0, s[k, _OKN] != 0.0
    t, f, g = s[k, _T], s[k, _F], s[k, _G]
    tb, fb, bx, by, bz, gb = tn, fn, nx, ny, nz, gn
    if ok != okn:
        te, e = _edge(surface, ox, oy, oz, dx, dy, dz, p, tn if okn else t, t if okn else tn, tol)
        fe, ex, ey, ez, ge = at(surface, ox, oy, oz, dx, dy, dz, te, p)
        s[k, _EVALS] += e + 1
        if okn:  # entering the defined region: carry on from its edge
            s[k, _T], s[k, _F], s[k, _GX], s[k, _GY], s[k, _GZ], s[k, _G], s[k, _OK] = te, fe, ex, ey, ez, ge, 1.0
            if fe == 0.0:
                return _hit(s, k, te, ex, ey, ez)
            return _step(s, k, min_step, max_step, max_steps)
        tb, fb, bx, by, bz, gb = te, fe, ex, ey, ez, ge  # leaving it: examine the stretch up to the edge
    if ok:
        if fb == 0.0:
            return _hit(s, k, tb, bx, by, bz)
        if (f < 0.0) != (fb < 0.0):
            return _start_refine(s, k, tb, fb, gb)
        if (f < 0.0) == (g > 0.0) and (fb < 0.0) == (gb < 0.0):  # |F| dipped and turned back: look inside
            s[k, _DTA], s[k, _DTB], s[k, _DFA], s[k, _DFB] = t, tb, f, fb
            s[k, _A], s[k, _B] = t, tb
            s[k, _COARSE] = max(tol, 1e-4 * (tb - t))
            s[k, _STAGE] = s[k, _ITER] = 0.0
            s[k, _MODE] = _DIP
            return _RUNNING, 0.5 * (t + tb)
        if turned_twice(f, g, fb, gb):  # a bump, a dip or a pole between: march it finer
            finer = max(min_step, (tb - t) / 8.0)
            pole, creep = s[k, _POLE], s[k, _CREEP]
            if finer < (creep if t < pole else max_step) and tb - t > 8.0 * tol:
                s[k, _POLE], s[k, _CREEP] = (max(pole, tb) if t < pole else tb), finer
                return _step(s, k, min_step, max_step, max_steps)
    return _take_step(s, k, min_step, max_step, max_steps)


@_jit(forceinline=True)
def _after_dip_sample(s, k, fm, mx, my, mz, gm, min_step, max_step, tol, max_steps):
    """One bisection step of robust._dip at its midpoint m (= tq): walk down to the bottom of the dip."""
    m = 0.5 * (s[k, _A] + s[k, _B])
    fa = s[k, _DFA]
    s[k, _M], s[k, _FM], s[k, _MX], s[k, _MY], s[k, _MZ], s[k, _GM] = m, fm, mx, my, mz, gm
    s[k, _ITER] += 1.0
    if not finite(fm):
        return _take_step(s, k, min_step, max_step, max_steps)
    if (fm < 0.0) != (fa < 0.0):  # it crosses: refine [t, m]
        return _start_refine(s, k, m, fm, gm)
    if (gm < 0.0) == (fa < 0.0):
        s[k, _B] = m  # |F| already rising at m: the bottom is before it
    else:
        s[k, _A] = m
    a, b = s[k, _A], s[k, _B]
    stage = int(s[k, _STAGE])
    if not (b - a < (s[k, _COARSE] if stage == 0 else tol) or s[k, _ITER] >= DIP_ITERS * (stage + 1)):
        return _RUNNING, 0.5 * (a + b)
    # the end of a stage: the curvature of |F| from the far end, and what a double root would leave here
    ta, tb = s[k, _DTA], s[k, _DTB]
    far = max(m - ta, tb - m)
    curvature = (max(abs(fa), abs(s[k, _DFB])) - abs(fm)) / (far * far)
    if not abs(fm) <= TOUCH * curvature * (b - a) ** 2:
        return _take_step(s, k, min_step, max_step, max_steps)
    if stage == 0:
        s[k, _STAGE], s[k, _ITER] = 1.0, 0.0
        return _RUNNING, 0.5 * (a + b)
    s[k, _MODE] = _TOUCH  # a touch: ∇F vanishes at a double root itself; its direction next to it is the normal
    return _RUNNING, a


@_jit(forceinline=True)
def _after_refine_sample(s, k, n, fn, nx, ny, nz, gn, min_step, max_step, tol, max_steps):
    """One iterate of rays.refine at n (= tq): keep the bracket, stop as rays.refine stops."""
    s[k, _ITER] += 1.0
    s[k, _A], s[k, _FA], s[k, _B], s[k, _FBR], shrank, stop = refine_step(
        s[k, _A], s[k, _FA], s[k, _B], s[k, _FBR], s[k, _C], s[k, _FC], n, fn, tol
    )
    if finite(fn):
        s[k, _C], s[k, _FC], s[k, _GC], s[k, _CX], s[k, _CY], s[k, _CZ] = n, fn, gn if shrank else 0.0, nx, ny, nz
    if not stop and s[k, _ITER] < REFINE_ITERS:
        return _refine_next(s, k)
    if not finite(s[k, _FC]):  # nothing defined found: the bracket's start, sampled again for its gradient
        s[k, _C], s[k, _FC] = s[k, _A], s[k, _FA]
        s[k, _MODE] = _REFINE_END
        return _RUNNING, s[k, _A]
    return _refined(s, k, s[k, _C], s[k, _FC], s[k, _CX], s[k, _CY], s[k, _CZ], min_step, max_step, tol, max_steps)


@_jit(forceinline=True)
def _after(surface, ox, oy, oz, dx, dy, dz, p, s, k, tq, fq, qx, qy, qz, gq, min_step, max_step, tol, max_steps):
    """The lane's sample at tq is in: its state afterwards, and (_RUNNING, where to sample next), _HIT or _MISS."""
    s[k, _EVALS] += 1.0
    mode = int(s[k, _MODE])
    if mode == _STEP:
        s[k, _FN], s[k, _NX], s[k, _NY], s[k, _NZ], s[k, _GN] = fq, qx, qy, qz, gq
        s[k, _OKN] = 1.0 if finite(fq) else 0.0
        return _examine(surface, ox, oy, oz, dx, dy, dz, p, s, k, min_step, max_step, tol, max_steps)
    if mode == _FIRST or mode == _JUMP:  # the first sample, or the one just past a pole
        s[k, _T], s[k, _F], s[k, _GX], s[k, _GY], s[k, _GZ], s[k, _G] = tq, fq, qx, qy, qz, gq
        ok = finite(fq)
        s[k, _OK] = 1.0 if ok else 0.0
        if mode == _FIRST:
            s[k, _FP] = s[k, _GP] = math.nan
            s[k, _POLE], s[k, _CREEP] = -math.inf, max_step
            if ok and fq == 0.0:
                return _hit(s, k, tq, qx, qy, qz)
        return _step(s, k, min_step, max_step, max_steps)
    if mode == _REFINE:
        return _after_refine_sample(s, k, tq, fq, qx, qy, qz, gq, min_step, max_step, tol, max_steps)
    if mode == _DIP:
        return _after_dip_sample(s, k, fq, qx, qy, qz, gq, min_step, max_step, tol, max_steps)
    if mode == _TOUCH:
        return _hit(s, k, s[k, _M], qx, qy, qz)
    return _refined(s, k, s[k, _C], s[k, _FC], qx, qy, qz, min_step, max_step, tol, max_steps)  # _REFINE_END


@_jit(inline="always")
def _plain(s, k, fn, gn):
    """Whether a forward sample needs nothing but a step: as defined as the state, and if defined, of the same
    sign, not zero, no dip (|F| heading towards zero before it and away from zero at it), and no sign that F
    turned twice between (robust.turned_twice: a bump, a dip or a pole, which _examine marches finer)."""
    okn = finite(fn)
    ok = s[k, _OK] != 0.0
    if ok != okn:
        return False
    if not ok:
        return True
    f, g = s[k, _F], s[k, _G]
    if fn == 0.0 or (f < 0.0) != (fn < 0.0) or ((f < 0.0) == (g > 0.0) and (fn < 0.0) == (gn < 0.0)):
        return False
    return not turned_twice(f, g, fn, gn)


@borrowing
def _take(origins, directions, starts, ends, box, max_distance, i, last, lane, state, k, t_out, grad_out, evals_out,
          exhausted):  # fmt: skip
    """Put the next ray from i on (before `last`) whose segment is not empty in lane k; rays that miss the box
    are written as misses on the way. Returns (the ray after it, whether one was put in)."""
    while i < last:
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        t0, t1 = clip(ox, oy, oz, dx, dy, dz, box, max_distance)
        t0, t1 = max(t0, starts[i]), min(t1, ends[i])  # no surface outside [start, end] (fsurf.march.skip)
        if t0 <= t1:
            admit(lane, k, ox, oy, oz, dx, dy, dz, t0)
            state[k, _RAY], state[k, _T1], state[k, _EVALS], state[k, _MODE] = i, t1, 0.0, _FIRST
            return i + 1, True
        t_out[i] = math.inf
        grad_out[i, 0] = grad_out[i, 1] = grad_out[i, 2] = math.nan
        evals_out[i] = 0
        exhausted[i] = False
        i += 1
    return i, False


@_jit
def _march_block(surface, packet, origins, directions, starts, ends, box, p, settings, first, last,
                 t_out, grad_out, evals_out, exhausted):  # fmt: skip
    """Rays first … last−1, LANES at a time: one packet call samples every lane, then each lane's state moves
    on; a lane whose ray is done writes its answer and takes the next ray."""
    min_step, max_step, tol = settings[0], settings[1], settings[2]
    max_steps, max_distance = int(settings[3]), settings[4]
    owned = lanes(LANES)
    lane = borrowed_lanes(owned)  # passed to calls and indexed without counting references (see lanes.borrowed)
    ox, oy, oz, dx, dy, dz, tq, _, _, _, fq, qx, qy, qz, gq = lane
    state_owned = np.empty((LANES, _FIELDS))
    s = state = borrowed(state_owned)
    n, i = 0, first
    while n < LANES:
        i, taken = _take(origins, directions, starts, ends, box, max_distance, i, last, lane, state, n,
                         t_out, grad_out, evals_out, exhausted)  # fmt: skip
        if not taken:
            break
        n += 1
    while n > 0:
        sample(packet, p, lane, n)
        for k in range(n - 1, -1, -1):  # downwards: lanes above k have moved on already
            if int(s[k, _MODE]) == _STEP and _plain(s, k, fq[k], gq[k]):  # the common case, inline
                s[k, _EVALS] += 1.0
                s[k, _FP], s[k, _GP] = s[k, _F], s[k, _G]
                s[k, _T], s[k, _F], s[k, _GX], s[k, _GY], s[k, _GZ], s[k, _G] = tq[k], fq[k], qx[k], qy[k], qz[k], gq[k]
                status, tnext = _step(s, k, min_step, max_step, max_steps)
            else:
                status, tnext = _after(surface, ox[k], oy[k], oz[k], dx[k], dy[k], dz[k], p, s, k, tq[k], fq[k],
                                       qx[k], qy[k], qz[k], gq[k], min_step, max_step, tol, max_steps)  # fmt: skip
            if status == _RUNNING:
                tq[k] = tnext
                continue
            # -- done: write the ray's answer, and take the next ray into this lane (or the last lane's)
            r = int(s[k, _RAY])
            hit = status == _HIT
            t_out[r] = s[k, _HT] if hit else math.inf
            grad_out[r, 0] = s[k, _HX] if hit else math.nan
            grad_out[r, 1] = s[k, _HY] if hit else math.nan
            grad_out[r, 2] = s[k, _HZ] if hit else math.nan
            evals_out[r] = int(s[k, _EVALS])
            exhausted[r] = status == _RAN_OUT
            i, taken = _take(origins, directions, starts, ends, box, max_distance, i, last, lane, state, k,
                             t_out, grad_out, evals_out, exhausted)  # fmt: skip
            if not taken:
                n -= 1
                if k != n:
                    move(lane, n, k)
                    copy_row(state, k, state[n])
    keep(owned)  # the arrays the borrowed views point into live until here
    keep(state_owned)


def _march_packets(surface, packet, origins, directions, starts, ends, box, params, settings, block, t_out,
                   grad_out, evals_out, exhausted):  # fmt: skip
    n = origins.shape[0]
    for b in prange((n + block - 1) // block):
        _march_block(surface, packet, origins, directions, starts, ends, box, params, settings,
                     b * block, min(n, (b + 1) * block), t_out, grad_out, evals_out, exhausted)  # fmt: skip


def _signature():
    f8_2d, f8_1d = types.float64[:, ::1], types.float64[::1]
    return types.void(
        surface_type, packet_type, f8_2d, f8_2d, f8_1d, f8_1d, f8_1d, f8_1d, f8_1d, types.int64,
        f8_1d, f8_2d, types.int64[::1], types.boolean[::1],
    )  # fmt: skip


ENTRY = Entry("packet marcher", _march_packets, _signature, estimate_s=15.0)


def load() -> Callable:
    """The parallel entry point, compiled (or loaded from numba's cache) on first use."""
    return ENTRY.load()


def march(
    surface,
    packet,
    params: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    bounds,
    settings: MarchSettings,
    progress: Callable[[float], None] | None = None,
    span: tuple[np.ndarray, np.ndarray] | None = None,
) -> Hits:
    """March every ray by the robust method in packets; as fsurf.march.robust.march(..., "robust"), to rounding.

    `surface` is the point kernel (domain edges), `packet` the packet kernel
    (fsurf.kernels.packet) of the same F.
    """
    entry = load()
    rays = RayBatch(origins, directions)
    t, grad, evals, exhausted = rays.outputs()
    box, p, s = fixed_arguments(bounds, params, settings)
    starts, ends = rays.spans(span)
    o, d = rays.origins, rays.directions
    surface, packet = pointer(surface, surface_type), pointer(packet, packet_type)  # typed once, not at each call
    previous = numba.get_parallel_chunksize()
    numba.set_parallel_chunksize(CHUNK_BLOCKS)
    try:
        for c in rays.chunks(progress):
            entry(surface, packet, o[c], d[c], starts[c], ends[c], box, p, s, BLOCK, t[c], grad[c], evals[c],
                  exhausted[c])  # fmt: skip
    finally:
        numba.set_parallel_chunksize(previous)
    return rays.hits(t, grad, evals, exhausted)


def enabled() -> bool:
    """FSURF_PACKETS=0 turns the packet path off (robust marches one ray at a time, as before it)."""
    return os.environ.get("FSURF_PACKETS", "1") != "0"


# the vecmath calls that make a packet loop pay: without one (a polynomial, a rational F) the point kernel
# is a few ns and the packet marcher's bookkeeping costs more than the vector loop saves
_PAYING = re.compile(r"\bvm\.(sin|cos|exp|log|pow|atan|atan2|tanh)\(|\bfourier_packet\(")


def may_pay(expr) -> bool:
    """Cheap, before any packet code is generated: F calls a function vecmath speeds up, a power that is not an
    integer, or a fourier term. A polynomial (a long one included: its source is never generated here) does not."""
    import sympy

    from fsurf.fourier.spec import Fourier
    from fsurf.kernels.packet import VECTOR_FUNCTIONS

    if expr.atoms(Fourier, *VECTOR_FUNCTIONS):
        return True
    return any(not power.exp.is_Integer for power in expr.atoms(sympy.Pow))


def pays(source: str, kernel=None) -> bool:
    """Whether marching in packets pays for a packet kernel's `source`: some vecmath call or a fourier sum in its
    loop, and no fourier term of `kernel` (fsurf.kernels.surface.Kernel) a spline (a gather a point, no faster
    in packets: bench/RESULTS.md, kernel cost)."""
    from fsurf.fourier.evaluate import SPLINE

    loop = source.split("def surface_packet", 1)[-1]
    if kernel is not None and any(term.block[0] == SPLINE for term in kernel.fourier):
        return False
    return _PAYING.search(loop) is not None


def ready(expr, parameters: tuple[str, ...], equation: str = "", kernel=None, entry=None):
    """F's packet kernel (fsurf.kernels.packet.Packet) when the packet path can run now without compiling, else None.

    Ready means: the packet kernel is in memory or numba's disk cache, its
    loop vectorises (a loop of libm calls gains nothing over the point
    kernel) and `pays`, and the marcher that takes it (`entry`: this packet
    marcher by default, or the certified one's packet form) is compiled for
    this machine (`fsurf warmup` compiles it, about 40 s once; it is never
    compiled behind a render's back, as that would hold numba's compiler lock
    while the user waits for a new equation's point kernel). Asking never
    waits for a compile in progress (`compile_for_next_image`'s).
    """
    if not enabled():
        return None
    from fsurf.kernels import packet as packet_kernels

    if not (entry or ENTRY).cached() or _paying_source(expr, parameters, equation, kernel) is None:
        return None
    return packet_kernels.load_packet(expr, tuple(parameters), equation, compile=False)


def _paying_source(expr, parameters, equation: str, kernel=None) -> str | None:
    """F's packet source where marching in packets pays (`may_pay` first: generating the source is a cse of F)."""
    if not may_pay(expr):
        return None
    from fsurf.kernels import packet as packet_kernels

    made = packet_kernels.generated(expr, tuple(parameters), equation)
    return None if made.scalar_calls or not pays(made.source, kernel) else made.source


def plan_facts(expr, parameters, equation: str, kernel=None) -> dict | None:
    """What a render plan keeps of F's packet kernel (its cache name, for fsurf.kernels.plan.load_packet), where
    marching in packets pays; else None. Whether it is compiled is asked when the plan is read."""
    from fsurf.kernels.cache import digest

    source = _paying_source(expr, parameters, equation, kernel)
    return None if source is None else {"digest": digest(source)}


def compile_for_next_image(scene) -> bool:
    """Start compiling `scene`'s packet kernel in a worker thread when the packet path would use it; True if started.

    The REPL calls this after an image is shown: that image was marched one
    ray at a time with the point kernel (nothing was compiled for it beyond
    what it needed), and the next image of the same equation (a new view, a
    new parameter value) marches in packets once the kernel is ready, to the
    same pixels within tol (robust in this packet marcher, certified in its
    marcher's packet form). Nothing starts when FSURF_PACKETS=0, for the
    other methods, when the loop would not vectorise, or when the marcher
    that takes it is not compiled for this machine yet (`fsurf warmup`).
    """
    if not enabled() or scene.method not in ("robust", "certified"):
        return False
    if scene.method == "certified":
        from fsurf.march import frustum

        entry = frustum.PACKET_ENTRY
    else:
        entry = ENTRY
    if not entry.cached():
        return False
    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels import packet as packet_kernels

    equation = scene.equation
    expr = resolve_boxes(equation.expr, scene.bounds)
    if _paying_source(expr, equation.parameters, equation.text) is None:
        return False
    packet_kernels.compile_in_background(expr, tuple(equation.parameters), equation.text)
    return True
