"""point kernel vs packet kernel → ns a point of F and ∇F, and ns an evaluation inside the robust marcher.

    python -m bench.kernel_costs [--quick] [--markdown]       (or: python -m bench --parts kernels)

Issue 17's tables, on one thread (numba.set_num_threads(1)), everything in
one process and timed in turns (bench.measure.interleaved), medians quoted:
the machine is shared.

1. Kernel cost: ns a point for F + ∇F of the eggcrate, the gyroid, a
   quartic (the torus), a composed scene (exp, log, atan2, pow), the
   paper's 125-term Fourier octahedron (32³ samples, terms=125 lowest:
   direct sums) and the 64³ octahedron series (the spline). "scalar" is the
   point kernel called once a point through a first-class function, as the
   marchers call it; "packet" is the packet kernel (fsurf.kernels.packet) on
   packets of LANES points, also through a first-class function. The error
   column is the largest |packet − scalar| / (1 + |scalar|) over F and ∇F.
2. Inside the marcher: march seconds ÷ evaluations for robust marching one
   ray at a time with the point kernel (fsurf.march.robust) and in packets
   of rays with the packet kernel (fsurf.march.packets), the same rays
   (the scene's default camera, `set polynomial=0`), with how many hits
   differ and the largest depth difference in units of tol.

The goals are the issue's, for this 2-core AVX2 machine.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numba
import numpy as np
from numba import njit, types

from bench import report
from bench.measure import interleaved
from bench.report import Column, Table

F8 = types.float64[::1]
OCTAHEDRON = "abs(x) + abs(y) + abs(z) - 1"
SCENES = {  # name → (equation, kernel-alone goal ns, in-marcher goal ns)
    "eggcrate": ("sin(x) sin(y) sin(z) = 0.1", 20.0, 40.0),
    "gyroid": ("sin(x) cos(y) + sin(y) cos(z) + sin(z) cos(x) = 0", None, None),
    "quartic (torus)": ("(x^2 + y^2 + z^2 + 0.8775)^2 = 4 (x^2 + y^2)", None, None),
    "composed (exp, log, atan2, pow)": (
        "exp(-x^2) + log(1 + y^2) + atan2(z, x + 2) + (2 + cos(y))^1.5 = 2.5",
        None,
        None,
    ),
    "octahedron, 125 terms (direct)": ("fourier({o32}, terms=125, select=lowest) = 0\nbounds -1.5:1.5", 100.0, 150.0),
    "octahedron, 32³ spline": ("fourier({o32}, eval=spline) = 0\nbounds -1.5:1.5", None, 60.0),
    "octahedron, 64³ spline": ("fourier({o64}) = 0\nbounds -1.5:1.5", 40.0, None),
}
QUICK_SCENES = ("eggcrate", "octahedron, 125 terms (direct)")  # --quick: two kernels to compile, not seven


def _files(folder: Path) -> dict:
    from fsurf.app.sampling import sample
    from fsurf.fourier import files

    paths = {}
    for n in (32, 64):
        data, box = sample(OCTAHEDRON, n, bounds=(-1.5, 1.5))
        paths[f"o{n}"] = folder / f"octahedron{n}.npz"
        files.save(paths[f"o{n}"], data, box, False)
    return paths


def _compiled(text: str):
    """(scene, point kernel, packet kernel, p) for a scene's text."""
    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels import packet
    from fsurf.kernels.surface import compile_surface
    from fsurf.scene import scene_from_text

    scene = scene_from_text(text + "\nset polynomial=0")
    eq = scene.equation
    expr = resolve_boxes(eq.expr, scene.bounds)
    kernel = compile_surface(expr, eq.parameters, eq.text)
    return scene, kernel, packet.load_packet(expr, eq.parameters, eq.text), kernel.parameter_array(scene.env.parameters)


@njit(types.float64[:, ::1](types.FunctionType(types.UniTuple(types.float64, 4)(*[types.float64] * 3, F8)),
                            F8, F8, F8, F8, types.int64))  # fmt: skip
def _scalar(surface, xs, ys, zs, p, reps):
    out = np.empty((4, xs.size))
    for _ in range(reps):
        for i in range(xs.size):
            out[0, i], out[1, i], out[2, i], out[3, i] = surface(xs[i], ys[i], zs[i], p)
    return out


@njit(types.float64[:, ::1](types.FunctionType(types.void(*[F8] * 8)), F8, F8, F8, F8, types.int64, types.int64))
def _packets(packet, xs, ys, zs, p, width, reps):
    n = xs.size
    f, fx, fy, fz = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for _ in range(reps):
        for s in range(0, n, width):
            e = min(n, s + width)
            packet(xs[s:e], ys[s:e], zs[s:e], p, f[s:e], fx[s:e], fy[s:e], fz[s:e])
    out = np.empty((4, n))
    out[0], out[1], out[2], out[3] = f, fx, fy, fz
    return out


def _points(scene, n: int):
    """Points inside the scene's box (the fourier scenes' data box), as a march samples them."""
    rng = np.random.default_rng(17)
    lo, hi = (-1.5, 1.5) if scene.bounds is None else (scene.bounds[0][0], scene.bounds[0][1])
    return tuple(np.ascontiguousarray(rng.uniform(lo, hi, n)) for _ in range(3))


def kernel_rows(texts: dict, quick: bool, log=print) -> list[dict]:
    rows = []
    for name, (equation, goal, _) in texts.items():
        rows.append(_kernel_row(name, equation, goal, quick))
        log(f"  kernels: {name} done")
    return rows


def _kernel_row(name: str, equation: str, goal, quick: bool) -> dict:
    from fsurf.march.lanes import LANES

    n, repeats = (1024, 3) if quick else (4096, 7)
    scene, kernel, packet, p = _compiled(equation)
    xs, ys, zs = _points(scene, n)
    reps = max(1, 200_000 // (n * (20 if "fourier" in equation else 1)))
    fns = {
        "scalar": lambda: _scalar(kernel.surface, xs, ys, zs, p, reps),
        "packet": lambda: _packets(packet.kernel, xs, ys, zs, p, LANES, reps),
    }
    times, results = interleaved(fns, repeats, warmup=1)
    a, b = results["scalar"], results["packet"]
    finite = np.isfinite(a)
    error = float(np.max(np.abs(a[finite] - b[finite]) / (1 + np.abs(a[finite])), initial=0.0))
    scalar_ns, packet_ns = (1e9 * times[k] / (reps * n) for k in ("scalar", "packet"))
    return dict(scene=name, scalar_ns=scalar_ns, packet_ns=packet_ns, speedup=scalar_ns / packet_ns,
                goal=f"≤ {goal:g}" if goal else "", met=("yes" if packet_ns <= goal else "no") if goal else "",
                error=error, vectorised="yes" if packet.vectorised else "no")  # fmt: skip


def march_rows(texts: dict, quick: bool, log=print) -> list[dict]:
    rows = []
    for name, (equation, _, goal) in texts.items():
        rows.append(_march_row(name, equation, goal, quick))
        log(f"  marcher: {name} done")
    return rows


def _march_row(name: str, equation: str, goal, quick: bool) -> dict:
    from fsurf import camera as cameras
    from fsurf.march import packets, robust

    size, repeats = (64, 1) if quick else (256, 5)
    scene, kernel, packet, p = _compiled(equation + f"\nsize {size}x{size}")
    o, d = cameras.rays(scene.camera, size, size, (0.5, 0.5), None)
    settings = scene.march_settings()
    fns = {
        "scalar": lambda: robust.march(kernel.surface, p, o, d, scene.bounds, settings),
        "packet": lambda: packets.march(kernel.surface, packet.kernel, p, o, d, scene.bounds, settings),
    }
    times, hits = interleaved(fns, repeats, warmup=1)
    a, b = hits["scalar"], hits["packet"]
    both = np.isfinite(a.t) & np.isfinite(b.t)
    row = dict(scene=name, goal=f"≤ {goal:g}" if goal else "")
    for k in ("scalar", "packet"):
        row[f"{k}_s"], row[f"{k}_ns"] = times[k], 1e9 * times[k] / max(1, hits[k].evals.sum())
    row["evals"] = a.evals.mean()
    row["met"] = ("yes" if row["packet_ns"] <= goal else "no") if goal else ""
    row["differ"] = int((np.isfinite(a.t) != np.isfinite(b.t)).sum())
    row["depth_tol"] = float(np.max(np.abs(a.t[both] - b.t[both]), initial=0.0) / settings.tol)
    return row


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        with tempfile.TemporaryDirectory() as folder:
            paths = {k: str(v) for k, v in _files(Path(folder)).items()}
            names = QUICK_SCENES if quick else tuple(SCENES)
            texts = {name: (SCENES[name][0].format(**paths), *SCENES[name][1:]) for name in names}
            kernels = kernel_rows(texts, quick, log)
            marches = march_rows(texts, quick, log)
    finally:
        numba.set_num_threads(threads)
    from fsurf.march.lanes import LANES

    load = _load()
    kernel_table = Table(
        "Kernel cost: ns a point for F and ∇F, one thread",
        [
            Column("scene", "scene"), Column("scalar_ns", "point kernel ns", ".1f"),
            Column("packet_ns", f"packet kernel ns ({LANES})", ".1f"), Column("speedup", "speed-up", ".1f"),
            Column("goal", "goal ns"), Column("met", "met"), Column("error", "max rel. error", ".1e"),
            Column("vectorised", "vector loop"),
        ],  # fmt: skip
        kernels,
        [f"Medians of runs timed in turns, {load}. The packet kernel runs on packets of {LANES} points through "
         "a first-class function, as fsurf.march.packets calls it; the point kernel once a point the same way."],
    )  # fmt: skip
    march_table = Table(
        "Inside the marcher: march seconds ÷ evaluations, one thread",
        [
            Column("scene", "scene"), Column("scalar_s", "robust s", ".3f"),
            Column("scalar_ns", "robust ns/eval", ".1f"),
            Column("packet_s", "packets s", ".3f"), Column("packet_ns", "packets ns/eval", ".1f"),
            Column("goal", "goal ns"), Column("met", "met"), Column("evals", "evals/ray", ".1f"),
            Column("differ", "hits differ"), Column("depth_tol", "max |Δt| / tol", ".2f"),
        ],  # fmt: skip
        marches,
        [f"{'64x64' if quick else '256x256'} rays of the scene's default camera, set polynomial=0, "
         f"medians of runs timed in turns, {load}. robust: fsurf.march.robust, one ray at a time, the point kernel; "
         "packets: fsurf.march.packets, LANES rays a thread at a time, the packet kernel."],
    )  # fmt: skip
    return [kernel_table, march_table]


def _load() -> str:
    try:
        return f"load average {Path('/proc/loadavg').read_text().split()[0]} on {numba.config.NUMBA_NUM_THREADS} cores"
    except OSError:
        return "load unknown"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer points, 64² rays, one timed run (a smoke test)")
    parser.add_argument("--markdown", action="store_true", help="the tables as Markdown, for bench/RESULTS.md")
    args = parser.parse_args(argv)
    for table in run(quick=args.quick):
        print("\n" + (report.markdown(table) if args.markdown else report.text(table)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
