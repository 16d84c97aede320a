"""The camera convention of the contract: pixel centres, row 0 on top, vertical fov, orbit rotation."""

import math

import numpy as np
import pytest

from fsurf.camera import Orbit, Pinhole, rays
from fsurf.errors import FsurfError


def test_pinhole_rays_pass_through_pixel_centres():
    cam = Pinhole(eye=(0, 0, 10), look_at=(0, 0, 0), up=(0, 1, 0), fov=90)
    o, d = rays(cam, 4, 2)
    assert o.shape == d.shape == (2, 4, 3)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1)
    assert np.allclose(o, (0, 0, 10))
    # fov 90, height 2: the image plane is at distance 1; pixel (0, 0) centre is at (-1.5, +0.5)
    expected = np.array([-1.5, 0.5, -1.0]) / math.sqrt(1.5**2 + 0.5**2 + 1)
    assert np.allclose(d[0, 0], expected)
    assert d[0, 0, 1] > 0 > d[1, 0, 1]  # row 0 is the top
    assert d[0, 0, 0] < 0 < d[0, 3, 0]  # column 0 is the left


def test_vertical_fov_is_exact():
    cam = Pinhole(eye=(0, 0, 5), look_at=(0, 0, 0), fov=40)
    h = 1000
    _, d = rays(cam, 3, h)
    # the top edge of the image (half a pixel above row 0's centre) is fov/2 above the axis
    top = math.atan2(d[0, 1, 1], -d[0, 1, 2])
    assert top == pytest.approx(math.radians(20) * (h - 1) / h, rel=1e-3)


def test_looking_straight_down_has_a_basis():
    cam = Pinhole(eye=(0, 10, 0), look_at=(0, 0, 0), up=(0, 1, 0), fov=40)
    eye, right, up, forward = cam.basis()
    frame = np.array([right, up, forward])
    assert np.allclose(frame @ frame.T, np.eye(3))
    _, d = rays(cam, 5, 5)
    assert np.isfinite(d).all()


def test_orbit_uses_the_paper_rotation():
    cam = Orbit(theta=90, phi=0, distance=10)
    eye, right, up, forward = cam.basis()
    # R_y(90°) takes the +z camera to +x, looking down -x
    assert np.allclose(eye, (10, 0, 0))
    assert np.allclose(forward, (-1, 0, 0))
    assert np.allclose(up, (0, 1, 0))
    below = Orbit(theta=0, phi=30, distance=10).basis()[0]
    assert below[1] == pytest.approx(-5)  # the paper's R_x: positive phi puts the eye below


def test_bad_cameras_are_user_errors():
    with pytest.raises(FsurfError, match="same"):
        rays(Pinhole(eye=(1, 1, 1), look_at=(1, 1, 1)), 2, 2)
    with pytest.raises(FsurfError, match="field of view"):
        rays(Pinhole(fov=180), 2, 2)
    with pytest.raises(FsurfError, match="distance"):
        rays(Orbit(distance=0), 2, 2)
