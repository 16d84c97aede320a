"""grid sizes 32 … 256 → marching cubes' time and depth error, beside fsurf's at the same accuracy.

The mesh baseline (`baselines.mesh`: sample, marching cubes, cast the same
rays with Embree) on the scenes of the time-against-error part, at its
image size and against its references. Each row shows the mesh's total time
(sampling + meshing + casting) and its casting time alone (what a frame costs
once the mesh exists), its errors, and the fastest fsurf setting from the
time-against-error sweep that is at least as accurate on both counts (99th
percentile depth error and hit/miss disagreement).
"""

from __future__ import annotations

from bench import pareto, scenes
from bench.baselines import mesh
from bench.measure import errors, median_time
from bench.report import Column, Table

GRIDS, QUICK_GRIDS = (32, 64, 128, 256), (32, 64)
REPEATS, QUICK_REPEATS = 3, 1


def fastest_as_accurate(points: list[dict], scene: str, err_p99: float, mismatch: float) -> dict | None:
    """The fsurf point of `scene` with the least time whose errors are no larger than these."""
    good = [p for p in points if p["scene"] == scene and p["err_p99"] <= err_p99 and p["mismatch"] <= mismatch]
    return min(good, key=lambda p: p["frame_s"], default=None)


def run(quick: bool = False, previous=None, log=print) -> list[Table]:
    columns = [
        Column("scene", "scene"),
        Column("grid", "grid", "d"),
        Column("triangles", "triangles", ","),
        Column("sample_s", "sample s", ".3f"),
        Column("mesh_s", "mesh s", ".3f"),
        Column("cast_s", "cast s", ".4f"),
        Column("total_s", "total s", ".3f"),
        Column("frame_s", "next frame s", ".4f"),
        Column("err_median", "err median", ".1e"),
        Column("err_p99", "err p99", ".1e"),
        Column("err_max", "err max", ".1e"),
        Column("mismatch", "hit/miss differs", ".2%"),
        Column("fsurf_point", "fsurf as accurate"),
        Column("fsurf_s", "its s/frame", ".4f"),
        Column("mesh_over_fsurf", "total/fsurf", ".1f"),
    ]
    pixels = pareto.QUICK_SIZE if quick else pareto.SIZE
    table = Table(
        f"Marching cubes + {mesh.caster_name() if not mesh.missing() else 'ray casting'} ({pixels}x{pixels})", columns
    )
    table.skipped = scenes.exact_missing() or mesh.missing()
    if table.skipped:
        return [table]
    points = [row for t in (previous or {}).get("pareto", []) for row in t.rows]
    specs, _ = pareto.pareto_scenes()
    grids = QUICK_GRIDS if quick else GRIDS
    repeats = QUICK_REPEATS if quick else REPEATS
    for spec in specs:
        ref = scenes.reference(spec, pixels)
        for grid in grids:

            def once(spec=spec, grid=grid, ref=ref):
                return mesh.render(spec.field, spec.bounds, grid, ref.origins, ref.directions)

            seconds, out = median_time(once, repeats if grid <= 128 else 1, warmup=int(grid == grids[0]))
            err = errors(out["depth"], ref.depth, spec.size)
            row = {
                "scene": spec.name,
                "grid": grid,
                "triangles": out["triangles"],
                **{k: out[k] for k in ("sample_s", "mesh_s", "cast_s")},
                "total_s": seconds,
                "frame_s": out["frame_s"],
                **err,
            }
            best = fastest_as_accurate(points, spec.name, err["err_p99"], err["mismatch"])
            if best is not None:
                row |= {
                    "fsurf_point": f"{best['method']} {best['point']}",
                    "fsurf_s": best["frame_s"],
                    "mesh_over_fsurf": seconds / best["frame_s"],
                }
            table.rows.append(row)
        log(f"  mesh: {spec.name} done")
    table.notes.append(
        "total s: median of whole runs (sample + mesh + first cast, which builds the BVH; one run at 256³); the "
        "stages are from the last run; 'next frame s': casting the same rays again once the mesh exists. "
        "Errors as in the time-against-error table, on the same rays and references. 'fsurf as accurate': the fastest "
        "point of that table with p99 depth error and hit/miss disagreement no larger than the mesh's."
    )
    return [table]
