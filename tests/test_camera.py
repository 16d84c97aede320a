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


def numpy_rays(camera, width, height, jitter=(0.5, 0.5), window=None):
    """The rays as the NumPy broadcast expression that camera.rays replaced computes them."""
    eye, right, up, forward = camera.basis()
    focal = (height / 2) / math.tan(math.radians(camera.fov) / 2)
    x0, y0, x1, y1 = window or (0, 0, width, height)
    u = np.arange(x0, x1, dtype=np.float64) + jitter[1] - width / 2
    v = height / 2 - (np.arange(y0, y1, dtype=np.float64) + jitter[0])
    d = u[None, :, None] * right + v[:, None, None] * up + focal * forward
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(eye, d.shape), d


@pytest.mark.parametrize("seed", range(4))
def test_the_rays_are_the_broadcast_expressions_bit_for_bit(seed):
    """Renders, goldens and tiles depend on every direction's last bit: an axis at a time, camera.rays keeps the
    broadcast expression's order of operations."""
    rng = np.random.default_rng(seed)
    cameras = [
        Orbit(
            theta=rng.uniform(-180, 180),
            phi=rng.uniform(-89, 89),
            distance=rng.uniform(0.5, 50),
            fov=rng.uniform(5, 120),
        ),
        Pinhole(eye=tuple(rng.normal(size=3) * 10), look_at=tuple(rng.normal(size=3)), fov=rng.uniform(5, 120)),
    ]
    for camera in cameras:
        width, height = (int(n) for n in rng.integers(1, 90, size=2))
        jitter = tuple(rng.uniform(0, 1, size=2))
        x0, y0 = int(rng.integers(0, width)), int(rng.integers(0, height))
        for window in (None, (x0, y0, width, height)):
            origins, directions = rays(camera, width, height, jitter, window)
            want_origins, want = numpy_rays(camera, width, height, jitter, window)
            assert directions.shape == want.shape and directions.flags.c_contiguous
            np.testing.assert_array_equal(directions, want)
            np.testing.assert_array_equal(origins, want_origins)


def test_a_large_image_rays_on_several_threads_are_the_same_rays():
    """From camera.BANDED_RAYS rays on, each thread fills a band of rows: bands that overlap, leave a row out or
    start at the wrong row of v show here."""
    import numba

    from fsurf import camera as cameras

    camera = Orbit(theta=30, phi=20, distance=12, fov=40)
    width, height = 301, 3 + cameras.BANDED_RAYS // 301
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(min(3, numba.config.NUMBA_NUM_THREADS))
        origins, directions = rays(camera, width, height, (0.25, 0.75), None)
    finally:
        numba.set_num_threads(before)
    want_origins, want = numpy_rays(camera, width, height, (0.25, 0.75), None)
    np.testing.assert_array_equal(directions, want)
    np.testing.assert_array_equal(origins, want_origins)
