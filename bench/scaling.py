"""pixel counts 64² … 2048² and thread counts 1, 2 → march time, so the growth of the cost is visible.

The bounded eggcrate with fsurf's defaults; march time only (the stats'
march_s: the compiled, parallel part), median of several frames after a
warm-up, with the thread count set by numba.set_num_threads and restored.
"""

from __future__ import annotations

import statistics

import numba

from bench import scenes
from bench.report import Column, Table

SIZES, QUICK_SIZES = (64, 128, 256, 512, 1024, 2048), (64, 128, 256)
REPEATS, QUICK_REPEATS = 3, 3


def march_seconds(spec, pixels: int, repeats: int) -> tuple[float, dict]:
    spec.render(pixels)  # warm-up
    stats = [spec.render(pixels).stats for _ in range(repeats)]
    return statistics.median(s["march_s"] for s in stats), stats[-1]


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    spec = scenes.EGGCRATE
    sizes = QUICK_SIZES if quick else SIZES
    repeats = QUICK_REPEATS if quick else REPEATS
    most = numba.config.NUMBA_NUM_THREADS
    threads = sorted({1, min(2, most), most})
    rows = []
    try:
        for pixels in sizes:
            row = {"pixels": f"{pixels}x{pixels}", "rays": pixels * pixels}
            for n in threads:
                numba.set_num_threads(n)
                seconds, stats = march_seconds(spec, pixels, repeats)
                row[f"march_{n}"] = seconds
                row["evals"] = stats["evals_per_ray_mean"]
            one = row["march_1"]
            row["ns_per_ray"] = 1e9 * one / row["rays"]
            row["ns_per_eval"] = 1e9 * one / (row["rays"] * row["evals"])
            row["speedup"] = one / row[f"march_{threads[-1]}"]
            rows.append(row)
            log(f"  scaling: {pixels}² done")
    finally:
        numba.set_num_threads(most)
    columns = [Column("pixels", "pixels"), Column("rays", "rays", ",")]
    columns += [Column(f"march_{n}", f"march s, {n} thread{'s' if n > 1 else ''}", ".4f") for n in threads]
    columns += [
        Column("speedup", f"1 -> {threads[-1]} threads", ".2f"),
        Column("evals", "evals/ray", ".2f"),
        Column("ns_per_ray", "ns/ray, 1 thread", ".0f"),
        Column("ns_per_eval", "ns/eval, 1 thread", ".0f"),
    ]
    note = f"The bounded eggcrate, default settings; medians of {repeats} frames after a warm-up."
    return [Table("Scaling: march time against pixels and threads", columns, rows, [note])]
