"""A closed mesh's signed distance on a grid (fsurf.mesh.distance, read through fsurf.app.sampling)."""

from __future__ import annotations

import numpy as np
import pytest

from fsurf.app.mesh import mesh
from fsurf.app.sampling import mesh_distance as signed_distance

pytest.importorskip("trimesh")


@pytest.fixture(scope="module")
def sphere():
    return mesh("x^2 + y^2 + z^2 = 1", bounds=(-1.5, 1.5), resolution=24)


def test_signed_distance_of_a_closed_mesh(sphere, tmp_path):
    sphere.save(tmp_path / "s.stl")
    data, box = signed_distance(tmp_path / "s.stl", 17, ((-1.6, 1.6),) * 3)
    axes = [np.linspace(-1.6, 1.6, 17)] * 3
    x, y, z = np.meshgrid(*axes, indexing="ij")
    exact = np.sqrt(x**2 + y**2 + z**2) - 1
    cell = 3 / 24
    assert np.abs(data - exact).max() < cell / 4  # the mesh is within h²/8 of the sphere, the field exact to it
    assert np.all(np.sign(data[np.abs(exact) > cell]) == np.sign(exact[np.abs(exact) > cell]))
