"""a NumPy field → samples on a grid → marching-cubes mesh → depth of the rays cast at it.

The route a user would otherwise reach for: evaluate the field at every
node of an n³ grid over the box (NumPy, a slab of nodes at a time),
scikit-image's `marching_cubes` at level 0, and a trimesh mesh hit by the
same rays fsurf casts — with Embree (embreex) where it is installed, else
trimesh's own ray/triangle caster. Nothing here imports fsurf.
"""

from __future__ import annotations

import time

import numpy as np

SLAB_NODES = 1 << 22  # grid nodes evaluated per NumPy call while sampling


def missing() -> str | None:
    """None when scikit-image and trimesh import, else the line a skipped table prints."""
    try:
        import skimage.measure  # noqa: F401
        import trimesh  # noqa: F401
    except ImportError:
        return "skipped: install fsurf[bench] (scikit-image, trimesh, embreex)"
    return None


def caster_name() -> str:
    import trimesh.ray

    return "embree" if trimesh.ray.has_embree else "trimesh"


def sample(field, bounds: tuple[float, float], grid: int) -> np.ndarray:
    """The field at every node of grid³ points over the cube, both ends included."""
    x = np.linspace(bounds[0], bounds[1], grid)
    out = np.empty((grid, grid, grid))
    per_slab = max(1, SLAB_NODES // (grid * grid))
    y, z = np.meshgrid(x, x, indexing="ij")
    for i in range(0, grid, per_slab):
        xs = x[i : i + per_slab, None, None]
        out[i : i + per_slab] = field(np.broadcast_to(xs, (xs.shape[0], grid, grid)), y[None], z[None])
    return out


def render(field, bounds: tuple[float, float], grid: int, origins: np.ndarray, directions: np.ndarray) -> dict:
    """Sample, mesh and cast: depth (inf for no hit), triangles, and the seconds of each stage.

    cast_s is the first cast, which builds the ray caster's BVH; frame_s is a
    second cast of the same rays, what each later frame costs.
    """
    import trimesh
    from skimage.measure import marching_cubes

    shape = origins.shape[:-1]
    o = np.ascontiguousarray(origins.reshape(-1, 3), dtype=np.float64)
    d = np.ascontiguousarray(directions.reshape(-1, 3), dtype=np.float64)
    start = time.perf_counter()
    values = sample(field, bounds, grid)
    sampled = time.perf_counter()
    depth = np.full(o.shape[0], np.inf)
    triangles = 0
    if values.min() < 0.0 < values.max():
        h = (bounds[1] - bounds[0]) / (grid - 1)
        verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(h, h, h))
        mesh = trimesh.Trimesh(verts + bounds[0], faces, process=False)
        triangles = len(faces)
        meshed = time.perf_counter()
        if trimesh.ray.has_embree:
            caster = trimesh.ray.ray_pyembree.RayMeshIntersector(mesh)
        else:
            caster = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
        where, ray, _ = caster.intersects_location(o, d, multiple_hits=False)  # builds the BVH first
        depth[ray] = np.einsum("ij,ij->i", where - o[ray], d[ray])
        cast = time.perf_counter()
        caster.intersects_location(o, d, multiple_hits=False)  # a second frame: the mesh and BVH exist
        recast_s = time.perf_counter() - cast
    else:
        meshed = cast = time.perf_counter()
        recast_s = 0.0
    return {
        "depth": depth.reshape(shape),
        "triangles": triangles,
        "sample_s": sampled - start,
        "mesh_s": meshed - sampled,
        "cast_s": cast - meshed,
        "total_s": cast - start,
        "frame_s": recast_s,
    }
