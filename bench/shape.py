"""the certified marcher's cell shape (fsurf.march.frustum.hierarchy) → march seconds and hits, in turns, per scene.

    python -m bench.shape [--size 256] [--aspect 1,2,2.5,3] [--repeats 3]

How deep a frustum cell may be before it is cut in depth (ASPECT, times its
width) decides how many cells a ray meets and how much each one's bounds
rule out. For each scene (bench.hard_scenes' hard scenes and a few smooth
ones) every value is rendered in this process, the values taking turns, and
the median `stats["march_s"]` is printed as a ratio to the first value's,
with whether the hits are the first value's and how far their depths moved
(a share of the scene size). The compiled marcher reads the shape at each
call, so nothing is compiled again.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from bench.hard_scenes import SCENES
from bench.report import Column, Table, text

SMOOTH = [  # (name, equation, render options): scenes beside the hard ones, where F is smooth
    ("bounded eggcrate", "sin(x) sin(y) sin(z) = -0.1", dict(bounds=(-5, 5))),
    ("gyroid", "sin(x) cos(y) + sin(y) cos(z) + sin(z) cos(x) = 0", dict(bounds=(-5, 5))),
    ("thin shell", "abs(x^2+y^2+z^2-1) = 0.001", dict(bounds=(-2, 2), eye=(2.4, 1.8, 3))),
    ("bumpy sphere", "x^2 + y^2 + z^2 + 0.3 sin(4x) sin(4y) sin(4z) = 1", dict(bounds=(-2, 2), eye=(2.4, 1.8, 3))),
    ("exp, log, atan2", "exp(-x^2) + log(1 + y^2) + atan2(z, x) = 0.8", dict(bounds=(-3, 3))),
    ("a domain edge", "sqrt(1 - x^2 - y^2) = z + 0.2 sin(5x)", dict(bounds=(-1.5, 1.5), eye=(3.6, 2.7, 4.5))),
]


def scenes() -> list[tuple[str, str, dict]]:
    """(name, equation, render options) of every scene scanned: the hard ones, then SMOOTH."""
    return [(s.name, s.equation, dict(bounds=s.bounds, **s.camera)) for s in SCENES] + SMOOTH


def scan(aspects: list[float], size: int, repeats: int, chosen=None) -> Table:
    """The table for `chosen` scenes (default: `scenes()`), each ASPECT value's march time against the first's."""
    import fsurf
    from fsurf.march import frustum

    shape = frustum.hierarchy()
    columns = [Column("scene", "scene"), Column("solver", "solver")]
    columns += [Column(f"x{a:g}", f"ASPECT {a:g}: time ×", ".2f") for a in aspects[1:]]
    columns += [Column(f"hits{a:g}", f"ASPECT {a:g}: hits") for a in aspects[1:]]
    columns.append(Column("base_ms", f"ASPECT {aspects[0]:g}: march ms", ".1f"))
    table = Table(f"Cell shape: march time against ASPECT {aspects[0]:g} ({size}x{size})", columns)
    original = frustum.hierarchy
    try:
        for name, equation, view in chosen or scenes():
            times = {a: [] for a in aspects}
            renders = {}
            for _ in range(repeats + 1):  # the first round warms up (and compiles)
                for a in aspects:
                    cells = shape.copy()
                    cells[2] = a
                    frustum.hierarchy = lambda cells=cells: cells
                    r = fsurf.render(equation, width=size, height=size, **view)
                    renders[a] = r
                    times[a].append(r.stats["march_s"])
            base, first = statistics.median(times[aspects[0]][1:]), renders[aspects[0]]
            row = {"scene": name, "solver": first.stats["solver"].split(" (")[0], "base_ms": 1e3 * base}
            for a in aspects[1:]:
                r = renders[a]
                both = r.hit & first.hit
                moved = np.abs(r.depth[both] - first.depth[both]).max(initial=0.0) / r.scene.size()
                differ = int((r.hit != first.hit).sum())
                row[f"x{a:g}"] = statistics.median(times[a][1:]) / base
                row[f"hits{a:g}"] = f"same, depth ±{moved:.0e}" if differ == 0 else f"{differ} pixels differ"
            table.rows.append(row)
    finally:
        frustum.hierarchy = original
    table.notes.append(
        f"medians of {repeats} renders per value after a warm-up, the values in turns; time ×: against "
        f"ASPECT {aspects[0]:g}; depth ±: the largest depth change of a pixel both hit, a share of the scene size"
    )
    return table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.shape", description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--aspect", default="1,2,2.5,3", help="ASPECT values, the first the baseline")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    print(text(scan([float(a) for a in args.aspect.split(",")], args.size, args.repeats)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
