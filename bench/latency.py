"""fresh and warm processes → the latency a user feels: compile, first image, re-render, peak memory.

- Cold cache: a new process with an empty FSURF_CACHE_DIR renders an
  equation it has never seen, so the kernel is generated and compiled (the
  marcher still comes from numba's cache; in the full run a second process
  with an empty NUMBA_CACHE_DIR too shows a machine's very first render).
- Warm cache: another new process with the now-filled cache: time to first
  image, interpreter start-up included.
- Re-render after a parameter change, in this process: a new value of
  `a := …` is a runtime argument, so nothing recompiles (checked).
- Peak memory (ru_maxrss) of a process rendering 1024×1024, beside one that
  renders 8×8, and of a 64³ full Fourier series render when fourier() exists.
- Start-up (bench.startup): a new process to a cached 256² PNG beside
  POV-Ray's, a new equation, the imports by package, shading at 512², a
  machine's first render, each against issue 19's goal.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import scenes
from bench.measure import median_time
from bench.report import Column, Table

EQUATION = "x^4 - 5 x^2 + y^4 - 5 y^2 + z^4 - 5 z^2 + 11.8 = 0"  # the tanglecube
PARAMETRIC = "a := {a}; x^4 - 5 x^2 + y^4 - 5 y^2 + z^4 - 5 z^2 + a = 0"
BOUNDS = (-3.0, 3.0)
EYE = (7.2, 5.4, 9.0)
FIRST_IMAGE, QUICK_FIRST_IMAGE = 512, 128
MEMORY, QUICK_MEMORY = 1024, 512
FOURIER_GRID, FOURIER_IMAGE = 64, 256

# The child process: renders the sizes it is given and reports, for each, its time and the process's
# memory: resident before it, and the peak while it ran (Linux's VmHWM, reset before each render through
# /proc/self/clear_refs; elsewhere ru_maxrss, the peak of the whole process so far).
CHILD = r"""
import json, resource, sys, time
start = time.perf_counter()
import fsurf
imported = time.perf_counter()


def status_mb(key):
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass


job = json.loads(sys.argv[1])
out = {"import_s": imported - start, "renders": []}
for pixels in job["sizes"]:
    before = status_mb("VmRSS")
    reset_peak()
    t = time.perf_counter()
    r = fsurf.render(job["text"], width=pixels, height=pixels, bounds=job["bounds"], eye=job["eye"])
    seconds = time.perf_counter() - t
    s = {k: v for k, v in r.stats.items() if isinstance(v, (int, float, bool))}
    del r
    out["renders"].append({"pixels": pixels, "seconds": seconds, "rss_mb": before, "peak_mb": status_mb("VmHWM"), **s})
out["total_s"] = time.perf_counter() - start
print(json.dumps(out))
"""


def child(text: str, sizes: list[int], env: dict | None = None, bounds=BOUNDS, eye=EYE) -> dict:
    """Run CHILD in a new interpreter; adds wall_s, the process's whole life seen from outside."""
    job = json.dumps({"text": text, "sizes": sizes, "bounds": bounds, "eye": eye})
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", CHILD, job],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        timeout=900,
    )
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(done.stderr.strip().splitlines()[-1] if done.stderr.strip() else "child failed")
    return {**json.loads(done.stdout.strip().splitlines()[-1]), "wall_s": wall}


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    rows = []
    first_px = QUICK_FIRST_IMAGE if quick else FIRST_IMAGE

    def add(what, value, unit, detail="", **extra):
        rows.append({"what": what, "value": value, "unit": unit, "detail": detail, **extra})

    with tempfile.TemporaryDirectory(prefix="fsurf-bench-cache-") as cache:
        env = {"FSURF_CACHE_DIR": cache}
        if not os.environ.get("NUMBA_CACHE_DIR"):  # else numba's cache is outside fsurf's folder already
            # numba's cache lives in fsurf's folder: the empty one shares this machine's, so that only the
            # kernel is cold (a marcher compiled from nothing is the full run's row below, not this one)
            from fsurf import jitcache

            shared = jitcache.cache_dir() / "numba"
            shared.mkdir(parents=True, exist_ok=True)
            os.symlink(shared, Path(cache) / "numba", target_is_directory=True)
        cold = child(EQUATION, [first_px], env)
        r = cold["renders"][0]
        add("cold cache: compile a new equation", r["kernel_compile_s"], "s", "kernel generated and compiled")
        add(f"cold cache: first {first_px}² image", r["seconds"], "s", f"process {cold['wall_s']:.2f} s in all")
        warm = child(EQUATION, [first_px], env)
        r = warm["renders"][0]
        add(
            f"warm cache: new process to first {first_px}² image",
            warm["wall_s"],
            "s",
            f"start-up and import {warm['import_s']:.2f} s, render {r['seconds']:.3f} s "
            f"(kernel {'from cache' if r['kernel_cached'] else 'compiled'}, load {r['compile_s']:.3f} s)",
        )
        log("  latency: cold and warm processes done")
        if not quick:
            with tempfile.TemporaryDirectory(prefix="fsurf-bench-numba-") as numba_cache:
                first = child(EQUATION, [first_px], {"FSURF_CACHE_DIR": numba_cache, "NUMBA_CACHE_DIR": numba_cache})
            r = first["renders"][0]
            add(
                "a machine's first render (marcher compiled too)",
                r["compile_s"],
                "s",
                f"first image {r['seconds']:.2f} s, process {first['wall_s']:.2f} s",
            )
            log("  latency: first-ever render done")

    # -- re-render after a parameter change, in this process
    import fsurf
    from fsurf.kernels import surface as kernel

    values = iter(11.8 - 0.05 * i for i in range(100))
    stats = []

    def rerender():
        r = fsurf.render(PARAMETRIC.format(a=next(values)), width=first_px, height=first_px, bounds=BOUNDS, eye=EYE)
        stats.append(r.stats)
        return r

    rerender()  # the first value compiles the kernel, or loads it from the disk cache
    stats.clear()
    compiled_before = kernel.compile_count
    seconds, _ = median_time(rerender, 3 if quick else 7, warmup=0)
    recompiled = kernel.compile_count - compiled_before
    march = statistics.median(s["march_s"] for s in stats)
    lookup = statistics.median(s["compile_s"] for s in stats)
    add(
        f"re-render {first_px}² after a parameter change",
        seconds,
        "s",
        f"march {march:.3f} s, kernel lookup {lookup:.3f} s, the rest (parse, camera, shading) "
        f"{seconds - march - lookup:.3f} s; recompiles: {recompiled}",
        recompiles=recompiled,
    )

    # -- peak memory: a small render first, so that compiling and loading are done before the one measured
    mem_px = QUICK_MEMORY if quick else MEMORY
    big = child(EQUATION, [8, mem_px])
    before, during = big["renders"][1]["rss_mb"], big["renders"][1]["peak_mb"]
    add(
        f"peak memory of a {mem_px}² render",
        during - before,
        "MB",
        f"above the {before:.0f} MB the process held before it (imports, compiled code); peak {during:.0f} MB",
    )
    missing = scenes.fourier_missing()
    if missing is None and not quick:
        path = scenes.fourier_data(
            "abs(x) + abs(y) + abs(z) - 1",
            lambda x, y, z: abs(x) + abs(y) + abs(z) - 1,
            FOURIER_GRID,
            (-1.5, 1.5),
            Path(scenes.fourier_folder()) / f"octahedron-{FOURIER_GRID}.npz",
        )
        series = child(f'fourier("{path}") = 0', [8, FOURIER_IMAGE], bounds=(-1.5, 1.5), eye=(2.4, 1.8, 3.0))
        # the first render prepares the series (cached by file): measure it, and the frame after it
        first, again = series["renders"]
        terms = FOURIER_GRID**3
        broadcast_gb = FOURIER_IMAGE**2 * terms * 16 / 1e9
        add(
            f"peak memory of a full {FOURIER_GRID}³ Fourier series render ({FOURIER_IMAGE}²)",
            max(first["peak_mb"] - first["rss_mb"], again["peak_mb"] - again["rss_mb"]),
            "MB",
            f"{terms:,} terms; the paper's points x terms array would take {broadcast_gb:,.0f} GB; "
            f"first render {first['seconds']:.2f} s (prepares the series), {FOURIER_IMAGE}² {again['seconds']:.2f} s",
        )
    else:
        add(f"peak memory of a full {FOURIER_GRID}³ Fourier series render", None, "MB", missing or "full run only")
    log("  latency: memory done")
    columns = [Column("what", "what"), Column("value", "value", ".4g"), Column("unit", "unit"), Column("detail", "")]
    note = (
        "Each process is started from this one. Memory: resident set of the child, its peak during the render "
        "measured (VmHWM reset just before) less what it held before."
    )
    from bench import startup

    return [Table("Latency a user feels", columns, rows, [note]), *startup.run(quick=quick, log=log)]
