"""the paper's three scenes at its three sizes → fsurf's time per frame beside the paper's algorithm in NumPy.

The scenes of the paper's timing table: the 125-term Fourier octahedron
(a 32³ sampled |x| + |y| + |z| − 1 over [−1.5, 1.5]³), the eggcrate
sin x sin y sin z = −0.1 bounded by [−5, 5]³, and the same eggcrate
unbounded, at 50², 100² and 500². For each cell: fsurf's default renderer and
its `monotone` method (the paper's algorithm, compiled), and
`baselines.paper` (the paper's algorithm in NumPy) on the same rays with the
same step limits, timed in turns in this process. The paper's own seconds
are printed beside them; they come from another machine.
"""

from __future__ import annotations

import statistics

import numpy as np

from bench import scenes
from bench.baselines import paper
from bench.measure import budgeted
from bench.report import Column, Table

SIZES, QUICK_SIZES = (50, 100, 500), (50,)
REPEATS, QUICK_REPEATS = 5, 3
BUDGET_S, QUICK_BUDGET_S = 30.0, 2.0  # timed seconds per renderer and cell at most: slow frames repeat less

PUBLISHED = {  # seconds per frame in the paper's table, at 50², 100², 500²
    "octahedron (125 terms)": (1.186, 4.592, 116.0),
    "eggcrate bounded": (0.094, 0.294, 10.53),
    "eggcrate unbounded": (0.171, 0.545, 19.66),
}
OCTA_BOUNDS = (-1.5, 1.5)
OCTA_CAMERA = {"eye": (2.4, 1.8, 3.0), "fov": 40}
OCTA_GRID, OCTA_TERMS_PER_AXIS = 32, 5  # 5³ = 125 terms, the paper's


def _scenes():
    """(name, fsurf spec or None without fourier(), spec giving the rays and step limits, baseline field)."""
    octa_rays = scenes.Spec(
        "octahedron", "abs(x) + abs(y) + abs(z) = 1", OCTA_BOUNDS, paper.octahedron, camera=OCTA_CAMERA
    )
    series = paper.FourierSeries(
        paper.sample(paper.octahedron, OCTA_GRID, *OCTA_BOUNDS), *OCTA_BOUNDS, OCTA_TERMS_PER_AXIS
    )
    octa = None
    if scenes.fourier_missing() is None:
        octa = scenes.fourier_spec(
            "octahedron",
            "abs(x) + abs(y) + abs(z) - 1",
            paper.octahedron,
            OCTA_GRID,
            OCTA_BOUNDS,
            terms=series.terms,
            camera=OCTA_CAMERA,
        )
    return [
        ("octahedron (125 terms)", octa, octa_rays, series),
        ("eggcrate bounded", scenes.EGGCRATE, scenes.EGGCRATE, scenes.EGGCRATE.field),
        ("eggcrate unbounded", scenes.EGGCRATE_UNBOUNDED, scenes.EGGCRATE_UNBOUNDED, scenes.EGGCRATE.field),
    ]


def _recording(spec: scenes.Spec, pixels: int, marches: list, **options):
    """A render of the scene that also notes its march time in `marches`."""

    def once():
        r = spec.render(pixels, **options)
        marches.append(r.stats["march_s"])
        return r

    return once


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    sizes = QUICK_SIZES if quick else SIZES
    repeats = QUICK_REPEATS if quick else REPEATS
    rows, compile_notes = [], []
    for name, spec, ray_spec, field in _scenes():
        if spec is not None:
            first = spec.render(8)  # the first call in this process: compile, or load from the disk cache
            how = "loaded from the disk cache" if first.stats["kernel_cached"] else "compiled"
            compile_notes.append(f"{name}: first call {first.stats['compile_s']:.3f} s (kernel {how})")
        for px in sizes:
            rays = ray_spec.render(px, method="monotone")
            s = rays.scene.march_settings()

            def baseline(o=rays.origins, d=rays.directions, s=s, field=field, bounds=ray_spec.bounds):
                return paper.render(field, o, d, bounds, s.min_step, s.max_step, s.max_distance, s.max_steps)

            fns = {"baseline": baseline}
            marches = {"fsurf": [], "monotone": []}  # march seconds of every frame after the warm-up
            if spec is not None:
                fns["fsurf"] = _recording(spec, px, marches["fsurf"])
                fns["monotone"] = _recording(spec, px, marches["monotone"], method="monotone")
            times, last, reps = budgeted(fns, repeats, QUICK_BUDGET_S if quick else BUDGET_S)
            depth, _, _, evals = last["baseline"]
            row = {
                "scene": name,
                "size": f"{px}x{px}",
                "baseline_s": times["baseline"],
                "baseline_evals": float(evals.mean()),
                "frames": "/".join(str(reps[k]) for k in ("fsurf", "monotone", "baseline") if k in reps),
                "paper_s": PUBLISHED[name][SIZES.index(px)],
            }
            if spec is None:
                row["fsurf_s"] = "needs fourier()"
            else:
                fs, mono = last["fsurf"], last["monotone"]
                row |= {
                    "fsurf_s": times["fsurf"],
                    "fsurf_march_s": statistics.median(marches["fsurf"][1:] or marches["fsurf"]),
                    "fsurf_evals": fs.stats["evals_per_ray_mean"],
                    "monotone_s": times["monotone"],
                    "monotone_evals": mono.stats["evals_per_ray_mean"],
                    "speedup": times["baseline"] / times["fsurf"],
                    "speedup_monotone": times["baseline"] / times["monotone"],
                    "same_hits": float((np.isfinite(depth) == mono.hit).mean()),
                }
            rows.append(row)
            log(f"  paper table: {name} {px}² done")
    columns = [
        Column("scene", "scene"),
        Column("size", "size"),
        Column("fsurf_s", "fsurf s", ".4f"),
        Column("fsurf_march_s", "of which march", ".4f"),
        Column("fsurf_evals", "evals/ray", ".1f"),
        Column("monotone_s", "fsurf monotone s", ".4f"),
        Column("baseline_s", "NumPy paper s", ".4f"),
        Column("baseline_evals", "evals/ray", ".1f"),
        Column("speedup", "paper/fsurf", ".1f"),
        Column("speedup_monotone", "paper/monotone", ".1f"),
        Column("same_hits", "same hits", ".2%"),
        Column("frames", "frames fsurf/mono/NumPy"),
        Column("paper_s", "published s (other machine)", ".3f"),
    ]
    notes = [
        "Seconds per frame: medians of frames timed in turns after a warm-up; fsurf's is a whole `render` call "
        "(parse, cached kernel, march, shade), compile time apart. 'NumPy paper' is bench/baselines/paper.py, the "
        "paper's monotone Newton in NumPy on the same rays and step limits. Frames slower than a few seconds are "
        f"repeated less (at most {BUDGET_S:g} s each per cell; one that takes longer is timed once: "
        "see 'frames'). 'same hits': pixels where it and fsurf's monotone method agree on hit or miss. The "
        "octahedron is sampled periodically (32 samples a period), as the paper's fftn took it. fsurf marches on "
        "every core (numba threads); NumPy runs on one.",
        "Compile or cache load, first call in this process: " + ("; ".join(compile_notes) or "-"),
    ]
    missing = scenes.fourier_missing()
    if missing:
        notes.append(f"The octahedron's fsurf columns: {missing}; its baseline needs nothing from fsurf.")
    return [Table("The paper's table, reproduced", columns, rows, notes)]
