"""command line → the benchmark parts in order, their tables printed, and CSV, plot and RESULTS.md written.

    python -m bench [--quick] [--parts paper,pareto,mesh,latency,scaling,skip,hard] [--csv FILE] [--plot FILE.png]
                    [--results FILE.md]

A full run of every part writes bench/RESULTS.md and bench/pareto.png unless
told otherwise; a quick run (the smoke test's sizes) writes only what it is
asked to. The parts are imported when they run, so `fsurf --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import time
from pathlib import Path

PARTS = ("paper", "pareto", "mesh", "latency", "scaling", "skip", "hard")
MODULES = {
    "paper": "bench.paper_table",
    "pareto": "bench.pareto",
    "mesh": "bench.mesh",
    "latency": "bench.latency",
    "scaling": "bench.scaling",
    "skip": "bench.skipping",
    "hard": "bench.hard_scenes",
    "kernels": "bench.kernel_costs",  # not in a default run (minutes of timing): `--parts kernels`
    "stress": "bench.stress",  # not in a default run: `--stress`
    "inputs": "bench.inputs",  # not in a default run (minutes, gigabytes): `--parts inputs`
}
HERE = Path(__file__).resolve().parent


def run(quick: bool = False, parts=PARTS, log=print) -> dict:
    """Run the parts in order (mesh reads pareto's points); returns {part: [Table, ...]}."""
    results = {}
    for name in parts:
        start = time.perf_counter()
        log(f"[{name}]")
        tables = importlib.import_module(MODULES[name]).run(quick=quick, previous=results, log=log)
        results[name] = tables
        from bench import report

        for table in tables:
            log("\n" + report.text(table))
        log(f"[{name}] {time.perf_counter() - start:.0f} s\n")
    return results


def plot_points(results: dict) -> list[dict]:
    """The Pareto plot's points: fsurf's sweep, and marching cubes' total time at each grid."""
    points = [row for t in results.get("pareto", []) for row in t.rows]
    for t in results.get("mesh", []):
        points += [{**row, "method": "marching cubes", "frame_s": row["total_s"]} for row in t.rows]
    return points


def headlines(results: dict) -> list[str]:
    """A few lines computed from the tables: the paper's cells, fsurf's defaults, where meshes get slower."""
    lines = []
    for t in results.get("paper", []):
        for row in t.rows:
            if isinstance(row.get("fsurf_s"), float):
                lines.append(
                    f"- {row['scene']} {row['size']}: fsurf {row['fsurf_s']:.4f} s, the paper's algorithm in NumPy "
                    f"{row['baseline_s']:.4f} s: {row['speedup']:.1f}x (published: {row['paper_s']:g} s elsewhere)"
                )
    from fsurf.lang.words import METHODS

    for t in results.get("pareto", []):
        for row in t.rows:
            if row["method"] == METHODS[0] and row["point"] == "default":  # the default method's own row
                lines.append(
                    f"- {row['scene']}, fsurf defaults: {row['frame_s']:.4f} s/frame, {row['evals']:.1f} evals/ray, "
                    f"depth error p99 {row['err_p99']:.1e}, hit/miss differs on {row['mismatch']:.2%}"
                    + (" (on the Pareto front)" if row.get("front") == "*" else "")
                )
    for t in results.get("hard", [])[:1]:
        for scene in dict.fromkeys(row["scene"] for row in t.rows):
            by = {row["method"]: row for row in t.rows if row["scene"] == scene}
            if "robust" in by and "certified" in by:
                r, c = by["robust"], by["certified"]
                lines.append(
                    f"- {scene}: robust misses {r['missed']} first hits ({r['missed_share']:.2%}) in "
                    f"{r['march_s']:.4f} s, certified {c['missed']} in {c['march_s']:.4f} s"
                )
    for t in results.get("mesh", []):
        for scene in dict.fromkeys(row["scene"] for row in t.rows):
            slower = [r for r in t.rows if r["scene"] == scene and r.get("mesh_over_fsurf", 0) > 1]
            if slower:
                r = slower[0]
                lines.append(
                    f"- {scene}: from a {r['grid']}³ grid (p99 error {r['err_p99']:.1e}) marching cubes takes "
                    f"{r['total_s']:.3f} s, fsurf {r['fsurf_s']:.4f} s at that accuracy or better"
                )
    return lines


def write_markdown(results: dict, path: Path, plot: Path | None, quick: bool, seconds: float, load=None) -> None:
    from bench import report
    from bench.measure import machine

    m = machine()
    lines = [
        "# fsurf benchmarks",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores ({m['threads']} numba threads); Python {m['python']}, "
        f"NumPy {m['numpy']}, numba {m['numba']}. Date: {m['date']}. "
        f"Command: `python -m bench{' --quick' if quick else ''}` ({seconds / 60:.1f} minutes"
        + (f"; load average {load[0]:.1f} before, {load[1]:.1f} after" if load else "")
        + ").",
        "",
        "Everything compared is run in one process on this machine, timed in turns, as medians after a warm-up; "
        "compile time is reported apart from frame time. The machine is small and shared, so trust ratios "
        "more than absolute seconds. Regenerate this file with `python -m bench`.",
        "",
        "## Headlines",
        "",
        *headlines(results),
        "",
    ]
    titles = {
        "paper": "## 1. The paper's table",
        "pareto": "## 2. Time against error",
        "mesh": "## 3. The mesh baseline",
        "latency": "## 4. Latency",
        "scaling": "## 5. Scaling",
        "skip": "## 6. Skipping work a scene does not need",
        "hard": "## 8. Hard scenes: missed first hits per method (issue 16)",
        "stress": "## Stress cases",
        "inputs": "## 7. Big inputs",
    }
    for name, tables in results.items():
        lines += [titles[name], ""]
        if name == "pareto" and plot is not None:
            lines += [f"![time against error]({plot.name})", ""]
        lines += [report.markdown(t) for t in tables]
    path.write_text("\n".join(lines))


def _load() -> float | None:
    """The one-minute load average (other work on the machine skews timings), None where unknown."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `fsurf bench` and `python -m bench`."""
    parser.add_argument(
        "--quick", action="store_true", help="small sizes and few sweeps, the smoke test (default: off: a full run)"
    )
    parser.add_argument(
        "--parts",
        default=",".join(PARTS),
        metavar="PART,...",
        help=f"comma-separated, from {','.join(PARTS)} (default: all of them)",
    )
    parser.add_argument("--csv", metavar="FILE", help="every row of every table as CSV (default: none)")
    parser.add_argument(
        "--plot", metavar="FILE.png", help="the Pareto plot, needs matplotlib (default: bench/pareto.png on a full run)"
    )
    parser.add_argument(
        "--results",
        metavar="FILE.md",
        help="write the tables as Markdown (default: bench/RESULTS.md on a full run, else none)",
    )
    parser.add_argument(
        "--stress", action="store_true", help="the stress cases' costs and miss rates, alone (default: off)"
    )


def from_args(args) -> int:
    from bench import report

    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    if args.stress:
        parts = ["stress"]
    unknown = [p for p in parts if p not in MODULES]
    if unknown:
        print(f"error: unknown part '{unknown[0]}' (one of {', '.join(MODULES)})")
        return 2
    complete = not args.quick and parts == list(PARTS)
    results_path = Path(args.results) if args.results else (HERE / "RESULTS.md" if complete else None)
    plot_path = Path(args.plot) if args.plot else (HERE / "pareto.png" if complete else None)
    start, load_before = time.perf_counter(), _load()
    results = run(quick=args.quick, parts=parts)
    seconds, load = time.perf_counter() - start, (load_before, _load())
    if args.csv:
        report.write_csv([(name, t) for name, tables in results.items() for t in tables], args.csv)
        print(f"wrote {args.csv}")
    if plot_path is not None and "pareto" in results:
        if report.plot_pareto(plot_points(results), plot_path):
            print(f"wrote {plot_path}")
        else:
            print("plot skipped: install fsurf[bench] (matplotlib)")
            plot_path = None
    if results_path is not None:
        write_markdown(results, results_path, plot_path, args.quick, seconds, load if None not in load else None)
        print(f"wrote {results_path}")
    print(f"bench finished in {seconds:.0f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return from_args(parser.parse_args(argv))
