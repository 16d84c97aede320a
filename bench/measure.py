"""callables and depth images → medians of wall time, depth errors, and a description of the machine.

The machine is small and shared, so every timing is a median of several runs
after a warm-up, and everything compared is run side by side in one process.
"""

from __future__ import annotations

import datetime
import math
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np


def median_time(fn: Callable, repeats: int, warmup: int = 1):
    """(median seconds of `repeats` calls after `warmup` untimed ones, the last call's result)."""
    result = None
    for _ in range(warmup):
        result = fn()
    times = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def interleaved(fns: dict[str, Callable], repeats, warmup: int = 0) -> tuple[dict, dict]:
    """Median seconds of each callable, run in turns (a, b, a, b, …) so that noise hits them alike.

    `repeats` is a count, or a dict of counts by name (a slow baseline may
    get one timed run where a fast renderer gets five); `warmup` untimed
    rounds come first. Returns ({name: median seconds}, {name: last result}).
    """
    reps = repeats if isinstance(repeats, dict) else dict.fromkeys(fns, repeats)
    results = dict.fromkeys(fns)
    for _ in range(warmup):
        for name, fn in fns.items():
            results[name] = fn()
    times = {name: [] for name in fns}
    for i in range(max([1, *reps.values()])):
        for name, fn in fns.items():
            if i < max(1, reps[name]):
                start = time.perf_counter()
                results[name] = fn()
                times[name].append(time.perf_counter() - start)
    return {name: statistics.median(ts) for name, ts in times.items()}, results


def budgeted(fns: dict[str, Callable], repeats: int, budget_s: float) -> tuple[dict, dict, dict]:
    """Median seconds of each callable, in turns, within a time budget per callable.

    The first call of each is its warm-up and shows its cost; then up to
    `repeats` timed calls in turns, as many as fit in `budget_s`. A callable
    whose warm-up alone took over `budget_s` is timed by that one call.
    Returns ({name: seconds}, {name: last result}, {name: calls timed}).
    """
    first, last = {}, {}
    for name, fn in fns.items():
        start = time.perf_counter()
        last[name] = fn()
        first[name] = time.perf_counter() - start
    reps = {name: min(repeats, int(budget_s // max(seconds, 1e-9))) for name, seconds in first.items()}
    again = {name: fn for name, fn in fns.items() if reps[name] > 0}
    times, results = interleaved(again, {name: reps[name] for name in again})
    for name in fns:
        if name in again:
            last[name] = results[name]
        else:
            times[name], reps[name] = first[name], 1
    return times, last, reps


def frames(renders: dict[str, Callable], repeats: int, slow_s: float = 1.0) -> dict[str, dict]:
    """fsurf's time per frame for several renders, timed in turns after one warm-up call each.

    Each callable returns a Render. Per name: frame_s (median wall time of
    a whole call once warm), march_s (median of its march time), compile_s
    (the warm-up call's compile or cache load), evals (mean evaluations per
    ray) and the last Render. A render whose warm-up took over `slow_s` is
    timed once, not `repeats` times.
    """
    first = {}
    for name, fn in renders.items():
        start = time.perf_counter()
        first[name] = (fn(), time.perf_counter() - start)
    reps = {name: 1 if seconds > slow_s else repeats for name, (_, seconds) in first.items()}
    marches = {name: [] for name in renders}

    def timed(name, fn):
        def once():
            r = fn()
            marches[name].append(r.stats["march_s"])
            return r

        return once

    times, last = interleaved({name: timed(name, fn) for name, fn in renders.items()}, reps)
    return {
        name: {
            "frame_s": times[name],
            "march_s": statistics.median(marches[name]),
            "compile_s": first[name][0].stats["compile_s"],
            "evals": last[name].stats["evals_per_ray_mean"],
            "render": last[name],
        }
        for name in renders
    }


def errors(depth: np.ndarray, ref: np.ndarray, size: float) -> dict:
    """Depth error against a reference as a fraction of the scene size, and the hit/miss disagreement.

    err_median, err_p99, err_max: over the pixels both hit; mismatch: the
    share of all pixels where one hits and the other does not.
    """
    hit, ref_hit = np.isfinite(depth), np.isfinite(ref)
    both = hit & ref_hit
    err = np.abs(depth[both] - ref[both]) / size
    if err.size == 0:
        err = np.array([math.nan])
    return {
        "err_median": float(np.median(err)),
        "err_p99": float(np.percentile(err, 99)),
        "err_max": float(err.max()),
        "mismatch": float((hit != ref_hit).mean()),
    }


def machine() -> dict:
    """CPU model (from /proc/cpuinfo), cores (physical ones too, with psutil), versions, and the date."""
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    cores = os.cpu_count()
    try:
        import psutil

        cores = f"{psutil.cpu_count(logical=False)} physical, {cores} logical"
    except ImportError:
        pass
    return {
        "cpu": cpu,
        "cores": cores,
        "threads": numba.get_num_threads(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "date": datetime.date.today().isoformat(),
    }
