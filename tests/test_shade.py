"""The compiled shading pass against the same lighting written out in NumPy, case by case."""

from __future__ import annotations

import numpy as np
import pytest

from fsurf import shade
from fsurf.camera import Pinhole
from fsurf.colour import srgb_decode


def reference(t, grad, directions, basis, front=shade.FRONT, back=shade.BACK, background=None):
    """The lighting model in plain NumPy: what `shade.shade` must compute."""
    _, right, up, forward = basis
    k = shade.KEY_DIRECTION
    key = k[0] * right + k[1] * up - k[2] * forward
    key /= np.linalg.norm(key)
    hit = np.isfinite(t)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        scaled = grad / np.abs(grad).max(axis=-1, keepdims=True)
        normal = scaled / np.linalg.norm(scaled, axis=-1, keepdims=True)
    normal[~np.isfinite(normal).all(axis=-1) | ~hit] = np.nan
    rgba = np.zeros(t.shape + (4,))
    if background is not None:
        rgba[..., :3], rgba[..., 3] = srgb_decode(background), 1.0
    n = np.nan_to_num(normal)
    outside = (n * directions).sum(-1) <= 0
    n = np.where(outside[..., None], n, -n)
    view = -directions
    diffuse = shade.HEADLIGHT * np.clip((n * view).sum(-1), 0, 1) + shade.KEY_LIGHT * np.clip(n @ key, 0, 1)
    half = (key + view) / np.linalg.norm(key + view, axis=-1, keepdims=True)
    spec = shade.SPECULAR * np.clip((n * half).sum(-1), 0, 1) ** shade.SHININESS
    base = np.where(outside[..., None], srgb_decode(front), srgb_decode(back))
    colour = np.clip(base * (shade.AMBIENT + diffuse)[..., None] + spec[..., None], 0, 1)
    rgba[hit, :3], rgba[hit, 3] = colour[hit], 1.0
    return rgba, normal


@pytest.fixture(scope="module")
def rays():
    rng = np.random.default_rng(7)
    shape = (37, 53)
    d = rng.normal(size=shape + (3,))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    grad = rng.normal(size=shape + (3,)) * 10.0 ** rng.uniform(-3, 3, size=shape + (1,))
    t = np.where(rng.random(shape) < 0.6, rng.uniform(1, 20, shape), np.inf)
    grad[0, :5] = 0.0  # a vanishing gradient: no normal, ambient light only
    grad[1, :5] = np.nan
    grad[2, :5] = [1e200, -3e199, 2e198]  # |∇F| would overflow without the scaling
    grad[3, :5] = [1e-200, 2e-201, -1e-200]
    t[:4, :5] = 5.0
    t[4, :5] = np.nan  # an undefined depth is no hit
    return t, grad, d, Pinhole(eye=(3.0, 4.0, 5.0)).basis()


@pytest.mark.parametrize("background", [None, (1.0, 1.0, 1.0), (0.1, 0.2, 0.3)])
def test_compiled_shading_matches_the_numpy_lighting_model(rays, background):
    t, grad, d, basis = rays
    rgba, normal = shade.shade(t, grad, d, basis, front=(0.9, 0.1, 0.2), back=(0.2, 0.8, 0.4), background=background)
    want_rgba, want_normal = reference(t, grad, d, basis, (0.9, 0.1, 0.2), (0.2, 0.8, 0.4), background)
    assert rgba.dtype == np.float32 and rgba.shape == t.shape + (4,) and normal.shape == t.shape + (3,)
    np.testing.assert_allclose(rgba, want_rgba, atol=2e-6)
    np.testing.assert_array_equal(np.isnan(normal), np.isnan(want_normal))
    np.testing.assert_allclose(normal, want_normal, atol=1e-12)


def test_special_cases(rays):
    t, grad, d, basis = rays
    rgba, normal = shade.shade(t, grad, d, basis)
    assert np.isnan(normal[:2, :5]).all()  # vanishing and NaN gradients: no normal ...
    assert (rgba[:2, :5, 3] == 1).all()  # ... but still hits, lit by the ambient light
    np.testing.assert_allclose(np.linalg.norm(normal[2:4, :5], axis=-1), 1.0, rtol=1e-14)
    assert (rgba[4, :5] == 0).all() and np.isnan(normal[4, :5]).all()


def test_flat_and_strided_inputs(rays):
    """(N,) rays (the supersampled pixels) and non-contiguous views (a tile cut from a grown window)."""
    t, grad, d, basis = rays
    whole, _ = shade.shade(t, grad, d, basis)
    flat, _ = shade.shade(t.ravel(), grad.reshape(-1, 3), d.reshape(-1, 3), basis)
    np.testing.assert_array_equal(flat.reshape(whole.shape), whole)
    part, _ = shade.shade(t[3:20, 5:40], grad[3:20, 5:40], d[3:20, 5:40], basis)
    np.testing.assert_array_equal(part, whole[3:20, 5:40])


def test_display_bytes_are_what_a_png_stores():
    """fsurf view's compiled conversion (shade.display_bytes) against fsurf.image's NumPy passes: the same
    bytes, edge values included."""
    from fsurf import image
    from fsurf.shade import display_bytes

    rng = np.random.default_rng(3)
    rgba = rng.uniform(-0.2, 1.3, (96, 96, 4)).astype(np.float32)
    rgba[..., :3] *= np.clip(rgba[..., 3:], 0, 1)  # premultiplied, mostly
    rgba[0, :, 0], rgba[1, :, 1], rgba[2, :, 2] = np.nan, np.inf, -np.inf
    rgba[3, :, 3], rgba[4, :, 3], rgba[5, :, 3] = 0.0, 2.0, -1.0
    rgba[6, :, :3] = np.linspace(0.0, 0.01, 96)[:, None]  # about the curve's knee
    want, channels = image._display_pixels(rgba, "png")
    got = display_bytes(rgba)
    assert channels == ["R", "G", "B", "A"] and got.dtype == np.uint8 and got.shape == want.shape
    np.testing.assert_array_equal(got, want)


def test_the_code_table_is_the_numpy_steps():
    """display_bytes reads each colour's code from where fsurf.image's float32 steps change code: at every such
    threshold and its neighbours, and at a million values spread over [0, 1] (every float32 there agreed on
    the project's machine: shade._code_table's note), the table's code is theirs."""
    from fsurf.shade import _code_table, png_codes

    thresholds, first = _code_table()
    assert thresholds.dtype == np.float32 and np.all(np.diff(thresholds) > 0) and thresholds[0] > 0
    bits = thresholds.view(np.int32).astype(np.int64)
    near = (bits[:, None] + np.arange(-3, 4)[None, :]).ravel()
    rng = np.random.default_rng(5)
    spread = rng.integers(0, int(np.float32(1).view(np.int32)) + 1, 1_000_000)
    values = np.concatenate([near, spread, [0, int(np.float32(1).view(np.int32))]]).astype(np.int32).view(np.float32)
    values = values[(values >= 0) & (values <= 1)]
    table = np.searchsorted(thresholds, values, side="right")
    np.testing.assert_array_equal(table, png_codes(values))
    assert np.array_equal(
        first,
        np.searchsorted(thresholds, (np.arange(first.size) << 15).astype(np.int32).view(np.float32), side="right"),
    )
    # and the compiled loop finds the same codes from `first` (opaque pixels: the value is the colour itself)
    from fsurf.shade import display_bytes

    rgba = np.ones((values.size, 4), dtype=np.float32)
    rgba[:, 0] = values
    np.testing.assert_array_equal(display_bytes(rgba[None])[0, :, 0], table)
