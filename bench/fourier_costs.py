"""fourier() data → ns per evaluation of each evaluator, a 64³ render's time and memory, the paper's octahedron.

    python -m bench.fourier_costs [--quick]

Three parts, on the octahedron field |x| + |y| + |z| − 1 sampled over
[−1.5, 1.5]³ (not periodic: the default, mirrored series):

1. ns per call of `fsurf.fourier.fourier_eval` for eval=direct (the full
   series), eval=spline and terms=125 (lowest, the paper's 5³) at 5³, 32³ and
   64³ samples: a compiled loop over 1000 points in the box, repeated, the
   fastest of 5 runs (the machine is shared: the minimum is the evaluator's
   own cost, the rest is other people's work), one thread. "random" points jump around the box; "ray" points
   follow a line, as a march does. A scalar multiply-add loop calibrates the
   machine (this one is small and shared, so its speed varies).
2. The 64³ full series (spline) rendered at 512×512: seconds cold (load,
   prepare, compile) and warm (the fastest of 3), and peak memory (tracemalloc's peak of Python
   and NumPy allocations, and the process's peak RSS) in a fresh process,
   beside the same render of the analytic octahedron.
3. The paper's 125-term octahedron (32³, terms=125, select=lowest) at
   500×500, beside the 116 s per frame of the paper's table (another machine).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

import fsurf
from fsurf import fourier
from fsurf.render import sample

BOUNDS = (-1.5, 1.5)
OCTAHEDRON = "abs(x) + abs(y) + abs(z) - 1"
SIZES = (5, 32, 64)
MODES = {"direct": {"eval": "direct"}, "spline": {"eval": "spline"}, "125 lowest": {"terms": 125, "select": "lowest"}}
CAMERA = dict(eye=(2.4, 1.8, 3.0), look_at=(0, 0, 0), fov=40)
PAPER_SECONDS_500 = 116.0


@njit(nogil=True)
def _loop(p, points, reps):
    s = 0.0
    for _ in range(reps):
        for n in range(points.shape[0]):
            f, fx, fy, fz = fourier.fourier_eval(p, 0, points[n, 0], points[n, 1], points[n, 2])
            s += f + fx + fy + fz
    return s


@njit(nogil=True)
def _calibrate(n):
    a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 1.0
    for _ in range(n):
        a0 = a0 * 0.999999 + 1e-9
        a1 = a1 * 0.999999 + 1e-9
        a2 = a2 * 0.999999 + 1e-9
        a3 = a3 * 0.999999 + 1e-9
        a4 = a4 * 0.999999 + 1e-9
        a5 = a5 * 0.999999 + 1e-9
        a6 = a6 * 0.999999 + 1e-9
        a7 = a7 * 0.999999 + 1e-9
    return a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7


def octahedron_file(folder: Path, n: int) -> Path:
    path = folder / f"octahedron-{n}.npz"
    if not path.exists():
        data, box = sample(OCTAHEDRON, n, bounds=BOUNDS)
        fourier.save(path, data, box, False)
    return path


def ns_per_eval(term: fourier.FourierTerm, points: np.ndarray, runs: int = 5) -> float:
    """The fastest ns per call of `runs` timed loops (each at least ~0.2 s, or one pass)."""
    p = term.block
    start = time.perf_counter()
    _loop(p, points[:10], 1)
    one = (time.perf_counter() - start) / 10
    reps = max(1, int(0.2 / max(one * len(points), 1e-9)))
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        _loop(p, points, reps)
        times.append((time.perf_counter() - start) / (reps * len(points)))
    return min(times) * 1e9


def calibration_ns() -> float:
    """ns per iteration of 8 independent multiply-add chains (about 2.5 ns on an idle 3 GHz core)."""
    _calibrate(10)
    times = []
    for _ in range(5):
        start = time.perf_counter()
        _calibrate(20_000_000)
        times.append((time.perf_counter() - start) / 20_000_000)
    return min(times) * 1e9


def evaluation_costs(folder: Path, quick: bool, log=print) -> None:
    rng = np.random.default_rng(1)
    random = rng.uniform(*BOUNDS, size=(1000, 3))
    t = np.linspace(0, 1, 1000)[:, None]
    ray = np.array([-1.4, -1.3, 1.1]) + t * np.array([2.8, 2.5, -2.4])
    log(f"calibration: {calibration_ns():.2f} ns per 8 multiply-adds (8 chains); idle 3 GHz core ≈ 2.5")
    log(f"{'samples':>8} {'mode':>11} {'terms':>9} {'stored':>10} {'ns random':>10} {'ns ray':>9}")
    for n in SIZES if not quick else SIZES[:2]:
        path = octahedron_file(folder, n)
        for mode, options in MODES.items():
            term = fourier.series(path, **options)
            count = len(random) if term.prepared.terms < 10_000 else (40 if term.prepared.terms < 10**6 else 4)
            costs = [ns_per_eval(term, pts[:count], runs=5 if count > 100 else 1) for pts in (random, ray)]
            stored = f"{term.block.nbytes / 2**20:.2f} MiB"
            log(f"{n:>6}³ {mode:>11} {term.prepared.terms:>9} {stored:>10} {costs[0]:>10.0f} {costs[1]:>9.0f}")


def render_costs(folder: Path, log=print) -> None:
    path = octahedron_file(folder, 64)
    for label, text in (("analytic", "abs(x) + abs(y) + abs(z) = 1"), ("fourier 64³", f'fourier("{path}") = 0')):
        child = subprocess.run(
            [sys.executable, "-m", "bench.fourier_costs", "--child", text],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parent.parent,
            timeout=1200,
        )
        if child.returncode != 0:
            log(f"{label}: failed: {child.stderr.strip()[-400:]}")
            continue
        r = json.loads(child.stdout.strip().splitlines()[-1])
        log(
            f"{label:>12} 512×512: cold {r['cold_s']:.2f} s (fourier prepare {r['prepare_s']:.2f} s), "
            f"warm {r['warm_s']:.2f} s, march {r['march_s']:.2f} s, {r['evals_per_ray']:.1f} evaluations/ray, "
            f"{r['ns_per_eval_march']:.0f} ns per evaluation inside the march ({r['threads']} threads); "
            f"traced peak {r['traced_peak_mib']:.0f} MiB, RSS {r['rss_before_mib']:.0f} MiB before and "
            f"{r['rss_mib']:.0f} MiB at most during the cold render, p {r['p_mib']:.1f} MiB"
        )


def _child(text: str) -> None:
    """One render in this fresh process: time and memory as JSON on the last line."""
    import tracemalloc

    from numba import get_num_threads

    fsurf.render("x^2 + y^2 + z^2 = 1", width=8, height=8, bounds=BOUNDS)  # the marcher, loaded
    rss_before = _rss("VmRSS")
    try:  # restart the peak-RSS count (Linux), so it measures this render alone
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass
    tracemalloc.start()
    start = time.perf_counter()
    r = fsurf.render(text, width=512, height=512, bounds=BOUNDS, **CAMERA)
    cold = time.perf_counter() - start
    prepare = 0.0
    if r.kernel.fourier:
        spec = r.kernel.fourier[0].spec
        fourier._prepare_cached.cache_clear()
        start = time.perf_counter()
        fourier.prepare(spec).block  # noqa: B018  (prepared again: its time alone)
        prepare = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_peak = _rss("VmHWM")
    warm = math.inf
    for _ in range(3):
        start = time.perf_counter()
        r = fsurf.render(text, width=512, height=512, bounds=BOUNDS, **CAMERA)
        warm = min(warm, time.perf_counter() - start)
    evals = r.stats["evals_per_ray_mean"] * r.stats["rays"]
    p = r.kernel.parameter_array({})
    out = {
        "cold_s": cold,
        "prepare_s": prepare,
        "warm_s": warm,
        "march_s": r.stats["march_s"],
        "evals_per_ray": r.stats["evals_per_ray_mean"],
        "ns_per_eval_march": r.stats["march_s"] * get_num_threads() / evals * 1e9,
        "threads": get_num_threads(),
        "traced_peak_mib": peak / 2**20,
        "rss_before_mib": rss_before,
        "rss_mib": rss_peak,
        "p_mib": p.nbytes / 2**20,
    }
    print(json.dumps(out))


def _rss(field: str) -> float:
    """MiB from /proc/self/status (VmRSS now, VmHWM the peak), NaN where there is none."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return math.nan


def paper_octahedron(folder: Path, quick: bool, log=print) -> None:
    path = octahedron_file(folder, 32)
    text = f'fourier("{path}", terms=125, select=lowest) = 0'
    size = 100 if quick else 500
    fsurf.render(text, width=16, height=16, bounds=BOUNDS, **CAMERA)
    times = []
    for _ in range(1 if quick else 3):
        r = fsurf.render(text, width=size, height=size, bounds=BOUNDS, **CAMERA)
        times.append(r.stats["total_s"])
    paper = PAPER_SECONDS_500 if size == 500 else 4.592
    log(
        f"paper's 125-term octahedron at {size}×{size}: {min(times):.2f} s per frame (fastest of {len(times)}) "
        f"({r.stats['evals_per_ray_mean']:.1f} evaluations/ray, hits {100 * r.stats['hit_fraction']:.0f}%), "
        f"paper: {paper} s on its machine"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.fourier_costs", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes only (a smoke test)")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        _child(args.child)
        return 0
    with tempfile.TemporaryDirectory(prefix="fsurf-fourier-") as tmp:
        folder = Path(tmp)
        print(f"machine: {os.cpu_count()} CPUs; numba threads {__import__('numba').get_num_threads()}")
        evaluation_costs(folder, args.quick)
        if not args.quick:
            render_costs(folder)
        paper_octahedron(folder, args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
