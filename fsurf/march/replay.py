"""one pixel's ray → every sample the marcher took on it: the march replayed in Python, for `:ray`.

The compiled marchers keep nothing but each ray's answer. To show how an
answer came about, this module runs the very same per-ray functions
(fsurf.march.robust's `_robust`, `_newton`, `_monotone` and the helpers they
call) as plain Python: numba keeps each compiled function's Python original
(`py_func`), and a copy of it whose global names lead to the Python
originals of its callees runs the same code, line for line, on the same
kernel (called from Python) and the same doubles. Only `at`, the one place a
marcher evaluates F, is swapped for one that also writes the sample down,
with the part of the marcher that asked for it (a step, the edge of F's
domain, a dip, the bracket's refinement). The compiled marchers are not
touched; arithmetic runs on NumPy doubles with IEEE rules (1/0 = inf), as
numba's does, so the replay ends where the render did, after as many
evaluations.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass, field

import numpy as np

from fsurf.march import rays, robust
from fsurf.march.rays import box_array

REPLAYED = ("robust", "newton", "monotone")  # the methods replayed here (others replay robust, and say so)


@dataclass(frozen=True)
class Sample:
    """One evaluation of F on the ray: its distance t, F there, ∇F·d there, and what asked for it."""

    t: float
    f: float
    slope: float
    kind: str  # "step", "edge", "dip" or "refine"


@dataclass
class Trace:
    """A ray's march: its segment [t0, t1] (the box, narrowed by empty-space skipping), every sample in order,
    the sign-change brackets it refined, and the first hit (t, ∇F) or None."""

    method: str
    t0: float
    t1: float
    samples: list[Sample] = field(default_factory=list)
    brackets: list[tuple[float, float]] = field(default_factory=list)
    hit: tuple[float, tuple[float, float, float]] | None = None

    @property
    def evals(self) -> int:
        return len(self.samples)


def _python(function, replaced: dict):
    """A copy of a numba function's Python original whose global names `replaced` lead elsewhere."""
    original = function.py_func
    scope = dict(original.__globals__)
    scope.update(replaced)
    return types.FunctionType(original.__code__, scope, original.__name__, original.__defaults__)


def _marchers(trace: Trace) -> dict:
    """The per-ray marchers as Python, each helper's evaluations recorded as its own kind of sample."""
    at = rays.at.py_func

    def recording(kind):
        def at_recorded(surface, ox, oy, oz, dx, dy, dz, t, p):
            f, gx, gy, gz, g = at(surface, ox, oy, oz, dx, dy, dz, t, p)
            f, gx, gy, gz, g = (np.float64(v) for v in (f, gx, gy, gz, g))
            trace.samples.append(Sample(float(t), float(f), float(g), kind))
            return f, gx, gy, gz, g

        return at_recorded

    finite = rays.finite.py_func
    plain = {"finite": finite}
    refine = _python(rays.refine, {**plain, "at": recording("refine")})

    def refine_recorded(surface, ox, oy, oz, dx, dy, dz, p, a, fa, ga, b, fb, gb, tol):
        trace.brackets.append((float(a), float(b)))
        return refine(surface, ox, oy, oz, dx, dy, dz, p, a, fa, ga, b, fb, gb, tol)

    edge = _python(robust._edge, {**plain, "at": recording("edge")})
    dip = _python(robust._dip, {**plain, "at": recording("dip")})
    helpers = {**plain, "at": recording("step"), "refine": refine_recorded, "_edge": edge, "_dip": dip}
    return {name: _python(getattr(robust, f"_{name}"), helpers) for name in REPLAYED}


def replay(surface, params, origin, direction, bounds, settings, method: str = "robust", span=None) -> Trace:
    """March one ray as the compiled `method` does, recording every sample.

    `surface` is the point kernel, `params` its array, `bounds` the scene's box,
    `settings` its MarchSettings; `span` (start, end) the empty-space pre-pass's
    narrowing of the ray (fsurf.march.skip), as the render had it.
    """
    method = method if method in REPLAYED else "robust"
    o = [np.float64(v) for v in origin]
    d = [np.float64(v) for v in direction]
    s = settings
    p = np.ascontiguousarray(params, dtype=np.float64)
    t0, t1 = rays.clip.py_func(*o, *d, box_array(bounds), np.float64(s.max_distance))
    start, end = span if span is not None else (-math.inf, math.inf)
    t0, t1 = max(t0, np.float64(start)), min(t1, np.float64(end))
    trace = Trace(method, float(t0), float(t1))
    if not t0 <= t1:
        return trace
    march = _marchers(trace)[method]
    with np.errstate(all="ignore"):
        if method == "robust":
            t, gx, gy, gz, _ = march(surface, *o, *d, p, t0, t1, s.min_step, s.max_step, s.tol, s.max_steps)
        elif method == "newton":
            t, gx, gy, gz, _ = march(surface, *o, *d, p, t0, t1, s.tol, s.max_steps)
        else:
            t, gx, gy, gz, _ = march(surface, *o, *d, p, t0, t1, s.min_step, s.max_step, s.max_steps)
    if math.isfinite(t):
        trace.hit = (float(t), (float(gx), float(gy), float(gz)))
    return trace


def curve(surface, params, origin, direction, t0: float, t1: float, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """F at n evenly spaced points of the ray between t0 and t1: what the samples are drawn against."""
    p = np.ascontiguousarray(params, dtype=np.float64)
    ts = np.linspace(t0, t1, n)
    with np.errstate(all="ignore"):
        fs = np.array([surface(*(np.asarray(origin) + t * np.asarray(direction)), p)[0] for t in ts])
    return ts, fs
