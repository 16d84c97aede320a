"""Framing: the default camera follows the box, `view fit` fills the image with the surface, and an orbit
made from an eye starts where the eye stands."""

import math

import numpy as np
import pytest

import fsurf
from fsurf import camera
from fsurf.errors import FsurfError
from fsurf.scene import Scene, scene_from_text

TORUS = "(x^2 + y^2 + z^2 + 1 - 0.3^2)^2 = 4(x^2 + y^2)"  # radius 1, tube 0.3


def test_the_default_camera_scales_with_the_box():
    assert scene_from_text("x = 0").camera.eye == (12.0, 9.0, 15.0) == Scene().camera.eye  # -5:5: as it was
    two = scene_from_text("bounds -2:2; x = 0").camera
    np.testing.assert_allclose(two.eye, (4.8, 3.6, 6.0))
    assert two.look_at == (0.0, 0.0, 0.0)
    box = scene_from_text("bounds 0:10, 0:2, 0:2; x = 1").camera
    np.testing.assert_allclose(box.eye, (5 + 12, 1 + 9, 1 + 15))
    assert box.look_at == (5.0, 1.0, 1.0)
    assert scene_from_text("bounds none; x = 0").camera.eye == (12.0, 9.0, 15.0)


def test_a_small_box_frames_its_torus():
    """The issue's case: bounds -2:2 and a torus of radius 1 showed a speck from (12, 9, 15)."""
    framed = fsurf.render(TORUS + "; bounds -2:2", width=48, height=48)
    speck = fsurf.render(TORUS + "; bounds -2:2", width=48, height=48, eye=(12, 9, 15))
    assert framed.stats["hit_fraction"] > 5 * speck.stats["hit_fraction"]  # (5/2)² closer: 6x the area
    assert framed.stats["hit_fraction"] > 0.05  # the box fills the view: a thin torus in it, a fair share


def test_a_given_eye_or_look_at_stays_as_given():
    scene = scene_from_text("eye 3, 2, 4; bounds -1:1, -1:1, 0:2; x = 0")
    assert scene.camera.eye == (3.0, 2.0, 4.0) and scene.camera.look_at == (0.0, 0.0, 0.0)
    scene = scene_from_text("bounds -1:1, -1:1, 0:2; eye 3, 2, 4; x = 0")
    assert scene.camera.look_at == (0.0, 0.0, 0.0)  # an eye that is given looks at the origin, as it always did
    scene = scene_from_text("look_at 1, 0, 0; bounds -2:2; x = 0")
    assert scene.camera.look_at == (1.0, 0.0, 0.0)
    np.testing.assert_allclose(scene.camera.eye, (4.8, 3.6, 6.0))


def test_an_orbit_starts_from_the_eye():
    scene = scene_from_text("eye 3, -2, 4; look_at 0.5, 0, 0; orbit phi=10; x = 0")
    start = camera.orbit_through((3, -2, 4), (0.5, 0, 0), 40)
    assert scene.camera.theta == pytest.approx(start.theta) and scene.camera.phi == 10
    assert scene.camera.distance == pytest.approx(math.dist((3, -2, 4), (0.5, 0, 0)))
    turned = scene_from_text("eye 3, -2, 4; look_at 0.5, 0, 0; orbit theta=" + repr(start.theta) + "; x = 0")
    np.testing.assert_allclose(turned.camera.basis()[0], (3, -2, 4), atol=1e-12)  # the same place: no jump
    small = scene_from_text("bounds -2:2; orbit theta=10; x = 0").camera
    assert small.distance == pytest.approx(camera.default_distance(((-2, 2),) * 3))  # follows the box


def test_view_fit_frames_a_small_sphere():
    """The issue's test: a sphere of radius 0.2 in the default bounds covers at least 30% of the image."""
    plain = fsurf.render("x^2 + y^2 + z^2 = 0.04", width=64, height=64)
    fitted = fsurf.render("x^2 + y^2 + z^2 = 0.04; view fit", width=64, height=64)
    assert plain.stats["hit_fraction"] < 0.01
    assert fitted.stats["hit_fraction"] >= 0.30
    assert "fitted_camera" in fitted.stats and fitted.scene.fit  # the Render keeps the scene as given
    before, after = plain.scene.camera.basis()[3], fitted.camera.basis()[3]
    np.testing.assert_allclose(after, before, atol=1e-9)  # the camera keeps its direction


@pytest.mark.parametrize(
    "text, size",
    [
        ("(x - 3)^2 + y^2 + (z + 2)^2 = 0.25; view fit; orbit theta=90", (80, 48)),  # off-centre, wide image
        (TORUS + "; bounds -2:2; view fit; fov 25", (48, 64)),  # tall image, narrow lens
        ("sin(x) sin(y) sin(z) = -0.1; view fit", (48, 48)),  # loose bounds everywhere: the whole box
    ],
)
def test_view_fit_fills_without_cutting(text, size):
    r = fsurf.render(text, width=size[0], height=size[1])
    hit = r.hit
    assert r.stats["hit_fraction"] > 0.2
    assert not (hit[0].any() or hit[-1].any() or hit[:, 0].any() or hit[:, -1].any())  # nothing cut off


def test_view_fit_without_interval_bounds_uses_a_quick_render(monkeypatch):
    from fsurf.march import skip

    def no_bounds(*args):
        raise FsurfError("no interval bounds")

    monkeypatch.setattr(skip, "value_kernel", no_bounds)
    r = fsurf.render("x^2 + y^2 + z^2 = 1; view fit", width=48, height=48)
    assert r.stats["hit_fraction"] > 0.3


@pytest.mark.parametrize(
    "text, message",
    [
        ("x^2 + y^2 + z^2 = 1; bounds none; view fit", "give bounds"),
        ("(x - 20)^2 + y^2 + z^2 = 1; view fit", "finds no surface inside the bounds"),
    ],
)
def test_view_fit_errors(text, message):
    with pytest.raises(FsurfError, match=message):
        fsurf.render(text, width=16, height=16)


def test_a_placed_camera_turns_fit_off_and_an_orbit_angle_keeps_it():
    scene = scene_from_text("x = 0; view fit")
    assert scene.fit
    assert not scene.set("eye", (1, 2, 3)).fit and not scene.set("look_at", (0, 0, 1)).fit
    assert scene.set("orbit", {"theta": 30.0}).fit and not scene.set("orbit", {"distance": 9.0}).fit
    assert scene.set("fov", 30).fit and scene.set("size", (40, 30)).fit


def test_eye_and_theta_together_are_an_error_naming_both():
    with pytest.raises(FsurfError, match="eye and theta both place the camera"):
        fsurf.render("x^2 + y^2 + z^2 = 1", width=8, height=8, eye=(3, 2, 4), theta=30)
