"""scenes × (fsurf.mesh, scikit-image's marching cubes) → triangles, seconds, peak memory, distance to the surface.

    python -m bench.meshes [--quick] [--scenes cube,shell] [--resolution 128] [--markdown]

Both methods mesh the same box with the same finest cell (the box's longest
side / resolution): marching cubes samples F on that lattice (fsurf.app.sampling,
compiled, all cores) and runs skimage.measure.marching_cubes; fsurf.mesh runs
its interval octree and dual contouring. Each run is one fresh process, so
'peak MB' is that process's peak resident memory (Python, numba and the
kernels included; 'base MB' is the same process before meshing). Distances to
the exact surface: points spread over every triangle (8 a triangle, at most
400,000) are moved onto F = 0 by Newton along ∇F; 'median' and 'max' are how
far they moved, in cells. 'vertex' is the same for the vertices (the largest),
relative to the box's longest side; 'N' the resolution meshed at (with refine, the
finest tried). 'closed' is trimesh's is_watertight, for
surfaces the box does not cut. Timings are one run each, after a warm-up run
that compiles (or loads) everything (F's packet kernel included).
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

GYROID = "max(sqrt(x^2+y^2+z^2)*30 - 25, abs(sin(30x) cos(30y) + sin(30y) cos(30z) + sin(30z) cos(30x)) - 0.2) = 0"
# a plate 0.008 thick between the lattice's planes at 64, beside a ball: a thin part in one place
PLATE = "min(x^2 + y^2 + z^2 - 0.36, max(abs(x - 0.77) - 0.004, max(abs(y) - 0.5, abs(z) - 0.5))) = 0"
# name: (equation, bounds, resolution, closed inside the box)
SCENES = {
    "sphere": ("x^2 + y^2 + z^2 = 1", (-1.2, 1.2), 128, True),
    "torus": ("(x^2 + y^2 + z^2 + 1 - 0.09)^2 = 4(x^2 + y^2)", (-1.5, 1.5), 128, True),
    "cube": ("max(abs(x), max(abs(y), abs(z))) = 1", (-1.3, 1.3), 64, True),
    "eggcrate": ("sin(x) sin(y) sin(z) = -0.1", (-5.0, 5.0), 128, False),
    "gyroid-sphere": (GYROID, (-1.0, 1.0), 256, True),
    "thin-shell": ("abs(x^2 + y^2 + z^2 - 1) = 0.01", (-1.2, 1.2), 128, True),
    "thin-shell-refined": ("abs(x^2 + y^2 + z^2 - 1) = 0.01", (-1.2, 1.2), 128, True),
    "octahedron": ('fourier("{data}", terms=125, select=lowest) = 0', (-1.5, 1.5), 128, True),
    "plate-by-ball": (PLATE, (-1.2, 1.2), 64, True),
    "plate-by-ball-refined": (PLATE, (-1.2, 1.2), 64, True),
}
# fsurf.mesh with refine=True (cells that hide surface cut, again and again); no marching cubes row
REFINED = {"thin-shell-refined", "plate-by-ball-refined"}
QUICK_RESOLUTION = 32
POINTS_PER_TRIANGLE = 8
MAX_POINTS = 400_000
NEWTON_STEPS = 30


def _octahedron_data(folder: Path) -> str:
    """The gallery's octahedron field: a periodic 32³ sample of |x| + |y| + |z| - 1 (the paper's)."""
    from fsurf.app.sampling import sample_to_file

    path = folder / "octahedron32p.npz"
    sample_to_file("abs(x) + abs(y) + abs(z) - 1", 32, path, bounds=(-1.5, 1.5), periodic=True)
    return str(path)


def _evaluator(text: str, bounds):
    """F and ∇F at many points: (N, 3) → (F (N,), ∇F (N, 3)), through the scene's compiled kernel."""
    from numba import njit, prange

    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels.surface import compile_surface
    from fsurf.scene import normalise_bounds, scene_from_text

    scene = scene_from_text(text).set("bounds", normalise_bounds(bounds))
    equation = scene.equation
    k = compile_surface(resolve_boxes(equation.expr, scene.bounds), equation.parameters, equation.text)
    params = k.parameter_array(scene.env.parameters)

    @njit(parallel=True)
    def at(surface, p, points, f, g):
        for i in prange(points.shape[0]):
            f[i], g[i, 0], g[i, 1], g[i, 2] = surface(points[i, 0], points[i, 1], points[i, 2], p)

    def evaluate(points):
        points = np.ascontiguousarray(points, dtype=np.float64)
        f, g = np.empty(len(points)), np.empty((len(points), 3))
        at(k.surface, params, points, f, g)
        return f, g

    return evaluate


def surface_distances(evaluate, points: np.ndarray) -> np.ndarray:
    """How far each point is from F = 0: Newton steps along ∇F (|F|/|∇F| refined), NaN where they fail."""
    p = points.copy()
    for _ in range(NEWTON_STEPS):
        f, g = evaluate(p)
        norm2 = np.einsum("ij,ij->i", g, g)
        step = np.where(norm2 > 0, f / np.where(norm2 > 0, norm2, 1), 0.0)
        p -= step[:, None] * g
        if np.nanmax(np.abs(step) * np.sqrt(norm2)) < 1e-15:
            break
    return np.linalg.norm(p - points, axis=1)


def _measure(method: str, name: str, resolution: int, data: str, queue) -> None:
    """One run in a fresh process: mesh the scene, then measure the mesh; puts a result row on `queue`."""
    import trimesh

    text, bounds, _, closed = SCENES[name]
    text = text.format(data=data)
    base_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    def run(warm_up=False):
        if method == "fsurf":
            from fsurf.app.mesh import mesh

            # the warm-up loads F's packet kernel too, which a small mesh would not (the timed one does)
            packet = True if warm_up else None
            m = mesh(text, bounds=bounds, resolution=resolution, packet=packet, refine=name in REFINED)
            used.append(m.stats.get("resolution", resolution))
            return m.vertices, m.faces, m.stats.get("unprojected", 0)
        from skimage.measure import marching_cubes

        from fsurf.app.sampling import sample

        side = bounds[1] - bounds[0]
        nodes = resolution + 1
        values, _ = sample(text, nodes, bounds=bounds)
        h = side / resolution
        verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(h, h, h))
        return verts + bounds[0], faces.astype(np.int64), 0

    used = []  # the resolution each fsurf mesh ended at (refine: finer)
    import fsurf.app.mesh  # noqa: F401  (imports and compiled parts loaded before the clock starts)

    if method != "fsurf":
        import skimage.measure  # noqa: F401
    run_small = resolution  # a warm-up at a small size compiles or loads every kernel
    resolution = min(16, resolution)
    run(warm_up=True)
    resolution = run_small
    base_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    vertices, faces, unprojected = run()
    seconds = time.perf_counter() - start
    if used:
        resolution = used[-1]
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    evaluate = _evaluator(text, bounds)
    cell = (bounds[1] - bounds[0]) / resolution
    rng = np.random.default_rng(0)
    chosen = rng.choice(len(faces), size=min(len(faces), MAX_POINTS // POINTS_PER_TRIANGLE), replace=False)
    weights = rng.dirichlet((1.0, 1.0, 1.0), size=(len(chosen), POINTS_PER_TRIANGLE))
    points = np.einsum("fsk,fkd->fsd", weights, vertices[faces[chosen]]).reshape(-1, 3)
    distance = surface_distances(evaluate, points) / cell
    vertex = np.nanmax(surface_distances(evaluate, vertices)) / (bounds[1] - bounds[0])
    tm = trimesh.Trimesh(vertices, faces, process=False)
    queue.put(
        {
            "scene": name,
            "method": "fsurf.mesh" if method == "fsurf" else "marching cubes",
            "resolution": resolution,
            "triangles": len(faces),
            "seconds": seconds,
            "peak_mb": peak_mb,
            "base_mb": base_mb,
            "median": float(np.nanmedian(distance)),
            "max": float(np.nanmax(distance)),
            "vertex": float(vertex),
            "closed": ("yes" if tm.is_watertight else "no") if closed else "(cut)",
            "area": float(tm.area),
            "unprojected": int(unprojected),
        }
    )


def run(scenes=None, quick=False, resolution=None, log=print) -> list[dict]:
    """Every scene with both methods, each in its own process; rows as dicts."""
    context = multiprocessing.get_context("spawn")
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        data = _octahedron_data(Path(folder))
        for name in scenes or SCENES:
            size = resolution or (QUICK_RESOLUTION if quick else SCENES[name][2])
            for method in ("fsurf",) if name in REFINED else ("fsurf", "mc"):
                queue = context.Queue()
                process = context.Process(target=_measure, args=(method, name, size, data, queue))
                process.start()
                row = _result(queue, process, name, method)
                process.join()
                rows.append(row)
                log(_line(row))
    return rows


def _result(queue, process, name: str, method: str) -> dict:
    """The child's row; a child that dies first (an import missing, memory) is an error, not a wait forever."""
    from queue import Empty

    while True:
        try:
            return queue.get(timeout=1.0)
        except Empty as empty:
            if not process.is_alive():
                raise RuntimeError(f"{method} on {name} ended without a row (exit {process.exitcode})") from empty


COLUMNS = (
    ("scene", "scene", ""),
    ("method", "method", ""),
    ("resolution", "N", "d"),
    ("triangles", "triangles", ","),
    ("seconds", "seconds", ".2f"),
    ("peak_mb", "peak MB", ".0f"),
    ("base_mb", "base MB", ".0f"),
    ("median", "median (cells)", ".1e"),
    ("max", "max (cells)", ".1e"),
    ("vertex", "vertex / box", ".1e"),
    ("closed", "closed", ""),
    ("area", "area", ".3f"),
)


def _line(row: dict) -> str:
    return "  ".join(format(row[key], fmt) if fmt else str(row[key]) for key, _, fmt in COLUMNS)


def markdown(rows: list[dict]) -> str:
    head = "| " + " | ".join(h for _, h, _ in COLUMNS) + " |"
    rule = "|" + "|".join("---" for _ in COLUMNS) + "|"
    body = ["| " + " | ".join(format(r[k], f) if f else str(r[k]) for k, _, f in COLUMNS) + " |" for r in rows]
    return "\n".join([head, rule, *body])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.meshes", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help=f"resolution {QUICK_RESOLUTION} for every scene")
    parser.add_argument("--scenes", help="comma-separated names: " + ", ".join(SCENES))
    parser.add_argument("--resolution", type=int, help="one resolution for every scene")
    parser.add_argument("--markdown", action="store_true", help="print the table as Markdown at the end")
    args = parser.parse_args(argv)
    scenes = args.scenes.split(",") if args.scenes else None
    unknown = [s for s in scenes or [] if s not in SCENES]
    if unknown:
        parser.error(f"unknown scene {unknown[0]!r}")
    rows = run(scenes, quick=args.quick, resolution=args.resolution)
    if args.markdown:
        print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
