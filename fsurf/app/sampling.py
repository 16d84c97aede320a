"""An equation (or a closed mesh file) → its values on a grid over the bounds: the data files `fourier(...)` reads.

`fsurf sample` in both directions: F of an equation at the nodes, or the
signed distance of a closed mesh (the paper's §4 the other way round: any
closed mesh becomes a field fsurf renders as a Fourier series; the compiled
distance is fsurf.mesh.distance, the file is read through trimesh).

The nodes follow the sampling convention of fsurf.fourier.files: array index
(i, j, k) is (x, y, z); periodic data has N samples per period, other data
includes both ends. The compiled loop takes the point kernel as a
first-class function, so it is compiled once per machine.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange, types

from fsurf.errors import FsurfError
from fsurf.fourier.files import grid_axes
from fsurf.fourier.files import save as save_samples
from fsurf.fourier.spec import resolve_boxes
from fsurf.jitcache import Entry
from fsurf.kernels.signatures import surface_type
from fsurf.kernels.surface import compile_surface
from fsurf.lang.statements import Env
from fsurf.memory import free_memory, gib
from fsurf.scene import UNSET, Scene, normalise_bounds, scene_from_text

MAX_SAMPLES_PER_AXIS = 4096
MESH_FILES = (".stl", ".ply", ".obj", ".glb", ".off")  # what `fsurf sample` reads as a mesh, not an equation


def sample(source: str | Scene, grid, *, bounds=UNSET, periodic: bool = False, env: Env | None = None):
    """F of an equation at every node of a grid over the bounds: (data, box), for `fourier(...)` files.

    `grid` is N or (nx, ny, nz); the nodes follow fsurf.fourier.files's
    convention (periodic: N per period, else both ends included). `bounds` as
    for `render`, else the text's own `bounds` statement, else -5:5.
    """
    scene = source if isinstance(source, Scene) else scene_from_text(source, env)
    if bounds is not UNSET:
        scene = scene.set("bounds", normalise_bounds(bounds))
    if scene.equation is None:
        raise FsurfError("there is no expression to sample")
    if scene.bounds is None:
        raise FsurfError("sampling needs bounds (the box the samples span), e.g. bounds -1:1")
    shape = grid_shape(grid)
    equation = scene.equation
    kernel = compile_surface(resolve_boxes(equation.expr, scene.bounds), equation.parameters, equation.text)
    data = sample_kernel(kernel.surface, kernel.parameter_array(scene.env.parameters), scene.bounds, shape, periodic)
    bad = ~np.isfinite(data)
    if bad.any():
        first = np.argwhere(bad)[0]
        axes = grid_axes(scene.bounds, shape, periodic)
        where = ", ".join(f"{axis[i]:g}" for axis, i in zip(axes, first, strict=True))
        raise FsurfError(
            f"'{equation.text}' is undefined or infinite at {int(bad.sum())} of {data.size} samples "
            f"(the first at {where}); fourier() needs finite numbers"
        )
    return data, scene.bounds


def sample_to_file(source: str | Scene, grid, output, *, bounds=UNSET, periodic: bool = False):
    """`fsurf sample`: sample an equation and write the data file (.npz or .npy) whole; returns the data."""
    data, box = sample(source, grid, bounds=bounds, periodic=periodic)
    save_samples(output, data, box, periodic)
    return data


def _sample_loop(surface, p, xs, ys, zs, out):
    for i in prange(xs.shape[0]):
        for j in range(ys.shape[0]):
            for k in range(zs.shape[0]):
                out[i, j, k] = surface(xs[i], ys[j], zs[k], p)[0]


def _signature():
    f8 = types.float64[::1]
    return types.void(surface_type, f8, f8, f8, f8, types.float64[:, :, ::1])


ENTRY = Entry("sampler", _sample_loop, _signature, estimate_s=2.0)


def _sampler():
    """The compiled entry point."""
    return ENTRY.load()


def sample_kernel(surface, p: np.ndarray, box, shape, periodic: bool) -> np.ndarray:
    """F of a compiled kernel at every grid node."""
    xs, ys, zs = grid_axes(box, shape, periodic)
    free = free_memory()
    if free is not None and 8 * math.prod(shape) > free:
        raise FsurfError(f"a {' × '.join(map(str, shape))} grid needs {gib(8 * math.prod(shape))}; that is not free")
    out = np.empty(tuple(shape))
    _sampler()(surface, np.ascontiguousarray(p, dtype=np.float64), xs, ys, zs, out)
    return out


def grid_shape(grid) -> tuple[int, int, int]:
    """N or (nx, ny, nz) as three node counts; a clear error unless each is a whole number from 2 to the limit."""
    shape = tuple(int(n) for n in np.broadcast_to(np.asarray(grid), (3,)))
    if not all(2 <= n <= MAX_SAMPLES_PER_AXIS for n in shape) or not np.all(np.asarray(grid) == np.round(grid)):
        raise FsurfError(f"the grid needs whole numbers from 2 to {MAX_SAMPLES_PER_AXIS} per axis, got {grid}")
    return shape


def is_mesh_file(name) -> bool:
    """Whether `fsurf sample` reads `name` as a mesh file (by its extension) rather than as an expression."""
    return str(name).lower().endswith(MESH_FILES)


def load_mesh(path):
    """A mesh file (any format trimesh reads) as one trimesh.Trimesh; clear errors for missing or bad files."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="mesh", process=True)
    except FileNotFoundError:
        raise FsurfError(f"cannot read '{path}': no such file") from None
    except Exception as err:  # trimesh raises many kinds for bad files
        raise FsurfError(f"cannot read '{path}' as a mesh: {err}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise FsurfError(f"'{path}' holds no triangles")
    return loaded


def mesh_distance(path, grid, bounds=None, unsigned: bool = False):
    """The signed distance (negative inside) of the closed mesh in `path` at the nodes of a grid: (data, box).

    `grid` is N or (nx, ny, nz) nodes, both ends included, over `bounds`
    (three (lo, hi) pairs; None: the mesh's bounding box grown by a tenth
    each way). Exact within fsurf.mesh.distance.BAND cells of every triangle,
    carried outwards by closest-triangle sweeps, the sign from angle-weighted
    pseudo-normals, which needs a closed, consistently turned mesh: any other
    is refused, unless `unsigned` (then every value is ≥ 0).
    """
    from fsurf.mesh.distance import distances

    shape = grid_shape(grid)
    free = free_memory()
    if free is not None and 16 * math.prod(shape) > free:  # distances and nearest triangles
        raise FsurfError(f"a {' × '.join(map(str, shape))} grid needs {gib(16 * math.prod(shape))}; that is not free")
    mesh = load_mesh(path)
    if not unsigned and not mesh.is_watertight:
        raise FsurfError(
            f"'{path}' is not a closed mesh (some edges have one face, or more than two), so it has no inside: "
            "close it, or sample its unsigned distance with --unsigned"
        )
    if not unsigned and not mesh.is_winding_consistent:
        raise FsurfError(f"'{path}' has faces turned inconsistently, so its inside is not defined")
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if not unsigned and mesh.volume < 0:  # turned inside out: the faces point inwards
        faces = np.ascontiguousarray(faces[:, ::-1])
    if bounds is None:
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        pad = 0.1 * (hi - lo).max()
        bounds = tuple((float(a - pad), float(b + pad)) for a, b in zip(lo, hi, strict=True))
    return distances(vertices, faces, bounds, shape, signed=not unsigned), bounds


def mesh_distance_to_file(path, grid, output, *, bounds=None, unsigned: bool = False):
    """`fsurf sample model.stl`: the mesh's distance written as a data file (.npz or .npy) whole; returns the data."""
    data, box = mesh_distance(path, grid, bounds, unsigned)
    save_samples(output, data, box, False)
    return data
