"""Extreme views and image sizes: straight down the up vector, one pixel, an empty box, 4096².

Thin features, extreme scales, singular equations and overflow are checked
for every method, against exact answers, in tests/march/test_conformance.py.
"""

import math

import numpy as np
import pytest

import fsurf


@pytest.mark.parametrize("eye, up", [((0, 6, 0), (0, 1, 0)), ((0, -6, 0), (0, 1, 0))])
def test_looking_straight_down_or_up(eye, up):
    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=32, height=32, bounds=(-2, 2), eye=eye, up=up)
    assert r.hit.any() and np.isfinite(r.rgba).all()


def test_one_pixel_and_an_empty_box():
    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=1, height=1, bounds=(-2, 2), eye=(0, 0, 5))
    assert r.hit.shape == (1, 1) and r.hit[0, 0] and r.depth[0, 0] == pytest.approx(4, abs=1e-12)
    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=16, height=16, bounds=(3, 4), eye=(8, 8, 8), look_at=(3.5, 3.5, 3.5))
    assert not r.hit.any()


def test_a_big_image():
    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=4096, height=4096, bounds=(-2, 2), eye=(0, 0, 4), fov=40)
    # the sphere's disc: its angular radius is asin(1/4); the image's half height is tan(20°)
    covered = (math.tan(math.asin(0.25)) / math.tan(math.radians(20))) ** 2 * math.pi / 4
    assert r.hit.mean() == pytest.approx(covered, rel=1e-3)
