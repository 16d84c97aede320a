"""Adaptive supersampling against full supersampling: time, rays and evaluations per pixel, and the difference.

`python -m bench.adaptive_aa [--size 256] [--repeats 3] [--aa 2,4] [--scenes torus,barth]` renders
the paper's three scenes (the 125-term Fourier octahedron, the bounded and
the unbounded eggcrate), the torus and Barth's sextic with `aa N` twice:
full (`set adaptive_aa=0`, every pixel N×N rays) and adaptive (the default:
only pixels at edges get N×N). Renders alternate in this process and the
table quotes median seconds, wall clock and CPU (all threads: steadier on a
shared machine), so a noisy machine slows both alike. The last
columns compare the adaptive image with the full one: the largest channel
difference, and the share of pixels past the golden tests' threshold.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from bench import paper_table, scenes
from fsurf import image

GOLDEN_THRESHOLD = 0.02  # tests/test_golden.py's FAIL_THRESHOLD
BARTH = scenes.Spec(
    "barth sextic",
    "phi := (1 + sqrt(5)) / 2; "
    "4 (phi^2 x^2 - y^2) (phi^2 y^2 - z^2) (phi^2 z^2 - x^2) - (1 + 2 phi) (x^2 + y^2 + z^2 - 1)^2 = 0",
    (-1.8, 1.8),
    lambda x, y, z: np.zeros_like(x),  # unused here: the table compares fsurf with itself
    camera={"eye": (4.5, 3.5, 5.5), "fov": 38},
)


def bench_scenes() -> list[scenes.Spec]:
    """The paper's three scenes (the octahedron only where fsurf has fourier()), the torus, Barth's sextic."""
    paper = [spec for _, spec, _, _ in paper_table._scenes() if spec is not None]
    return [*paper, scenes.TORUS, BARTH]


def compare(spec: scenes.Spec, pixels: int, aa: int, repeats: int) -> dict:
    """Median seconds and per-pixel figures for full and adaptive AA, and how far apart their images are."""
    modes = {"full": {"adaptive_aa": 0}, "adaptive": {"adaptive_aa": 1}}
    for settings in modes.values():  # compile and warm up outside the clock
        spec.render(16, aa=aa, settings=settings)
    seconds = {mode: [] for mode in modes}
    cpu = {mode: [] for mode in modes}
    renders = {}
    for _ in range(repeats):
        for mode, settings in modes.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            renders[mode] = spec.render(pixels, aa=aa, settings=settings)
            seconds[mode].append(time.perf_counter() - start)
            cpu[mode].append(time.process_time() - start_cpu)
    full, adaptive = renders["full"], renders["adaptive"]
    difference = image.compare(adaptive.rgba, full.rgba, failthresh=GOLDEN_THRESHOLD)
    row = {"scene": spec.name, "aa": aa}
    for mode, r in renders.items():
        row[f"{mode}_s"] = statistics.median(seconds[mode])
        row[f"{mode}_cpu"] = statistics.median(cpu[mode])
        row[f"{mode}_rays"] = r.stats["rays"] / r.depth.size
        row[f"{mode}_evals"] = r.stats["evals_per_ray_mean"]
    row["share"] = adaptive.stats["supersampled_fraction"]
    row["max_diff"] = difference.maxerror
    row["fail"] = difference.fail_fraction
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.adaptive_aa", description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256, help="pixels per side (default 256)")
    parser.add_argument("--repeats", type=int, default=3, help="timed renders per mode and cell (default 3)")
    parser.add_argument("--aa", default="2,4", help="supersampling factors, comma-separated (default 2,4)")
    parser.add_argument("--scenes", help="only the scenes whose names contain one of these words, comma-separated")
    args = parser.parse_args(argv)
    factors = [int(a) for a in args.aa.split(",")]
    print(f"adaptive vs full supersampling at {args.size}², median of {args.repeats} (seconds per frame)")
    header = (
        f"{'scene':<20}{'aa':>3}{'full s':>8}{'adapt s':>8}{'speedup':>8}{'cpu s':>14}{'cpu ×':>7}"
        f"{'rays/px':>14}{'evals/px':>16}{'share':>7}{'max diff':>9}{'fail %':>7}"
    )
    print(header)
    print("-" * len(header))
    chosen = [spec for spec in bench_scenes() if not args.scenes or any(w in spec.name for w in args.scenes.split(","))]
    for spec in chosen:
        for aa in factors:
            r = compare(spec, args.size, aa, args.repeats)
            print(
                f"{r['scene']:<20}{aa:>3}{r['full_s']:>8.3f}{r['adaptive_s']:>8.3f}"
                f"{r['full_s'] / r['adaptive_s']:>7.2f}x"
                f"{r['full_cpu']:>7.2f}→{r['adaptive_cpu']:<6.2f}{r['full_cpu'] / r['adaptive_cpu']:>6.2f}x"
                f"{r['full_rays']:>7.2f}→{r['adaptive_rays']:<6.2f}"
                f"{r['full_evals']:>8.1f}→{r['adaptive_evals']:<7.1f}"
                f"{100 * r['share']:>6.1f}%{r['max_diff']:>9.4f}{100 * r['fail']:>7.3f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
