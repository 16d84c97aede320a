"""hard scenes → each method's missed first hits against a dense reference march, and its march time, side by side.

`python -m bench.hard_scenes [--size N] [--repeats N] [--scenes a,b] [--quick] [--timing] [--threads] [--slow]`;
in the benchmark suite as the part "hard" (`python -m bench --parts hard`, `run`) and in `--stress`.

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
the other way round (a root the dense march stepped over, or a false hit),
and of those, the ones where F changes sign around the hit (`crossings`)
are slivers thinner than the reference's step.

Methods: `robust`; `old certified`, the per-ray interval bisection marcher
the default replaced (bench/baselines/bisection.py, run directly on the
rays); `certified`, the default (fsurf.frustum; polynomials first go to the
exact solver, its fallback rays to the frustum marcher), one ray at a time;
`certified packets`, the same with the rays of monotone cells sampled
together by F's packet kernel (compiled first: a render uses it once it and
the marcher's packet form are compiled). Every other row runs with
FSURF_PACKETS=0, so that it means one ray at a time. Times are the
median march seconds of `--repeats` renders timed in turns after a warm-up.
Old certified on the nonic (minutes a frame) runs only with `--slow`.
`--threads` (and the part's second table): the lattice in a sphere marched
on 1 thread and on 2 (numba.set_num_threads), in turns, and the ratio.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

import fsurf
from bench.report import Column, Table, markdown

DENSE_STEP = 1e-4  # the reference's step, as a share of the scene size (the box diagonal)
MISS_TOL = 1e-6  # a method's hit this much (of the scene size) beyond the reference's is a missed first hit
REFINE = 80  # bisections of the reference's first sign change: to the last bit
SERIAL_RAYS = 64 * 64  # up to this many rays the reference marches on one thread (it compiles faster)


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


def _dense(field_fn, parallel: bool):
    """A compiled dense march for one field: first sign changes at a fixed step, bisected REFINE times.
    One thread (`parallel` False) compiles in a third of the time: what a small image wants."""

    @njit(parallel=parallel, error_model="numpy")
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
    key = (scene.name, o.shape[0] > SERIAL_RAYS)
    if key not in _marchers:
        _marchers[key] = _dense(scene.field, parallel=key[1])
    out = np.empty(o.shape[0])
    start = time.perf_counter()
    _marchers[key](np.ascontiguousarray(o), np.ascontiguousarray(d), t0, t1, DENSE_STEP * scene.size, out)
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
    crossing: int = 0  # of the earlier hits, those where F changes sign: roots the dense reference stepped over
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
                rows[method].crossing = crossings(scene, first.origins, first.directions, t, ref)
            else:
                rows[method].seconds.append(seconds)
    info = {"reference_s": ref_s, "reference_hits": int(np.isfinite(ref).sum()), "pixels": pixels * pixels}
    return list(rows.values()), info


@contextlib.contextmanager
def _packets(on: bool):
    """FSURF_PACKETS as a row asks: on for `... packets`, off (one ray at a time) for every other row."""
    before = os.environ.get("FSURF_PACKETS")
    os.environ["FSURF_PACKETS"] = "1" if on else "0"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("FSURF_PACKETS", None)
        else:
            os.environ["FSURF_PACKETS"] = before


def compile_packets(equation: str, bounds) -> None:
    """F's packet kernel and the certified marcher's packet form, compiled (or loaded), so renders use them."""
    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels import packet
    from fsurf.march import frustum
    from fsurf.scene import scene_from_text

    scene = scene_from_text(f"{equation}\nbounds {bounds[0]}:{bounds[1]}")
    eq = scene.equation
    packet.load_packet(resolve_boxes(eq.expr, scene.bounds), eq.parameters, eq.text)
    frustum.PACKET_ENTRY.load()


def render_as(method: str, render):
    """render(method=..., settings=...) as a row names it: `certified p0` (`set polynomial=0`), `certified
    packets` (the packet kernel, compiled by the caller: `compile_packets`), else the method alone."""
    name, _, switch = method.partition(" ")
    with _packets(switch == "packets"):
        return render(method=name, settings={"polynomial": 0} if switch == "p0" else {})


def _timed_render(scene, pixels, method):
    if method.endswith(" packets"):
        compile_packets(scene.equation, scene.bounds)
    r = render_as(method, functools.partial(scene.render, pixels))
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


def crossings(scene: Scene, origins, directions, t: np.ndarray, ref: np.ndarray) -> int:
    """How many of a method's hits earlier than the reference's are sign changes of F within MISS_TOL of
    the scene size around them: a sliver thinner than the reference's step, not a false hit."""
    tol = MISS_TOL * scene.size
    with np.errstate(invalid="ignore"):
        early = np.isfinite(t) & (~np.isfinite(ref) | (t < ref - tol))
    found = 0
    for index in np.argwhere(early):
        o, d, hit = origins[tuple(index)], directions[tuple(index)], t[tuple(index)]
        before, after = (scene.field.py_func(*(o + (hit + side * 0.5 * tol) * d)) for side in (-1, 1))
        found += bool((before < 0) != (after < 0))
    return found


def _judge(row: Row, t: np.ndarray, ref: np.ndarray, size: float, evals, interval_evals, unproven) -> None:
    tol = MISS_TOL * size
    hit, ref_hit = np.isfinite(t), np.isfinite(ref)
    row.missed = int((ref_hit & (~hit | (t > ref + tol))).sum())
    row.earlier = int((hit & (~ref_hit | (t < ref - tol))).sum())
    row.hits = int(hit.sum())
    row.evals, row.interval_evals, row.unproven = evals, interval_evals, unproven


METHODS_NAMED = ("robust", "old certified", "certified")  # whose names the notes explain by default
COLUMNS = [
    Column("scene", "scene"),
    Column("method", "method"),
    Column("march_s", "march s", ".4f"),
    Column("missed", "missed first hits", "d"),
    Column("missed_share", "missed share", ".2%"),
    Column("earlier", "earlier than reference", "d"),
    Column("crossing", "of which F changes sign", "d"),
    Column("unproven", "unproven pixels", "d"),
    Column("evals", "evals/ray", ".1f"),
    Column("interval_evals", "interval evals/ray", ".1f"),
]


def as_dict(row: Row, info: dict) -> dict:
    """One row of the table: what a method did on a scene, against the reference."""
    return {
        "scene": row.scene,
        "method": row.method,
        "march_s": statistics.median(row.seconds) if row.seconds else None,
        "missed": row.missed,
        "missed_share": row.missed / max(1, info["reference_hits"]),
        "earlier": row.earlier,
        "crossing": row.crossing,
        "hits": row.hits,
        "reference_hits": info["reference_hits"],
        "unproven": None if row.unproven is None else round(row.unproven * info["pixels"]),
        "evals": row.evals,
        "interval_evals": row.interval_evals,
    }


def notes(pixels: int, repeats: int, infos: dict, methods=METHODS_NAMED) -> list[str]:
    said = {
        "old certified": "old certified: the per-ray interval bisection marcher the default replaced "
        "(bench/baselines/bisection.py)",
        "p0": "p0: `set polynomial=0` (marched, not solved)",
        "packets": "packets: the certified marcher with the rays of monotone cells sampled together by F's packet "
        "kernel where that pays (not for a polynomial: the exact solver takes it, as in the certified row); every "
        "other row one ray at a time (FSURF_PACKETS=0)",
        "certified": "unproven: pixels the certified marcher answered by dense stepping when a proof ran out of "
        "work (counted, never a silent miss)",
    }
    named = [text for key, text in said.items() if any(m == key or m.endswith(" " + key) for m in methods)]
    return [
        f"{pixels}², march seconds: median of {repeats} renders per method, timed in turns after a warm-up "
        f"(load average {_load()} on {os.cpu_count()} cores at the end). Reference: a dense float64 march at "
        f"{DENSE_STEP:g} of the scene size (box diagonal), its first sign change bisected to the last bit; "
        f"missed: its root more than {MISS_TOL:g} of the scene size before the method's hit, or no hit; earlier: "
        "the method's hit that far before the reference's; of which F changes sign: F's signs "
        f"{MISS_TOL:g} of the scene size apart around it differ (a sliver thinner than the reference's step, "
        "which it stepped over; the rest are false hits or tangential touches). "
        "Reference hits: " + ", ".join(f"{name} {info['reference_hits']}" for name, info in infos.items()) + ".",
        *(["; ".join(named) + "."] if named else []),
    ]


def _load() -> str:
    try:
        return " ".join(f"{v:.1f}" for v in os.getloadavg())
    except (AttributeError, OSError):
        return "unknown"


def misses(chosen, pixels: int, repeats: int, methods, log=print, leave_out=frozenset()) -> Table:
    """The table of every method on every chosen scene; (scene name, method) pairs in `leave_out` are not run."""
    from bench.scenes import exact_missing

    title = f"Hard scenes: missed first hits against a dense reference march ({pixels}x{pixels})"
    if exact_missing():
        return Table(title, COLUMNS, skipped=exact_missing())
    rows, infos = [], {}
    for scene in chosen:
        mine = [m for m in methods if (scene.name, m) not in leave_out]
        found, info = compare(scene, pixels, repeats, mine)
        rows += [as_dict(row, info) for row in found]
        infos[scene.name] = info
        log(f"  {scene.name}: reference {info['reference_s']:.1f} s, {info['reference_hits']} hits")
    table = Table(title, COLUMNS, rows, notes(pixels, repeats, infos, methods))
    left = [f"{m} on {name}" for name, m in sorted(leave_out) if any(s.name == name for s in chosen)]
    if left and any(m in methods for _, m in leave_out):
        left_out = ", ".join(left)
        table.notes.append(f"Left out (minutes a frame): {left_out}; `python -m bench.hard_scenes --slow` runs it.")
    return table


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


def timing(repeats: int = 3, methods=("robust", "certified", "certified packets")) -> str:
    """The issue's timed scenes at its sizes, each method in turns after a warm-up, on 2 threads then 1:
    medians of march and march + shade seconds (no reference: at these sizes it takes minutes)."""
    import numba

    lines = ["| scene | method | threads | march s | march + shade s |", "| --- | --- | ---: | ---: | ---: |"]
    most = numba.get_num_threads()
    for name, (text, view) in TIMED.items():
        for threads in sorted({most, 1}, reverse=True):
            numba.set_num_threads(threads)
            times = {m: [] for m in methods}
            if any(m.endswith(" packets") for m in methods):
                compile_packets(text, view["bounds"])
            render = functools.partial(fsurf.render, text, **view)
            for m in methods:
                render_as(m, render)  # warm-up
            for k in range(repeats):
                for m in methods if k % 2 else tuple(reversed(methods)):
                    s = render_as(m, render).stats
                    times[m].append((s["march_s"], s["march_s"] + s["shade_s"]))
            for m, v in times.items():
                march = statistics.median(x[0] for x in v)
                both = statistics.median(x[1] for x in v)
                lines.append(f"| {name} | {m} | {threads} | {march:.3f} | {both:.3f} |")
        numba.set_num_threads(most)
    return "\n".join(lines)


def thread_scaling(pixels: int, repeats: int, methods=("robust", "certified"), scene=None) -> Table:
    """One scene (the lattice in a sphere) marched on 1 thread and on 2, in turns: march seconds and their ratio."""
    import numba

    scene = scene or SCENES[0]
    most = numba.get_num_threads()
    counts = sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)})
    times = {(m, n): [] for m in methods for n in counts}
    load_before = _load()
    try:
        for m in methods:
            scene.render(pixels, method=m)  # compile or load the kernels, untimed
        for k in range(repeats):
            for m in methods:
                for n in counts if k % 2 else reversed(counts):
                    numba.set_num_threads(n)
                    times[m, n].append(scene.render(pixels, method=m).stats["march_s"])
    finally:
        numba.set_num_threads(most)
    rows = []
    for m in methods:
        row = {"scene": scene.name, "method": m, "pixels": f"{pixels}²"}
        for n in counts:
            row[f"march_{n}"] = statistics.median(times[m, n])
        row["ratio"] = row["march_1"] / row[f"march_{counts[-1]}"]
        rows.append(row)
    columns = [Column("scene", "scene"), Column("method", "method"), Column("pixels", "pixels")]
    columns += [Column(f"march_{n}", f"march s, {n} thread{'s' if n > 1 else ''}", ".4f") for n in counts]
    columns.append(Column("ratio", f"1 -> {counts[-1]} threads", ".2f"))
    note = (
        f"numba.set_num_threads 1 and {counts[-1]} in turns, medians of {repeats} marches (stats march_s) after a "
        f"warm-up; {os.cpu_count()} cores, load average {load_before} before and {_load()} after (1, 5, 15 min): "
        "other work on the machine takes cores from the 2-thread runs first."
    )
    return Table("Hard scenes: thread scaling on the lattice in a sphere", columns, rows, [note])


SIZE, QUICK_SIZE = 128, 32
REPEATS, QUICK_REPEATS = 3, 1
SCALING_SIZE = 256
METHODS = ("robust", "robust p0", "old certified", "certified", "certified packets", "certified p0")
QUICK_METHODS = ("robust", "certified")
QUICK_SCENES = ("lattice in a sphere (30x)", "sphere minus 3 cylinders")
SLOW = frozenset({("Vielesing nonic", "old certified")})  # over a minute a frame at 128²: standalone runs only


def quick_scenes() -> list[Scene]:
    return [s for s in SCENES if s.name in QUICK_SCENES]


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    """The benchmark part "hard": every method's missed first hits and march time on every hard scene,
    then the lattice's 1 → 2 thread scaling; with `quick`, two scenes at 32², robust and certified only."""
    if quick:
        return [misses(quick_scenes(), QUICK_SIZE, QUICK_REPEATS, QUICK_METHODS, log)]
    table = misses(SCENES, SIZE, REPEATS, METHODS, log, leave_out=SLOW)
    return [table, thread_scaling(SCALING_SIZE, REPEATS)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.hard_scenes", description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", default="", help="comma-separated words of scene names to run (default: all)")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--quick", action="store_true", help="64², 1 repeat")
    parser.add_argument("--timing", action="store_true", help="only the issue's timed scenes at 512² and 500²")
    parser.add_argument("--threads", action="store_true", help="only the lattice's 1 → 2 thread scaling at --size")
    parser.add_argument(
        "--slow", action="store_true", help="also old certified on the Vielesing nonic (minutes a frame at 128²)"
    )
    args = parser.parse_args(argv)
    if args.timing:
        print(f"load average {_load()} before")
        print(timing(args.repeats))
        print(f"load average {_load()} after")
        return 0
    if args.threads:
        print(markdown(thread_scaling(args.size, args.repeats)))
        return 0
    pixels, repeats = (64, 1) if args.quick else (args.size, args.repeats)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    words = [w.strip().lower() for w in args.scenes.split(",") if w.strip()]
    chosen = [s for s in SCENES if not words or any(w in s.name.lower() for w in words)]
    leave_out = frozenset() if args.slow else SLOW
    table = misses(chosen, pixels, repeats, methods, log=lambda line: print(line, flush=True), leave_out=leave_out)
    print(markdown(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
