"""equation text or Scene → Mesh: triangles on F = 0, for 3D printing, CAD and other renderers.

The box is cut into a lattice of cells, the finest cell being the box's
longest side / resolution. An octree of interval bounds finds the cells that
may hold the surface (fsurf.mesh.cells): no cell the surface passes through is
skipped, and space proven empty is never sampled. Those cells are contoured
at the finest level (adaptive in cost, one lattice in output: no cracks between
cells of different sizes to patch) by Manifold Dual Contouring: one vertex per
piece of each cell's patch (fsurf.mesh.table), placed by a QEF of the exact
crossings and normals, so the edges and corners of max/min/abs stay sharp,
then moved onto F = 0 by Newton along ∇F to `tol`. Quads are split along
their shorter diagonal and face F > 0.

With `refine`, cells whose corners miss surface inside them (a wall or tube
thinner than a cell: fsurf.mesh.unseen) are cut in half by planes through
their middles, on each axis, and the lattice meshed again, until none is left
or cells are REFINE_FACTOR times smaller. A plane crosses the whole box, so the
lattice stays one lattice (its cells boxes of several sizes) and the mesh has
no seams; it costs only the cells of the surface that it crosses.

The lattice is processed in blocks of BLOCK³ cells. A block's vertices are
named by global keys (cell and piece), so blocks computed apart (in this
process, in worker processes, or on a Dask cluster) stitch together
exactly; the whole mesh is held only once, at the end, because the mesh
library writes whole meshes. Files are written through trimesh (stl, ply,
obj, glb, off): a well-kept, pure-Python library that reads back what it
writes and checks watertightness.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from fsurf.atomic import atomic_write
from fsurf.errors import FsurfError

if TYPE_CHECKING:
    from fsurf.lang.statements import Env

FORMATS = (".stl", ".ply", ".obj", ".glb", ".off")
DEFAULT_RESOLUTION = 128
MAX_RESOLUTION = 4096  # cells an axis: beyond it the lattice's keys and the mesh outgrow memory
BLOCK = 64  # cells a side of one block (a power of two): each costs ~10 ms of calls and numpy besides its work
BLOCKS_PER_TASK = 2  # blocks a worker process takes at once
IN_FLIGHT_PER_THREAD = 2  # blocks queued per thread: memory holds only these besides the results
REFINE_FACTOR = 8  # `refine` meshes at most at 8 times the resolution asked for
PACKET_CELLS = 4_000_000  # a mesh whose candidate blocks hold this many cells compiles F's packet kernel
# (fsurf.kernels.packet: seconds, once per equation and machine); smaller ones use it only once it is compiled
LEAF = 4  # the octree's smallest node, in cells: its cells are sampled at their corners (an interval
# evaluation costs 20-30 point evaluations, more than sampling the corners of the cells it would rule out)

_UNSET = object()  # bounds not given: the scene's own


@dataclass
class Mesh:
    """A triangle mesh: vertices (V, 3) float64, faces (F, 3) int64 (counter-clockwise seen from F > 0),
    normals (V, 3) float64 unit ∇F/|∇F| at each vertex, and stats (counts and seconds)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    stats: dict = field(default_factory=dict)

    def trimesh(self):
        """The mesh as a trimesh.Trimesh (vertices and faces as they are, normals attached)."""
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, vertex_normals=self.normals, process=False)

    def save(self, path) -> None:
        """Write the mesh; the format follows the extension (.stl .ply .obj .glb .off), written whole or not at all."""
        path = Path(path)
        ext = check_format(path)
        if len(self.faces) == 0:
            at = self.stats.get("resolution")
            raise FsurfError(
                f"nothing to write to {path.name}: no surface was found inside the bounds"
                + (f" at resolution {at}" if at else "")
                + " (a wall thinner than a cell hides between its corners: try --refine or a higher --resolution)"
            )
        data = self.trimesh().export(file_type=ext[1:])
        atomic_write(path, data.encode() if isinstance(data, str) else data)


def check_format(path) -> str:
    """The mesh format of a file name's extension; a clear error for any other."""
    ext = Path(path).suffix.lower()
    if ext not in FORMATS:
        shown = ext or "no extension"
        raise FsurfError(f"cannot write a mesh as '{shown}' ({Path(path).name}): use one of {', '.join(FORMATS)}")
    return ext


@dataclass(frozen=True)
class Grid:
    """The lattice: its box, cells per axis, and whether the box faces close the surface; uniform (cells
    of one size), or with each axis's planes listed (`planes`, lo to hi) where `split` refined it."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    cells: tuple[int, int, int]
    cap: bool
    planes: tuple | None = None  # three tuples of floats, cells + 1 each; None: uniform

    @property
    def size(self) -> np.ndarray:
        """Each axis's cell size (refined: its largest cell's)."""
        if self.planes is None:
            return (np.array(self.hi) - np.array(self.lo)) / np.array(self.cells)
        return np.array([np.diff(axis).max() for axis in self.planes])

    def smallest(self) -> float:
        """The side of the lattice's smallest cell."""
        if self.planes is None:
            return float(self.size.min())
        return float(min(np.diff(axis).min() for axis in self.planes))

    def axis(self, a: int) -> np.ndarray:
        """The planes of axis `a`, lo to hi, as fsurf.mesh.cells._coord places them."""
        if self.planes is not None:
            return np.array(self.planes[a])
        lo, step = self.lo[a], self.size[a]
        out = lo + np.arange(self.cells[a] + 1) * step
        out[-1] = self.hi[a]
        return out

    def array(self) -> np.ndarray:
        """The lattice as the compiled stages read it (fsurf.mesh.cells: `grid`)."""
        if self.planes is None:
            return np.array([*self.lo, *self.hi, *self.size, float(self.cap), 0.0], dtype=np.float64)
        first = [axis[1] - axis[0] for axis in self.planes]  # below plane 0 (the layer under the box), as uniform
        starts = np.cumsum([14, *(len(axis) for axis in self.planes[:2])])
        head = [*self.lo, *self.hi, *first, float(self.cap), 1.0, *map(float, starts)]
        return np.array(head + [c for axis in self.planes for c in axis], dtype=np.float64)

    def n(self) -> np.ndarray:
        return np.array(self.cells, dtype=np.int64)

    def split(self, cells: np.ndarray, smallest: float) -> Grid | None:
        """The lattice with a plane through the middle of each listed cell, on each axis, where its cell is
        larger than `smallest` (cells of that size or less are not cut again); None when none is cut.

        A plane crosses the whole box: the lattice stays one lattice, so it has no cracks to stitch
        between fine and coarse cells. Only cells the octree keeps (those that may hold the surface) cost
        anything, so a plane costs the cells of the surface it crosses."""
        planes, cut = [], False
        for a in range(3):
            axis = self.axis(a)
            chosen = np.unique(np.asarray(cells, dtype=np.int64).reshape(-1, 3)[:, a])
            chosen = chosen[(chosen >= 0) & (chosen < len(axis) - 1)]
            wide = chosen[(axis[chosen + 1] - axis[chosen]) > 1.5 * smallest]
            cut |= wide.size > 0
            middles = 0.5 * (axis[wide] + axis[wide + 1])
            planes.append(tuple(float(c) for c in np.sort(np.concatenate([axis, middles]))))
        if not cut:
            return None
        return Grid(self.lo, self.hi, tuple(len(axis) - 1 for axis in planes), self.cap, tuple(planes))

    def resolution(self) -> int:
        """Cells on the box's longest side at the lattice's smallest cell size (the finest cell, as asked)."""
        return int(round(max(b - a for a, b in zip(self.lo, self.hi, strict=True)) / self.smallest()))


def make_grid(bounds, resolution, cap: bool) -> Grid:
    """Cells of side longest / resolution (each axis rounded up to whole cells that fill the box exactly)."""
    if bounds is None:
        raise FsurfError("a mesh needs bounds (the box to mesh in), e.g. --bounds -1:1")
    if isinstance(resolution, bool) or not float(resolution).is_integer():
        raise FsurfError(f"the resolution is a whole number of cells, got {resolution}")
    resolution = int(resolution)
    if not 1 <= resolution <= MAX_RESOLUTION:
        raise FsurfError(
            f"the resolution must be from 1 to {MAX_RESOLUTION} cells a side, got {resolution}"
            + (" (too large to hold in memory)" if resolution > MAX_RESOLUTION else "")
        )
    lo = tuple(float(a) for a, _ in bounds)
    hi = tuple(float(b) for _, b in bounds)
    sides = [b - a for a, b in zip(lo, hi, strict=True)]
    cell = max(sides) / resolution
    cells = tuple(max(1, math.ceil(s / cell - 1e-9)) for s in sides)
    return Grid(lo, hi, cells, bool(cap))


@dataclass
class Prepared:
    """What a block needs: the kernels, their parameters, the grid and the tolerance."""

    surface: object
    interval: object
    params: np.ndarray
    grid: Grid
    tol: float
    expr: object = None  # F as the kernels were made from it, and its parameters and text: for the packet kernel
    names: tuple = ()
    text: str = ""
    packet: object = None  # F's packet kernel (fsurf.kernels.packet), None: the point kernel alone
    check_unseen: bool = False  # count the cells that hold surface their corners do not show (fsurf.mesh.unseen)
    slope: object = None  # F's interval kernel with ∇F's bounds (with_slope), None: not loaded

    def with_slope(self) -> None:
        """Load (or compile) F's interval kernel with ∇F's bounds: the unseen search's monotone axes, and
        the octree's bounds narrowed by the mean-value form (fsurf.mesh.cells.narrowed). A kernel more than
        a mesh alone compiles, so only `refine` loads it."""
        if self.slope is None:
            from fsurf.kernels.interval import compile_interval

            try:
                self.slope = compile_interval(self.expr, self.names, self.text)
            except FsurfError as err:
                raise FsurfError(f"refining a mesh needs interval bounds of F's gradient, and {err}") from None

    def with_packet(self, compile: bool) -> bool:
        """Load F's packet kernel (compiling it when `compile`); whether the blocks will use it."""
        from fsurf.kernels import packet as packet_kernels

        if self.packet is None:
            try:
                made = packet_kernels.load_packet(self.expr, self.names, self.text, compile=compile)
            except FsurfError:
                made = None
            self.packet = None if made is None else made.kernel
        return self.packet is not None


def prepare(scene, resolution, cap: bool, planes=None) -> Prepared:
    """Compile (or load) the scene's point and interval kernels for meshing; `planes`: a refined lattice's
    (Grid.planes), else the uniform lattice of `resolution`."""
    import sympy

    from fsurf.fourier.spec import resolve_boxes
    from fsurf.kernels.cache import load_generated
    from fsurf.kernels.interval import generate_source
    from fsurf.kernels.surface import compile_surface

    if scene.equation is None:
        raise FsurfError("there is no equation to mesh")
    scene.check()
    grid = make_grid(scene.bounds, resolution, cap)
    if planes is not None:
        grid = Grid(grid.lo, grid.hi, tuple(len(axis) - 1 for axis in planes), grid.cap, tuple(map(tuple, planes)))
    equation = scene.equation
    names = equation.parameters
    expr = resolve_boxes(equation.expr, scene.bounds)
    surface = compile_surface(expr, names, equation.text)
    try:
        source = generate_source(expr, (sympy.S.Zero,) * 3, names, equation.text)  # F's bounds alone
        interval = load_generated(source, "interval").interval
    except FsurfError as err:
        raise FsurfError(f"meshing needs interval bounds of F, and {err}") from None
    params = surface.parameter_array(scene.env.parameters)
    return Prepared(surface.surface, interval, params, grid, scene.march_settings().tol, expr, names, equation.text)


@dataclass
class BlockResult:
    """One block's share: its cells' vertices, its edges' quads and its fans (vertex numbers in the block, or
    -(key + 1) for vertices made elsewhere), the keys and numbers of its vertices that other blocks' faces
    use (those of its cells on its upper faces), and counts."""

    export_keys: np.ndarray
    export_rows: np.ndarray
    positions: np.ndarray
    normals: np.ndarray
    quads: np.ndarray
    triangles: np.ndarray
    extra_keys: np.ndarray
    extra_positions: np.ndarray
    extra_normals: np.ndarray
    counts: dict
    unseen_cells: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.int64))  # (U, 3): see unseen


def candidate_blocks(prep: Prepared, block: int) -> np.ndarray:
    """The lowest cells (B, 3) of the blocks whose interval bounds allow the surface."""
    from fsurf.mesh import cells as meshcells

    n = prep.grid.n()
    top = block
    while top < n.max():
        top *= 2
    zero = np.zeros(3, np.int64)
    return meshcells.candidates(prep.interval, prep.params, prep.grid.array(), n, zero, n, top, block, prep.slope)


def mesh_block(prep: Prepared, origin, block: int) -> BlockResult:
    """The vertices and faces a block of cells owns (see fsurf.mesh.cells)."""
    from fsurf.kernels.signatures import interval_type, packet_type, pointer, surface_type
    from fsurf.mesh import cells as meshcells
    from fsurf.mesh import table as meshtable

    _, sample, vertices, faces, fans = meshcells.load()
    use_packet = prep.packet is not None
    # the kernels typed and addressed once for the block's calls, not converted by numba at each
    packet = pointer(prep.packet if use_packet else meshcells.no_packet(), packet_type)
    surface, interval, slope = (
        pointer(prep.surface, surface_type),
        pointer(prep.interval, interval_type),
        pointer(prep.slope, interval_type),
    )
    components, component_of, arcs = meshtable.cell_tables()
    partner, arc = meshtable.face_tables()
    grid, n = prep.grid.array(), np.append(prep.grid.n(), block)
    b0 = np.asarray(origin, dtype=np.int64)
    base = b0 - 1
    r0, r1 = np.maximum(base, 0), np.minimum(b0 + block, n[:3])
    leaves = meshcells.candidates(interval, prep.params, grid, n, r0, r1, block, LEAF, slope)
    cells = (leaves[:, None, :] + meshcells.offsets(LEAF)[None]).reshape(-1, 3)
    cells = np.ascontiguousarray(cells[np.all((cells >= r0) & (cells < r1), axis=1)])
    size = block + 2
    values, gradients, _ = sample(surface, packet, use_packet, prep.params, grid, n, base, cells, size)
    mask = np.zeros((size, size, size), dtype=np.uint8)
    local = cells - base
    mask[local[:, 0], local[:, 1], local[:, 2]] = 1
    owned = np.all(cells >= b0, axis=1).astype(np.uint8)
    unseen, unseen_cells = 0, np.zeros((0, 3), np.int64)
    if prep.check_unseen:
        from fsurf.mesh import unseen as meshunseen

        flags = meshunseen.load()(
            surface, interval, slope, prep.params, grid, n, base, values, cells, owned, meshunseen.DEPTH
        )
        unseen_cells = np.ascontiguousarray(cells[flags != 0])
        unseen = int(unseen_cells.shape[0])
    keys, positions, normals, projected = vertices(
        surface, packet, use_packet, prep.params, grid, n, base, values, gradients, cells, owned, components,
        component_of, prep.tol,
    )  # fmt: skip
    quads, tube, edges, dropped = faces(values, base, n, cells, owned, mask, component_of, arcs)
    keep = dropped == 0
    triangles, extra_keys, extra_positions, extra_normals = fans(
        surface, prep.params, grid, n, base, values, quads, (tube & keep).astype(np.uint8), edges, arcs,
        partner, arc, prep.tol,
    )  # fmt: skip
    plain = keep & (tube == 0)
    counts = {
        "cells_tested": int(cells.shape[0]),
        "cells_owned": int(owned.sum()),
        "vertices": int(keys.size),
        "unprojected": int(keys.size - projected.sum()),
        "quads": int(plain.sum()),
        "tube_fans": int((tube & keep).sum()),
        "quads_dropped": int(dropped.sum()),
    }
    if prep.check_unseen:
        counts["unseen"] = unseen
    # the block's own vertices by number; a cell's key is its number block by block (fsurf.mesh.cells._lin),
    # whose remainder by block³ places it in its block
    order = np.argsort(keys, kind="stable")
    in_block = (keys // 4) % block**3
    on_top = ((in_block // block**2 == block - 1) | ((in_block // block) % block == block - 1)) | (
        in_block % block == block - 1
    )
    export_rows = np.flatnonzero(on_top)
    return BlockResult(
        keys[export_rows], export_rows, positions, normals, _local(keys, order, quads[plain]),
        _local(keys, order, triangles), extra_keys, extra_positions, extra_normals, counts, unseen_cells,
    )  # fmt: skip


def _local(keys: np.ndarray, order: np.ndarray, refs: np.ndarray) -> np.ndarray:
    """Vertex keys → the block's vertex numbers where the block made them, else -(key + 1) (fsurf.mesh.join)."""
    if not keys.size:
        return np.ascontiguousarray(-refs - 1)
    sorted_keys = keys[order]
    at = np.minimum(np.searchsorted(sorted_keys, refs), keys.size - 1)
    return np.ascontiguousarray(np.where(sorted_keys[at] == refs, order[at], -refs - 1))


def mesh(
    source,
    *,
    bounds=_UNSET,
    resolution: int = DEFAULT_RESOLUTION,
    cap: bool = False,
    env: Env | None = None,
    workers: int | None = 1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    block: int = BLOCK,
    packet: bool | None = None,
    refine: bool = False,
) -> Mesh:
    """Mesh an equation's surface inside its bounds: a Mesh (vertices, faces, normals).

    `source` is equation text (definitions, parameters and scene statements
    may precede it) or a Scene; `bounds` as for `render` (a pair, three
    pairs; the text's own bounds statement otherwise, else -5:5). The finest
    cell is the box's longest side / `resolution`. `cap` closes the surface
    on the box's faces, so a surface the box cuts becomes a solid. `workers`
    (1: this process, with numba's threads; N: N local processes) and
    `scheduler` (a Dask address) spread the blocks; `progress(done, total)`
    hears of each block. `packet`: evaluate F with its vectorised packet kernel (True), with the
    point kernel alone (False), or (None) with the packet kernel where it is compiled already or the
    mesh is large (PACKET_CELLS). `refine`: find the cells that hold surface their corners do not
    show (fsurf.mesh.unseen: a shell or tube thinner than a cell), cut them in half by planes across
    the lattice (Grid.split) and mesh again while there are any, down to cells REFINE_FACTOR times
    smaller than asked; the stats say each try (`tried`: the finest cell as a resolution, the unseen
    cells left) and the lattice's cells per axis.
    """
    from fsurf.memory import keep_freed_pages

    keep_freed_pages()  # a block's arrays reuse the last one's pages (once a process)
    out, hidden, grid = _mesh_once(
        source, bounds, resolution, cap, env, workers, scheduler, progress, block, packet, refine
    )
    out.stats.setdefault("resolution", int(resolution))
    if not refine:
        return out
    # while cells hold surface their corners do not show, cut those cells' slabs in half (planes across the
    # lattice: fine where they cross the surface, no seams) and mesh again; the stats list each try
    smallest = grid.smallest() / REFINE_FACTOR
    tried, spent = [[int(resolution), out.stats["unseen"]]], out.stats["total_s"]
    while hidden.size and (finer := grid.split(hidden, smallest)) is not None:
        if finer.resolution() > MAX_RESOLUTION:
            break
        out, hidden, grid = _mesh_once(
            source, bounds, resolution, cap, env, workers, scheduler, progress, block, packet, True, finer.planes
        )
        tried.append([finer.resolution(), out.stats["unseen"]])
        spent += out.stats["total_s"]
    out.stats.update(tried=tried, resolution=tried[-1][0], total_s=spent)
    return out


def _mesh_once(
    source, bounds, resolution, cap, env, workers, scheduler, progress, block, packet, check_unseen, planes=None
):
    """One mesh on one lattice (see mesh): (the Mesh, the cells (U, 3) that hide surface their corners do not
    show, found where `check_unseen` (fsurf.mesh.unseen), the Grid); `planes`: a refined lattice's."""
    from fsurf.scene import Scene, normalise_bounds, scene_from_text

    start = time.perf_counter()
    text = None if isinstance(source, Scene) else str(source)
    scene = source if isinstance(source, Scene) else scene_from_text(text, env)
    if bounds is not _UNSET:
        scene = scene.set("bounds", normalise_bounds(bounds))
    if scene.equation is None:
        raise FsurfError("there is no equation to mesh")
    if scene.bounds is None:
        raise FsurfError("a mesh needs bounds (the box to mesh in), e.g. --bounds -1:1; 'bounds none' cannot be meshed")
    if block < 2 or block & (block - 1):
        raise FsurfError(f"the block size must be a power of two, got {block}")
    prep = prepare(scene, resolution, cap, planes)
    prep.check_unseen = bool(check_unseen)
    if check_unseen:
        prep.with_slope()
    from fsurf.mesh import cells as meshcells
    from fsurf.mesh import join as meshjoin

    meshcells.load()
    meshjoin.load()
    origins = candidate_blocks(prep, block)
    large = len(origins) * block**3 >= PACKET_CELLS
    use_packet = packet is not False and prep.with_packet(compile=bool(packet) or large)
    compile_s = time.perf_counter() - start  # with the blocks' interval test, which is short
    t0 = time.perf_counter()
    if scheduler or (workers is not None and workers != 1):
        if text is None:
            raise FsurfError("meshing in worker processes needs the scene as text")
        results = _dispatched(text, scene, resolution, cap, origins, block, workers, scheduler, progress, prep)
    else:
        results = _threaded(prep, origins, block, progress)
    t1 = time.perf_counter()
    hidden = np.concatenate([np.zeros((0, 3), np.int64), *(r.unseen_cells for r in results)])
    out = assemble(results)
    out.stats.update(
        blocks=int(len(origins)),
        packet=use_packet,
        cells=list(prep.grid.cells),
        cell_size=float(prep.grid.size.max()),
        smallest_cell=prep.grid.smallest(),
        compile_s=compile_s,
        blocks_s=t1 - t0,
        assemble_s=time.perf_counter() - t1,
        total_s=time.perf_counter() - start,
    )
    return out, hidden, prep.grid


def assemble(results: list[BlockResult]) -> Mesh:
    """The blocks' pieces as one mesh: shared keys → indices, quads split along their shorter diagonal
    (fsurf.mesh.join).

    The blocks' arrays are let go of as they are gathered (the list is emptied),
    so memory holds the mesh about twice at most, not three times.
    """
    from fsurf.mesh import join as meshjoin

    counts: dict[str, int] = {}
    for r in results:
        for name, value in r.counts.items():
            counts[name] = counts.get(name, 0) + value
    offset = 0
    for r in results:  # block numbers → mesh numbers
        for refs in (r.quads, r.triangles):
            np.add(refs, offset, out=refs, where=refs >= 0)
        r.export_rows = r.export_rows + offset
        offset += len(r.positions)
    shared_keys = _gather(results, "export_keys", (0,), np.int64)
    shared_rows = _gather(results, "export_rows", (0,), np.int64)
    positions = _gather(results, "positions", (0, 3), np.float64)
    normals = _gather(results, "normals", (0, 3), np.float64)
    extra_keys = _gather(results, "extra_keys", (0,), np.int64)
    if extra_keys.size:  # fan vertices are made by each block that needs them: keep one of each
        extra_keys, first = np.unique(extra_keys, return_index=True)
        shared_keys = np.concatenate([shared_keys, extra_keys])
        shared_rows = np.concatenate([shared_rows, len(positions) + np.arange(len(extra_keys))])
        positions = np.concatenate([positions, _gather(results, "extra_positions", (0, 3), np.float64)[first]])
        normals = np.concatenate([normals, _gather(results, "extra_normals", (0, 3), np.float64)[first]])
    quads = _gather(results, "quads", (0, 4), np.int64)
    fans = _gather(results, "triangles", (0, 3), np.int64)
    results.clear()
    order = np.argsort(shared_keys, kind="stable")
    vertex_count = len(positions)
    faces, lost = meshjoin.join(np.ascontiguousarray(shared_keys[order]), shared_rows[order], quads, fans, positions)
    del quads, fans
    # drop vertices no face uses (a piece whose quads all lie on the box's faces) and renumber
    used = np.zeros(vertex_count, dtype=bool)
    used[faces.ravel()] = True
    if not used.all():
        renumber = np.cumsum(used) - 1
        faces = renumber[faces]
        positions, normals = positions[used], normals[used]
    vertices = positions
    bad = ~np.all(np.isfinite(normals), axis=1)
    if bad.any():  # no gradient there (a singular point): the mean of its faces' normals
        tri = vertices[faces]
        face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        summed = np.zeros_like(vertices)
        for c in range(3):
            np.add.at(summed, faces[:, c], face_normals)
        length = np.linalg.norm(summed[bad], axis=1, keepdims=True)
        normals[bad] = np.where(length > 0, summed[bad] / np.where(length > 0, length, 1), 0.0)
    stats = dict(counts, faces_lost=lost, triangles=int(faces.shape[0]), vertices_used=int(vertices.shape[0]))
    return Mesh(np.ascontiguousarray(vertices), np.ascontiguousarray(faces), np.ascontiguousarray(normals), stats)


def _gather(results: list[BlockResult], name: str, empty: tuple, dtype) -> np.ndarray:
    """One field of every block, concatenated; the blocks' own arrays are dropped."""
    parts = [getattr(r, name) for r in results]
    for r in results:
        setattr(r, name, None)
    return np.concatenate(parts + [np.empty(empty, dtype)])


def _threaded(prep: Prepared, origins, block: int, progress) -> list[BlockResult]:
    """The blocks on one thread per core (numba's count), at most IN_FLIGHT_PER_THREAD each in flight."""
    import concurrent.futures

    import numba

    threads = max(1, numba.get_num_threads())
    results: list[BlockResult] = []
    if threads == 1 or len(origins) <= 1:
        for done, origin in enumerate(origins, 1):
            results.append(mesh_block(prep, origin, block))
            if progress is not None:
                progress(done, len(origins))
        return results
    pending = iter(origins)
    with concurrent.futures.ThreadPoolExecutor(threads) as pool:
        running = set()
        try:
            while True:
                while len(running) < IN_FLIGHT_PER_THREAD * threads:
                    origin = next(pending, None)
                    if origin is None:
                        break
                    running.add(pool.submit(mesh_block, prep, origin, block))
                if not running:
                    return results
                done, running = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
                for future in done:
                    results.append(future.result())
                if progress is not None:
                    progress(len(results), len(origins))
        finally:
            for future in running:
                future.cancel()


def _dispatched(text, scene, resolution, cap, origins, block, workers, scheduler, progress, prep):
    """The blocks as tasks for fsurf.app.batch: local worker processes or a Dask cluster."""
    from fsurf.app import batch

    bounds = "bounds " + ", ".join(f"{lo!r}:{hi!r}" for lo, hi in scene.bounds)
    script = f"{text}\n{bounds}"
    tasks = [
        MeshTask(
            script,
            resolution=int(resolution),
            cap=bool(cap),
            block=block,
            origins=tuple(map(tuple, chunk)),
            packet=prep.packet is not None,
            check_unseen=prep.check_unseen,
            planes=prep.grid.planes,
        )
        for chunk in np.array_split(origins, max(1, math.ceil(len(origins) / BLOCKS_PER_TASK)))
        if len(chunk)
    ]
    total, done, results = len(origins), 0, []
    for task, result in batch.run(tasks, workers=workers, scheduler=scheduler):
        results.extend(result)
        done += len(task.origins)
        if progress is not None:
            progress(done, total)
    return results


@dataclass(frozen=True)
class MeshTask:
    """Blocks of a mesh for fsurf.app.batch: the scene as text (with its bounds) and the blocks' lowest cells."""

    text: str
    source: str = "<mesh>"
    resolution: int = DEFAULT_RESOLUTION
    cap: bool = False
    block: int = BLOCK
    origins: tuple = ()
    key: object = None
    packet: bool = False  # with F's packet kernel (compiled by the caller; a worker on another machine compiles it)
    check_unseen: bool = False  # count the cells that hold surface their corners do not show
    planes: tuple | None = None  # a refined lattice's planes (Grid.planes); None: the resolution's uniform one

    def run(self, progress=None) -> list[BlockResult]:
        from fsurf.scene import scene_from_text

        return self.run_scene(scene_from_text(self.text, source=self.source), progress)

    def run_scene(self, scene, progress=None) -> list[BlockResult]:
        prep = prepare(scene, self.resolution, self.cap, self.planes)
        if self.packet:
            prep.with_packet(compile=True)
        prep.check_unseen = self.check_unseen
        if self.check_unseen:
            prep.with_slope()
        out = []
        for origin in self.origins:
            if progress is not None:
                progress(len(out) / len(self.origins))
            out.append(mesh_block(prep, origin, self.block))
        return out
