"""fsurf.app.mesh end to end: scripts' statements, worker processes and Dask, files that read back, errors
(through Python, the CLI and the REPL), and meshes sampled back as data (fsurf.app.sampling)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from fsurf.app.mesh import FORMATS, mesh
from fsurf.app.sampling import mesh_distance as signed_distance
from fsurf.errors import FsurfError

trimesh = pytest.importorskip("trimesh")

SPHERE = "x^2 + y^2 + z^2 = 1"
TORUS = "(x^2 + y^2 + z^2 + 1 - 0.09)^2 = 4(x^2 + y^2)"
CUBE = "max(abs(x), max(abs(y), abs(z))) = 1"


@pytest.fixture(scope="module")
def sphere():
    return mesh(SPHERE, bounds=(-1.5, 1.5), resolution=24)


def test_parameters_definitions_and_bounds_statements_work_as_in_renders():
    a = mesh("r := 0.8; r2 := r^2; x^2 + y^2 + z^2 = r2", bounds=(-1, 1), resolution=12)
    b = mesh("r := 0.8\nbounds -1:1\nx^2 + y^2 + z^2 = r^2", resolution=12)
    np.testing.assert_allclose(np.linalg.norm(a.vertices, axis=1), 0.8, atol=1e-12)
    assert len(a.faces) == len(b.faces)


def test_worker_processes_give_the_same_mesh():
    local = mesh(SPHERE, bounds=(-1.5, 1.5), resolution=20, block=8)
    spread = mesh(SPHERE, bounds=(-1.5, 1.5), resolution=20, block=8, workers=2)
    np.testing.assert_array_equal(np.sort(local.vertices, axis=0), np.sort(spread.vertices, axis=0))
    assert len(local.faces) == len(spread.faces)


def test_dask_meshes_blocks_and_ships_data_files(tmp_path, monkeypatch):
    """Blocks on a real two-worker Dask cluster, the data file sent by content: the same mesh as here."""
    distributed = pytest.importorskip("distributed")
    monkeypatch.chdir(tmp_path)
    grid = np.linspace(-1, 1, 12)
    x, y, z = np.meshgrid(grid, grid, grid, indexing="ij")
    np.save(tmp_path / "ball.npy", x**2 + y**2 + z**2)
    text = 'fourier("ball.npy", box=-1:1) = 0.5'
    local = mesh(text, bounds=(-1, 1), resolution=16, block=8)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        spread = mesh(text, bounds=(-1, 1), resolution=16, block=8, scheduler=cluster.scheduler_address)
    assert spread.stats["blocks"] > 1
    np.testing.assert_array_equal(np.sort(local.vertices, axis=0), np.sort(spread.vertices, axis=0))
    assert len(local.faces) == len(spread.faces)


@pytest.mark.parametrize("ext", FORMATS)
def test_every_format_reads_back(sphere, tmp_path, ext):
    path = tmp_path / f"sphere{ext}"
    sphere.save(path)
    back = trimesh.load(path, force="mesh", process=False)
    if ext == ".stl":  # STL stores each triangle's own corners: merge them to compare
        back.merge_vertices()
    assert len(back.vertices) == len(sphere.vertices) and len(back.faces) == len(sphere.faces)
    assert back.is_watertight and back.volume > 0  # outward normals survive
    np.testing.assert_allclose(np.sort(back.vertices, axis=0), np.sort(sphere.vertices, axis=0), atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(resolution=0), "resolution must be from 1"),
        (dict(resolution=10**6), "too large"),
        (dict(resolution=2.5), "whole number"),
        (dict(bounds=None), "needs bounds"),
    ],
)
def test_bad_arguments_are_clear(kwargs, message):
    with pytest.raises(FsurfError, match=message):
        mesh(SPHERE, **{"bounds": (-1, 1), **kwargs})


def test_save_refuses_unknown_formats(sphere, tmp_path):
    with pytest.raises(FsurfError, match="use one of"):
        sphere.save(tmp_path / "sphere.xyz")
    assert not list(tmp_path.iterdir())


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fsurf", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.parametrize(
    "args, message",
    [
        (["-o", "out.xyz"], "cannot write a mesh as '.xyz'"),
        (["-o", "out.stl", "--resolution", "0"], "resolution must be from 1"),
        (["-o", "out.stl", "--resolution", "100000"], "too large"),
        (["-o", "out.stl", "--bounds", "none"], "needs bounds"),
    ],
)
def test_cli_errors_are_one_line_exit_2_and_no_file(tmp_path, args, message):
    done = _cli("mesh", SPHERE, *args, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_cli_mesh_and_script_statement(tmp_path):
    done = _cli("mesh", SPHERE, "-o", "s.ply", "--bounds", "-1.5:1.5", "--resolution", "16", "--stats", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "triangles" in done.stdout
    back = trimesh.load(tmp_path / "s.ply", process=False)
    assert back.is_watertight
    (tmp_path / "scene.fsurf").write_text(f'bounds -1.5:1.5\n{SPHERE}\nmesh "a.obj" resolution 12\nmesh b.off\n')
    done = _cli("run", "scene.fsurf", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "a.obj").exists() and (tmp_path / "b.off").exists()
    small = trimesh.load(tmp_path / "a.obj", force="mesh", process=False)
    large = trimesh.load(tmp_path / "b.off", force="mesh", process=False)
    assert len(small.faces) < len(large.faces)  # resolution 12, then the default 128


def test_cli_refine_meshes_a_shell_thinner_than_a_cell_whole(tmp_path):
    shell = ("mesh", "abs(x^2 + y^2 + z^2 - 1) = 0.1", "--bounds", "-1.5:1.5", "--resolution", "8")
    done = _cli(*shell, "-o", "coarse.ply", cwd=tmp_path)  # every corner of a 0.375 cell misses the 0.2 shell
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "no surface was found inside the bounds at resolution 8" in done.stderr and "--refine" in done.stderr
    assert not (tmp_path / "coarse.ply").exists()
    done = _cli(*shell, "-o", "refined.ply", "--refine", "--stats", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "refine: resolutions 8 (" in done.stdout
    refined = trimesh.load(tmp_path / "refined.ply", process=False)
    whole = 8 * np.pi  # 4π (1.1 + 0.9): both sheets
    assert refined.is_watertight and abs(refined.area - whole) < 0.02 * whole


def test_repl_mesh_command_and_statement(tmp_path, monkeypatch):
    import io

    from fsurf.ui.session import Session
    from fsurf.ui.terminal import Screen

    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    session = Session(Screen(out, images="off"), preview=False)
    session.execute("size 16x16\nbounds -1.5:1.5\nx^2 + y^2 + z^2 = 1")
    session.execute(":mesh a.stl 12")
    session.execute('mesh "b.ply" resolution 10')
    assert session.last_error is None, session.last_error
    assert "wrote a.stl" in out.getvalue() and "wrote b.ply" in out.getvalue()
    assert trimesh.load(tmp_path / "b.ply", process=False).is_watertight
    session.execute(":mesh c.xyz")
    assert session.last_error is not None and "use one of" in str(session.last_error)


def test_open_meshes_are_refused_unless_unsigned(tmp_path):
    cut = mesh(SPHERE, bounds=((-1.5, 1.5), (-1.5, 1.5), (-0.5, 1.5)), resolution=16)  # the box cuts it open
    cut.save(tmp_path / "cut.ply")
    with pytest.raises(FsurfError, match="not a closed mesh.*--unsigned"):
        signed_distance(tmp_path / "cut.ply", 8)
    data, _ = signed_distance(tmp_path / "cut.ply", 8, unsigned=True)
    assert (data >= 0).all() and np.isfinite(data).all()


def test_cli_sample_mesh_errors(tmp_path):
    done = _cli("sample", "missing.stl", "--grid", "8", "-o", "f.npz", cwd=tmp_path)
    assert done.returncode == 2 and "cannot read 'missing.stl'" in done.stderr
    assert not (tmp_path / "f.npz").exists()


def test_round_trip_mesh_sample_render(tmp_path):
    """Mesh a surface, sample the mesh's distance, render the series: the same surface to the grid's resolution."""
    import fsurf

    cube = mesh(CUBE, bounds=(-1.4, 1.4), resolution=32)
    cube.save(tmp_path / "cube.glb")
    done = _cli("sample", "cube.glb", "--grid", "32", "--bounds", "-1.5:1.5", "-o", "cube.npz", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    view = dict(width=48, height=48, bounds=(-1.5, 1.5), eye=(3, 2.5, 4))
    original = fsurf.render(CUBE, **view)
    series = fsurf.render(f'fourier("{tmp_path / "cube.npz"}") = 0', **view)
    both = original.hit & series.hit
    assert (original.hit != series.hit).mean() < 0.03
    grid_cell = 3 / 31
    assert np.median(np.abs(original.depth[both] - series.depth[both])) < grid_cell / 2
