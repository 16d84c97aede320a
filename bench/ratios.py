"""every scene of the hard, stress and smooth sets → certified's march time ÷ robust's, in turns, one process.

    python -m bench.ratios [--size 160] [--repeats 5] [--only TEXT]

Issue 16 asks that the default method (certified, which never misses a
first root) be no more than 1.1× robust's time on any scene of the
benchmarks. For each scene both methods render at their defaults, taking
turns (robust, certified, robust, …) after a warm-up of each, and the
medians of `stats["march_s"]` are compared; the evaluations per ray (point,
and certified's interval ones) say where the time goes. A scene's two
renders march the same rays, so only the methods differ.
"""

from __future__ import annotations

import argparse
import statistics

from bench.hard_scenes import SCENES
from bench.report import Column, Table, text
from bench.shape import SMOOTH
from bench.stress import SINGULAR, thin_cases


def scenes() -> list[tuple[str, str, dict]]:
    """(name, equation, render options): the hard scenes, the stress suite's singular and thin ones, SMOOTH,
    and fourier() scenes: the time-against-error table's Schwarz P (a direct sum) and the paper's octahedron
    sampled on 32³ (more terms than a direct sum takes by default: a spline)."""
    hard = [(s.name, s.equation, dict(bounds=s.bounds, **s.camera)) for s in SCENES]
    singular = [(e, e, dict(bounds=(-2.0, 2.0), eye=(4, 3, 5))) for e in SINGULAR]
    thin = [(case, text, dict(bounds=box, eye=eye)) for case, (text, box, eye, _, _) in thin_cases(None).items()]
    return hard + singular + thin + SMOOTH + fourier_scenes()


def fourier_scenes() -> list[tuple[str, str, dict]]:
    """The fourier() scenes, where this fsurf has fourier()."""
    from bench import scenes as benchmark_scenes
    from bench.baselines import paper
    from bench.paper_table import OCTA_BOUNDS, OCTA_CAMERA

    if benchmark_scenes.fourier_missing() is not None:
        return []
    octahedron = benchmark_scenes.fourier_spec(
        "octahedron (32³ spline)", "abs(x) + abs(y) + abs(z) - 1", paper.octahedron, 32, OCTA_BOUNDS, None, OCTA_CAMERA
    )
    return [(s.name, s.equation, dict(bounds=s.bounds, **s.camera)) for s in (benchmark_scenes.schwarz_p(), octahedron)]


def compare(size: int, repeats: int, chosen=None) -> Table:
    """The table for `chosen` scenes (default: `scenes()`)."""
    import fsurf

    table = Table(
        f"Certified against robust: march time ({size}x{size}, medians of {repeats} in turns)",
        [
            Column("scene", "scene"),
            Column("solver", "solver"),
            Column("robust_ms", "robust ms", ".2f"),
            Column("certified_ms", "certified ms", ".2f"),
            Column("ratio", "certified ÷ robust", ".2f"),
            Column("robust_evals", "robust evals/ray", ".1f"),
            Column("point_evals", "certified point evals/ray", ".1f"),
            Column("interval_evals", "certified interval evals/ray", ".2f"),
            Column("unproven", "unproven pixels", ".2%"),
        ],
    )
    methods = ("robust", "certified")
    for name, equation, view in chosen or scenes():
        times = {m: [] for m in methods}
        last = {}
        for m in methods:
            fsurf.render(equation, width=16, height=16, method=m, **view)  # compiles, or loads
        for _ in range(repeats):
            for m in methods:
                last[m] = fsurf.render(equation, width=size, height=size, method=m, **view)
                times[m].append(last[m].stats["march_s"])
        robust, certified = (statistics.median(times[m]) for m in methods)
        stats = last["certified"].stats
        table.rows.append(
            dict(
                scene=name,
                solver=stats.get("solver", ""),
                robust_ms=1e3 * robust,
                certified_ms=1e3 * certified,
                ratio=certified / robust if robust > 0 else float("nan"),
                robust_evals=last["robust"].stats["evals_per_ray_mean"],
                point_evals=stats["evals_per_ray_mean"],
                interval_evals=stats.get("interval_evals_per_ray_mean", 0.0),
                unproven=stats.get("unproven_fraction", 0.0),
            )
        )
    slower = [row["scene"] for row in table.rows if row["ratio"] > 1.1]
    table.notes.append(f"more than 1.1× robust: {', '.join(slower) if slower else 'none'}")
    return table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.ratios", description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=160, help="pixels a side (default 160, the stress suite's)")
    parser.add_argument("--repeats", type=int, default=5, help="renders per method and scene (default 5)")
    parser.add_argument("--only", default=None, help="only the scenes whose name holds this text")
    args = parser.parse_args(argv)
    chosen = [s for s in scenes() if args.only is None or args.only in s[0]]
    print(text(compare(args.size, args.repeats, chosen)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
