"""hard scenes → each method's missed first hits against a dense reference march, and its march time, side by side.

`python -m bench.hard_scenes [--size N] [--repeats N] [--scenes a,b] [--quick] [--timing]`

The scenes where marching goes wrong: gyroid lattices cut by a sphere or a
box (thin walls at 20-30 periods across the scene), a CSG difference (a
sphere minus three cylinders: min/max creases), and published high-degree
algebraic surfaces with many singular points (Barth's sextic; SURFER's
"Vielesing" nonic, from the IMAGINARY SURFER gallery, record_vielesing.jsurf).
Every method marches the same rays; the reference is a dense float64
fixed-step march of the same equation written out by hand in Python
(compiled by numba, nothing of fsurf's), at DENSE_STEP of the scene size,
the first sign change bisected to the last bit. A pixel's first hit is
missed when the reference finds a root more than MISS_TOL of the scene size
before the method's answer (or the method answers no hit); "earlier" counts
the other way round (a root the dense march stepped over, or a false hit).

Methods: `robust`; `old certified`, the per-ray interval bisection marcher
the default replaced (bench/baselines/bisection.py, run directly on the
rays); `certified`, the default (fsurf.frustum; polynomials first go to the
exact solver, its fallback rays to the frustum marcher). Times are the
median march seconds of `--repeats` renders timed in turns after a warm-up.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

import fsurf

DENSE_STEP = 1e-4  # the reference's step, as a share of the scene size (the box diagonal)
MISS_TOL = 1e-6  # a method's hit this much (of the scene size) beyond the reference's is a missed first hit
REFINE = 80  # bisections of the reference's first sign change: to the last bit


# --- the scenes, with their fields written out for the reference ------------------------------


@njit(inline="always")
def _lattice30(x, y, z):
    g = math.sin(30 * x) * math.cos(30 * y) + math.sin(30 * y) * math.cos(30 * z) + math.sin(30 * z) * math.cos(30 * x)
    return max(math.sqrt(x * x + y * y + z * z) * 30 - 25, abs(g) - 0.2)


@njit(inline="always")
def _lattice20(x, y, z):
    g = math.sin(20 * x) * math.cos(20 * y) + math.sin(20 * y) * math.cos(20 * z) + math.sin(20 * z) * math.cos(20 * x)
    return max(math.sqrt(x * x + y * y + z * z) - 0.8, abs(g) - 0.3)


@njit(inline="always")
def _lattice_box(x, y, z):
    waves = math.cos(20 * x) + math.cos(20 * y) + math.cos(20 * z)
    return max(max(abs(x), max(abs(y), abs(z))) - 0.8, abs(waves) - 0.4)


@njit(inline="always")
def _csg(x, y, z):
    return max(x * x + y * y + z * z - 1, -min(min(y * y + z * z, x * x + z * z), x * x + y * y) + 0.25)


PHI = (1 + math.sqrt(5)) / 2


@njit(inline="always")
def _barth(x, y, z):
    p2 = PHI * PHI
    r = x * x + y * y + z * z - 1
    return 4 * (p2 * x * x - y * y) * (p2 * y * y - z * z) * (p2 * z * z - x * x) - (1 + 2 * PHI) * r * r


@njit(inline="always")
def _vielesing(x, y, z):
    x2, y2 = x * x, y * y
    return (
        x**9 - 36 * x**7 * y2 + 126 * x**5 * y2**2 - 84 * x**3 * y2**3 + 9 * x * y2**4 + 64 * z**9
        - 9 * x**8 + 126 * x**6 * y2 - 126 * x2 * y2**3 + 9 * y2**4 + 27 * x**7 - 27 * x**5 * y2
        - 135 * x**3 * y2**2 - 81 * x * y2**3 - 144 * z**7 - 21 * x**6 - 225 * x**4 * y2 + 45 * x2 * y2**2
        - 39 * y2**3 - 36 * x**5 + 72 * x**3 * y2 + 108 * x * y2**2 + 108 * z**5 + 54 * x**4 + 108 * x2 * y2
        + 54 * y2**2 + 9 * x**3 - 27 * x * y2 - 30 * z**3 - 27 * x2 - 27 * y2 + 2.25 * z + 4.25
    )  # fmt: skip


VIELESING = (
    "x^9 - 36 x^7 y^2 + 126 x^5 y^4 - 84 x^3 y^6 + 9 x y^8 + 64 z^9 - 9 x^8 + 126 x^6 y^2 - 126 x^2 y^6 + 9 y^8"
    " + 27 x^7 - 27 x^5 y^2 - 135 x^3 y^4 - 81 x y^6 - 144 z^7 - 21 x^6 - 225 x^4 y^2 + 45 x^2 y^4 - 39 y^6"
    " - 36 x^5 + 72 x^3 y^2 + 108 x y^4 + 108 z^5 + 54 x^4 + 108 x^2 y^2 + 54 y^4 + 9 x^3 - 27 x y^2 - 30 z^3"
    " - 27 x^2 - 27 y^2 + 2.25 z + 4.25 = 0"
)


@dataclass(frozen=True)
class Scene:
    name: str
    equation: str
    bounds: tuple[float, float]
    field: object  # a numba function of (x, y, z): the same F, written out by hand
    camera: dict = field(default_factory=dict)

    @property
    def size(self) -> float:
        return math.sqrt(3) * (self.bounds[1] - self.bounds[0])

    def render(self, pixels: int, **options) -> fsurf.Render:
        return fsurf.render(self.equation, width=pixels, height=pixels, bounds=self.bounds, **self.camera, **options)


SCENES = [
    Scene(
        "lattice in a sphere (30x)",
        "max(sqrt(x^2+y^2+z^2)*30 - 25, abs(sin(30x) cos(30y) + sin(30y) cos(30z) + sin(30z) cos(30x)) - 0.2) = 0",
        (-1.0, 1.0),
        _lattice30,
        {"eye": (0.0, 0.0, 3.2), "fov": 36},
    ),
    Scene(
        "lattice in a sphere (20x)",
        "max(sqrt(x^2+y^2+z^2) - 0.8, abs(sin(20x) cos(20y) + sin(20y) cos(20z) + sin(20z) cos(20x)) - 0.3) = 0",
        (-1.0, 1.0),
        _lattice20,
        {"eye": (0.0, 0.0, 3.2), "fov": 36},
    ),
    Scene(
        "lattice in a box",
        "max(max(abs(x), max(abs(y), abs(z))) - 0.8, abs(cos(20x) + cos(20y) + cos(20z)) - 0.4) = 0",
        (-1.0, 1.0),
        _lattice_box,
        {"eye": (2.4, 1.8, 3.0), "fov": 40},  # the default camera scaled to the box
    ),
    Scene(
        "sphere minus 3 cylinders",
        "max(x^2+y^2+z^2-1, -min(min(y^2+z^2, x^2+z^2), x^2+y^2) + 0.25) = 0",
        (-1.2, 1.2),
        _csg,
        {"eye": (2.88, 2.16, 3.6), "fov": 40},
    ),
    Scene(
        "Barth sextic",
        "phi := (1 + sqrt(5)) / 2; "
        "4 (phi^2 x^2 - y^2) (phi^2 y^2 - z^2) (phi^2 z^2 - x^2) - (1 + 2 phi) (x^2 + y^2 + z^2 - 1)^2 = 0",
        (-1.8, 1.8),
        _barth,
        {"eye": (4.5, 3.5, 5.5), "fov": 38},
    ),
    Scene("Vielesing nonic", VIELESING, (-2.99, 2.99), _vielesing, {"eye": (7.176, 5.382, 8.97), "fov": 40}),
]


# --- the reference ----------------------------------------------------------------------------


def _dense(field_fn):
    """A compiled dense march for one field: first sign changes at a fixed step, bisected REFINE times."""

    @njit(parallel=True, error_model="numpy")
    def march(o, d, t0, t1, step, out):
        for i in prange(o.shape[0]):
            out[i] = math.inf
            if not t0[i] <= t1[i]:
                continue
            ox, oy, oz, dx, dy, dz = o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2]
            a = t0[i]
            fa = field_fn(ox + a * dx, oy + a * dy, oz + a * dz)
            if fa == 0.0:
                out[i] = a
                continue
            k = 1
            while True:
                b = min(t0[i] + k * step, t1[i])
                fb = field_fn(ox + b * dx, oy + b * dy, oz + b * dz)
                if fb == 0.0:
                    out[i] = b
                    break
                if fa == fa and fb == fb and (fa < 0.0) != (fb < 0.0):
                    lo, hi, flo = a, b, fa
                    for _ in range(REFINE):
                        m = 0.5 * (lo + hi)
                        fm = field_fn(ox + m * dx, oy + m * dy, oz + m * dz)
                        if fm == 0.0 or fm != fm or (fm < 0.0) != (flo < 0.0):
                            hi = m
                        else:
                            lo, flo = m, fm
                    out[i] = 0.5 * (lo + hi)
                    break
                if b >= t1[i]:
                    break
                a, fa = b, fb
                k += 1

    return march


_marchers: dict = {}


def reference(scene: Scene, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, float]:
    """The dense march's first-hit depth for every ray ((H, W)), and the seconds it took."""
    from bench.scenes import exact

    ex = exact()
    lo, hi = (scene.bounds[0],) * 3, (scene.bounds[1],) * 3
    t0, t1, inside = ex.clip_to_box(origins, directions, lo, hi)
    shape = origins.shape[:-1]
    o, d = origins.reshape(-1, 3), directions.reshape(-1, 3)
    t0 = np.where(inside, t0, 1.0).reshape(-1)
    t1 = np.where(inside, t1, 0.0).reshape(-1)
    if scene.name not in _marchers:
        _marchers[scene.name] = _dense(scene.field)
    out = np.empty(o.shape[0])
    start = time.perf_counter()
    _marchers[scene.name](np.ascontiguousarray(o), np.ascontiguousarray(d), t0, t1, DENSE_STEP * scene.size, out)
    return out.reshape(shape), time.perf_counter() - start


# --- the methods ------------------------------------------------------------------------------


def _old_certified(scene: Scene, pixels: int):
    """A render-like call of the old per-ray bisection marcher on the scene's rays: (t, march seconds)."""
    from bench.baselines import bisection
    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels.interval import compile_interval
    from fsurf.symbols import COORDINATES

    probe = scene.render(8, method="robust")
    s = probe.scene.set("size", (pixels, pixels))
    names = tuple(sorted(v.name for v in s.equation.expr.free_symbols if v not in COORDINATES))
    expr = resolve_boxes(s.equation.expr, s.bounds)
    interval = compile_interval(expr, names, s.equation.text)
    bisection.load()
    from fsurf import camera as cameras

    o, d = cameras.rays(s.camera, pixels, pixels, (0.5, 0.5), None)
    params = probe.kernel.parameter_array(s.env.parameters)

    def run():
        start = time.perf_counter()
        hits = bisection.march(probe.kernel.surface, interval, params, o, d, s.bounds, s.march_settings())
        return hits.t, time.perf_counter() - start, float(hits.evals.mean()), float(hits.interval_evals.mean())

    return run


@dataclass
class Row:
    scene: str
    method: str
    seconds: list = field(default_factory=list)
    missed: int = 0
    earlier: int = 0
    hits: int = 0
    unproven: float | None = None
    evals: float = 0.0
    interval_evals: float = 0.0


def compare(scene: Scene, pixels: int, repeats: int, methods) -> tuple[list[Row], dict]:
    """Every method on one scene: misses against the reference, and median march seconds."""
    first = scene.render(pixels, method="robust")
    ref, ref_s = reference(scene, first.origins, first.directions)
    if not first.stats["solver"].startswith("polynomial"):  # `set polynomial=0` changes nothing here
        methods = [m for m in methods if not m.endswith(" p0")]
    runs = {}
    for method in methods:
        if method == "old certified":
            runs[method] = _old_certified(scene, pixels)
        else:
            runs[method] = lambda m=method: _timed_render(scene, pixels, m)
    rows = {m: Row(scene.name, m) for m in methods}
    for k in range(repeats + 1):
        for method in methods if k % 2 else reversed(methods):
            t, seconds, evals, interval_evals, unproven = _unpack(runs[method]())
            if k == 0:
                _judge(rows[method], t, ref, scene.size, evals, interval_evals, unproven)
            else:
                rows[method].seconds.append(seconds)
    info = {"reference_s": ref_s, "reference_hits": int(np.isfinite(ref).sum()), "pixels": pixels * pixels}
    return list(rows.values()), info


def _timed_render(scene, pixels, method):
    name, _, switch = method.partition(" ")
    r = scene.render(pixels, method=name, settings={"polynomial": 0} if switch == "p0" else {})
    s = r.stats
    return (
        r.depth,
        s["march_s"],
        s["evals_per_ray_mean"],
        s.get("interval_evals_per_ray_mean", 0.0),
        s.get("unproven_fraction"),
    )


def _unpack(result):
    if len(result) == 4:  # the old certified marcher
        t, seconds, evals, interval_evals = result
        return t, seconds, evals, interval_evals, None
    return result


def _judge(row: Row, t: np.ndarray, ref: np.ndarray, size: float, evals, interval_evals, unproven) -> None:
    tol = MISS_TOL * size
    hit, ref_hit = np.isfinite(t), np.isfinite(ref)
    row.missed = int((ref_hit & (~hit | (t > ref + tol))).sum())
    row.earlier = int((hit & (~ref_hit | (t < ref - tol))).sum())
    row.hits = int(hit.sum())
    row.evals, row.interval_evals, row.unproven = evals, interval_evals, unproven


def table(rows: list[Row], infos: dict, pixels: int, repeats: int) -> str:
    lines = [
        f"| scene | method | march s ({pixels}², median of {repeats}) | missed first hits | earlier than reference "
        "| unproven pixels | evals/ray | interval evals/ray |",
        "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in rows:
        info = infos[row.scene]
        unproven = "-" if row.unproven is None else f"{row.unproven * info['pixels']:.0f}"
        lines.append(
            f"| {row.scene} | {row.method} | {statistics.median(row.seconds):.4f} | {row.missed} "
            f"({row.missed / max(1, info['reference_hits']):.2%}) | {row.earlier} | {unproven} | {row.evals:.1f} "
            f"| {row.interval_evals:.1f} |"
        )
    return "\n".join(lines)


TIMED = {
    "lattice in a sphere 512²": (
        SCENES[0].equation,
        dict(width=512, height=512, bounds=(-1, 1), eye=(0, 0, 3.2), fov=36),
    ),
    "bounded eggcrate 500²": (
        "sin(x) sin(y) sin(z) = -0.1",
        dict(width=500, height=500, bounds=(-5, 5), eye=(12, 9, 15)),
    ),
}


def timing(repeats: int = 3, methods=("robust", "certified")) -> str:
    """The issue's timed scenes at its sizes, each method in turns after a warm-up, on 2 threads then 1:
    medians of march and march + shade seconds (no reference: at these sizes it takes minutes)."""
    import numba

    lines = ["| scene | method | threads | march s | march + shade s |", "| --- | --- | ---: | ---: | ---: |"]
    most = numba.get_num_threads()
    for name, (text, view) in TIMED.items():
        for threads in sorted({most, 1}, reverse=True):
            numba.set_num_threads(threads)
            times = {m: [] for m in methods}
            for m in methods:
                fsurf.render(text, method=m, **view)  # warm-up
            for k in range(repeats):
                for m in methods if k % 2 else tuple(reversed(methods)):
                    s = fsurf.render(text, method=m, **view).stats
                    times[m].append((s["march_s"], s["march_s"] + s["shade_s"]))
            for m, v in times.items():
                march = statistics.median(x[0] for x in v)
                both = statistics.median(x[1] for x in v)
                lines.append(f"| {name} | {m} | {threads} | {march:.3f} | {both:.3f} |")
        numba.set_num_threads(most)
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.hard_scenes", description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", default="", help="comma-separated words of scene names to run (default: all)")
    parser.add_argument("--methods", default="robust,robust p0,old certified,certified,certified p0")
    parser.add_argument("--quick", action="store_true", help="64², 1 repeat")
    parser.add_argument("--timing", action="store_true", help="only the issue's timed scenes at 512² and 500²")
    args = parser.parse_args(argv)
    if args.timing:
        print(f"load average {' '.join(f'{v:.1f}' for v in os.getloadavg())} before")
        print(timing(args.repeats))
        print(f"load average {' '.join(f'{v:.1f}' for v in os.getloadavg())} after")
        return 0
    pixels, repeats = (64, 1) if args.quick else (args.size, args.repeats)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    words = [w.strip().lower() for w in args.scenes.split(",") if w.strip()]
    chosen = [s for s in SCENES if not words or any(w in s.name.lower() for w in words)]
    rows, infos = [], {}
    for scene in chosen:
        found, info = compare(scene, pixels, repeats, methods)
        rows += found
        infos[scene.name] = info
        print(f"  {scene.name}: reference {info['reference_s']:.1f} s, {info['reference_hits']} hits", flush=True)
    print(table(rows, infos, pixels, repeats))
    print(f"\nload average {' '.join(f'{v:.1f}' for v in os.getloadavg())} on {os.cpu_count()} cores")
    print(
        f"\nReference: dense march at {DENSE_STEP:g} of the scene size; missed: its root more than {MISS_TOL:g} of "
        "the scene size before the method's hit (or no hit)."
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
