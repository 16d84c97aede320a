"""What a block's compiled work makes (fsurf.mesh.cells, driven by fsurf.app.mesh): closed, oriented meshes on
the surface, sharp where F is, manifold where the surface is thinner than a cell, finite at singular points."""

from __future__ import annotations

import numpy as np
import pytest

from fsurf.app.mesh import mesh

trimesh = pytest.importorskip("trimesh")

SPHERE = "x^2 + y^2 + z^2 = 1"
TORUS = "(x^2 + y^2 + z^2 + 1 - 0.09)^2 = 4(x^2 + y^2)"
CUBE = "max(abs(x), max(abs(y), abs(z))) = 1"
CLOSED = {"sphere": (SPHERE, (-1.5, 1.5)), "torus": (TORUS, (-1.5, 1.5)), "cube": (CUBE, (-1.3, 1.3))}


@pytest.fixture(scope="module")
def sphere():
    return mesh(SPHERE, bounds=(-1.5, 1.5), resolution=24)


@pytest.mark.parametrize("name", sorted(CLOSED))
def test_closed_surfaces_are_watertight_and_face_outwards(name):
    text, bounds = CLOSED[name]
    m = mesh(text, bounds=bounds, resolution=20)
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume > 0  # counter-clockwise seen from F > 0: normals point out
    area = np.linalg.norm(np.cross(*(tm.triangles[:, 1:] - tm.triangles[:, :1]).transpose(1, 0, 2)), axis=1)
    assert area.min() > 0 and np.isfinite(m.vertices).all()
    # the vertex normals are the surface's, pointing the same way as the faces
    face_normals = tm.face_normals
    agree = np.einsum("ij,ij->i", m.normals[m.faces[:, 0]], face_normals)
    assert np.median(agree) > 0.9


def test_vertices_lie_on_the_surface(sphere):
    r = np.linalg.norm(sphere.vertices, axis=1)
    assert np.abs(r - 1).max() < 1e-12
    assert sphere.stats["unprojected"] == 0
    np.testing.assert_allclose(sphere.normals, sphere.vertices / r[:, None], atol=1e-9)


def test_torus_vertices_on_the_surface():
    m = mesh(TORUS, bounds=(-1.5, 1.5), resolution=32)
    x, y, z = m.vertices.T
    rho = np.sqrt(x**2 + y**2)
    assert np.abs(np.hypot(rho - 1, z) - 0.3).max() < 1e-9


def test_cube_edges_and_corners_stay_sharp():
    resolution, half = 20, 1.3
    m = mesh(CUBE, bounds=(-half, half), resolution=resolution)
    cell = 2 * half / resolution
    # points spread over every triangle: their distance to the exact cube
    rng = np.random.default_rng(1)
    w = rng.dirichlet((1, 1, 1), size=(len(m.faces), 8))
    points = np.einsum("fsk,fkd->fsd", w, m.vertices[m.faces]).reshape(-1, 3)
    distance = np.abs(np.abs(points).max(axis=1) - 1)  # |F| is the distance for this F outside, a lower bound inside
    assert distance.max() <= cell / 20
    # the 8 corners are vertices
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    nearest = np.linalg.norm(m.vertices[None] - corners[:, None], axis=2).min(axis=1)
    assert nearest.max() < 1e-9


def test_thin_tube_stays_manifold():
    # a tube thinner than a cell along a face diagonal: pieces meet along two arcs of one face. At resolution
    # 10 it runs between the corners (an empty mesh); refine finds it and meshes finer until the corners see it
    text = "(x - y)^2/2 + (z - 0.05)^2 = 0.02^2"
    m = mesh(text, bounds=((-1, 1), (-1, 1), (-0.45, 0.55)), resolution=10, refine=True)
    assert m.stats["tried"][0][1] > 0 and len(m.faces) > 0
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    edges = np.sort(tm.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts <= 2).all()  # no edge in more than two triangles, where the tube is clipped too


def test_cap_closes_a_clipped_surface():
    text = "sin(x) sin(y) sin(z) = -0.1"
    open_mesh = mesh(text, bounds=(-5, 5), resolution=16)
    assert not trimesh.Trimesh(open_mesh.vertices, open_mesh.faces, process=False).is_watertight
    capped = mesh(text, bounds=(-5, 5), resolution=16, cap=True)
    tm = trimesh.Trimesh(capped.vertices, capped.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    assert np.all(np.abs(capped.vertices) <= 5 + 1e-12)


def test_no_nan_at_singular_points():
    cone = mesh("x^2 + y^2 = z^2", bounds=(-1, 1), resolution=16)  # the apex is a lattice corner: F = ∇F = 0
    assert np.isfinite(cone.vertices).all() and np.isfinite(cone.normals).all()
    root = mesh("sqrt(1 - x^2 - y^2) - 0.5 - z", bounds=(-1.2, 1.2), resolution=16)  # undefined outside r = 1
    assert np.isfinite(root.vertices).all() and np.isfinite(root.normals).all() and len(root.faces) > 0


def test_blocks_stitch_exactly():
    one = mesh(TORUS, bounds=(-1.5, 1.5), resolution=30, block=64)
    many = mesh(TORUS, bounds=(-1.5, 1.5), resolution=30, block=4)
    assert many.stats["blocks"] > 20 and one.stats["blocks"] == 1
    assert len(one.faces) == len(many.faces)
    tm = trimesh.Trimesh(many.vertices, many.faces, process=False)
    assert tm.is_watertight
    np.testing.assert_array_equal(np.sort(one.vertices, axis=0), np.sort(many.vertices, axis=0))


def test_a_shell_thinner_than_a_cell_stays_closed_where_it_is_seen():
    # |r² - 1| = 0.01 at 32 cells: the corners see pieces of the shell only; those pieces must be closed,
    # with tube fans and fallback vertices (regression: a fan's centre key was once overwritten)
    m = mesh("abs(x^2 + y^2 + z^2 - 1) = 0.01", bounds=(-1.5, 1.5), resolution=32)
    assert m.stats["tube_fans"] > 0 and m.stats["faces_lost"] == 0
    tm = trimesh.Trimesh(m.vertices, m.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    r = np.linalg.norm(m.vertices, axis=1)
    assert np.abs(r**2 - 1).max() < 0.01 + 1e-9  # every vertex on (or between) the shell's two spheres


def test_the_packet_kernel_makes_the_point_kernels_mesh():
    """Blocks evaluate F in batches through its vectorised packet kernel or point by point: the same mesh,
    vertices within rounding (vecmath is within an ulp of libm), also with the cap and across blocks."""
    text = "sin(3x) sin(3y) sin(3z) = -0.1"
    for kwargs in (dict(block=8), dict(cap=True)):
        point = mesh(text, bounds=(-1, 1), resolution=16, packet=False, **kwargs)
        packet = mesh(text, bounds=(-1, 1), resolution=16, packet=True, **kwargs)
        assert packet.stats["packet"] and not point.stats["packet"]
        assert len(point.faces) == len(packet.faces) and len(point.vertices) == len(packet.vertices)
        np.testing.assert_allclose(np.sort(packet.vertices, axis=0), np.sort(point.vertices, axis=0), atol=1e-12)
        tm = trimesh.Trimesh(packet.vertices, packet.faces, process=False)
        assert tm.is_winding_consistent and (tm.is_watertight or not kwargs.get("cap"))


def test_refine_finds_a_shell_the_corners_miss_and_meshes_it_whole():
    """A shell thinner than a cell: the corners see parts of it; fsurf.mesh.unseen proves the rest is there,
    and `refine` meshes finer until no cell hides surface: the whole shell, closed (area 4π (1.1 + 0.9))."""
    text, bounds = "abs(x^2 + y^2 + z^2 - 1) = 0.1", (-1.5, 1.5)
    coarse = mesh(text, bounds=bounds, resolution=8, packet=False)
    refined = mesh(text, bounds=bounds, resolution=8, packet=False, refine=True)
    tried = refined.stats["tried"]
    assert tried[0] == [8, tried[0][1]] and tried[0][1] > 0 and tried[-1][1] == 0
    assert refined.stats["resolution"] == tried[-1][0] > 8
    tm = trimesh.Trimesh(refined.vertices, refined.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    whole = 8 * np.pi
    assert abs(tm.area - whole) < 0.02 * whole
    assert trimesh.Trimesh(coarse.vertices, coarse.faces, process=False).area < 0.9 * whole
    # where the corners show all of the surface, no cell is reported
    sphere = mesh(SPHERE, bounds=(-1.5, 1.5), resolution=12, packet=False, refine=True)
    assert sphere.stats["tried"] == [[12, 0]]


def test_refine_cuts_only_the_slabs_of_the_cells_that_hide_a_plate():
    """A plate 0.016 thick between the lattice's planes, beside a ball: lost at 32 (cells 0.075); `refine`
    cuts the cells that hide it by planes across the lattice, not the whole lattice: one lattice of cells
    of two and more sizes, no seams (watertight), every vertex on F = 0, the area of ball and plate."""
    text = "min(x^2 + y^2 + z^2 - 0.36, max(abs(x - 0.77) - 0.008, max(abs(y) - 0.5, abs(z) - 0.5))) = 0"
    bounds = (-1.2, 1.2)
    coarse = mesh(text, bounds=bounds, resolution=32, packet=False)
    refined = mesh(text, bounds=bounds, resolution=32, packet=False, refine=True)
    exact = 4 * np.pi * 0.36 + 2 * 1.0 + 4 * 0.016  # the ball, the plate's two faces and its four sides
    assert trimesh.Trimesh(coarse.vertices, coarse.faces, process=False).area < 0.75 * exact  # the plate is lost
    tried = refined.stats["tried"]
    assert tried[0][0] == 32 and tried[0][1] > 0 and tried[-1][1] == 0 and refined.stats["resolution"] > 32
    cells = refined.stats["cells"]
    uniform = refined.stats["resolution"]  # the finest cell's: what refining the whole lattice would mesh at
    assert max(cells) < 0.6 * uniform and cells[0] < 40  # x: the plate's slab alone is cut (twice)
    tm = trimesh.Trimesh(refined.vertices, refined.faces, process=False)
    assert tm.is_watertight and tm.is_winding_consistent
    assert abs(tm.area - exact) < 0.03 * exact
    x, y, z = refined.vertices.T
    f = np.minimum(
        x**2 + y**2 + z**2 - 0.36, np.maximum(np.abs(x - 0.77) - 0.008, np.maximum(np.abs(y), np.abs(z)) - 0.5)
    )
    assert np.abs(f).max() < 1e-9  # on the surface: each vertex placed within its own (uneven) cell


# F's bounds narrowed by the mean-value form (fsurf.mesh.cells.narrowed): still bounds, and narrower
NARROWED = [
    TORUS,
    "max(sqrt(x^2 + y^2 + z^2) - 0.8, abs(sin(6x) cos(6y) + sin(6y) cos(6z) + sin(6z) cos(6x)) - 0.3) = 0",
    "sqrt(1 - x^2 - y^2) = z",  # undefined in part of a box
    "sign(x - 0.1) + y^2 = z",  # jumps: ∇F bounds nothing there
    "exp(x) y - log(1 + z^2) = 0.2",
]


def _narrowed_kernels(text):
    from fsurf.kernels.interval import compile_interval
    from fsurf.kernels.surface import compile_surface
    from fsurf.lang.meaning import parse

    equation = parse(text)[0][-1]
    return compile_interval(equation.expr), compile_surface(equation.expr).surface


@pytest.mark.parametrize("text", NARROWED)
def test_narrowed_bounds_still_hold_f(text):
    """Random boxes of a cell's size and smaller: every sample of F lies within the narrowed bounds (a wrong
    gradient, or a mean-value form without the box's offsets, puts samples outside)."""
    from fsurf.mesh.cells import narrowed

    interval, surface = _narrowed_kernels(text)
    p, rng = np.zeros(1), np.random.default_rng(7)
    for _ in range(300):
        lo = rng.uniform(-1.3, 1.1, 3)
        hi = lo + rng.uniform(0.0, 0.3, 3) * (rng.random(3) < 0.9)  # some boxes flat along an axis
        box = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
        r = interval(*box, p)
        flo, fhi = narrowed(interval, p, *box, r[0], r[1], r)
        assert r[0] <= flo or np.isnan(r[0]) and np.isnan(flo)
        for point in rng.uniform(lo, hi, (40, 3)):
            f = surface(*point, p)[0]
            if np.isfinite(f):
                slack = 1e-12 * (1 + abs(f))
                assert flo - slack <= f <= fhi + slack, (text, box, point, f, (flo, fhi), (r[0], r[1]))


def test_narrowed_bounds_of_the_torus_are_nearly_its_range():
    """Over an eighth of a 128-cell beside the torus, the kernel's own bounds are 7 times F's range; the
    narrowed ones within a fifth of it: the unseen search (and refine) skips the cells beside the surface."""
    from fsurf.mesh.cells import narrowed

    interval, surface = _narrowed_kernels(TORUS)
    p, h = np.zeros(1), 3.0 / 128 / 16
    c = np.array([1.3, 0.01, 0.02])
    box = (c[0] - h, c[0] + h, c[1] - h, c[1] + h, c[2] - h, c[2] + h)
    r = interval(*box, p)
    flo, fhi = narrowed(interval, p, *box, r[0], r[1], r)
    samples = [surface(*q, p)[0] for q in np.random.default_rng(1).uniform(c - h, c + h, (4000, 3))]
    true = max(samples) - min(samples)
    assert r[1] - r[0] > 5 * true
    assert fhi - flo < 1.2 * true


def test_the_unseen_search_proves_monotone_axes():
    """Where ∂F/∂x excludes 0 over a box the unseen search skips x's edges: its bits come from the kernel
    with ∇F's bounds (the interval kernel of F alone gives none, and the shortcut would never run)."""
    from fsurf.app.mesh import make_grid
    from fsurf.mesh.unseen import _hold_monotone

    interval, _ = _narrowed_kernels(SPHERE)
    grid, p = make_grid(((-1.5, 1.5),) * 3, 16, False).array(), np.zeros(1)
    hold, bits = _hold_monotone(interval, interval, p, grid, 0.55, 0.6, -0.9, -0.8, -0.1, 0.1)
    assert hold and bits == 0b011  # x and y: ∂F/∂x, ∂F/∂y exclude 0; z straddles 0
