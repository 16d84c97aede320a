"""Adaptive supersampling and outputs on demand: what a user sees stays what full work would give.

Adaptive AA marches every pixel's centre, then N×N sub-pixel rays only where
hit, side, normal or depth changes between neighbours; the image must match
full supersampling (`set adaptive_aa=0`) within the golden tests' thresholds.
Positions are computed when first read; they must be the hit points all the same.
"""

import subprocess
import sys

import numpy as np
import pytest

import fsurf
from fsurf import image
from fsurf.march.frustum import UNPROVEN
from fsurf.render import render_scene
from fsurf.scene import scene_from_text

FAIL_THRESHOLD, ALLOWED = 0.02, 0.002  # tests/test_golden.py's threshold and its strictest share
SPHERE = dict(source="x^2 + y^2 + z^2 = 1", bounds=(-2, 2), eye=(4, 3, 5), fov=35)
EGGCRATE = dict(source="sin(x) sin(y) sin(z) = -0.1", bounds=(-5, 5), eye=(12, 9, 15))


def _render(scene, size, **options):
    return fsurf.render(**scene, width=size, height=size, **options)


@pytest.mark.parametrize("aa", [2, 3])
@pytest.mark.parametrize("scene", [SPHERE, EGGCRATE], ids=["sphere", "eggcrate"])
def test_adaptive_matches_full_supersampling(scene, aa):
    full = _render(scene, 80, aa=aa, settings={"adaptive_aa": 0})
    adaptive = _render(scene, 80, aa=aa)
    result = image.compare(adaptive.rgba, full.rgba, failthresh=FAIL_THRESHOLD)
    assert result.fail_fraction <= ALLOWED, result.summary()
    assert full.stats["supersampled_fraction"] == 1.0
    assert adaptive.stats["rays"] < full.stats["rays"]
    # the centre pass gives depth, normal and position, as before
    assert np.array_equal(adaptive.depth, full.depth)
    assert np.array_equal(adaptive.normal, full.normal, equal_nan=True)


def test_only_edges_are_supersampled_on_a_centred_sphere():
    r = _render(SPHERE, 64, aa=3)
    share = r.stats["supersampled_fraction"]
    assert 0 < share < 0.5
    pixels = r.depth.size
    assert r.stats["rays"] == pixels + round(share * pixels) * 8  # the centre is one of the 3×3 samples
    # the silhouette is supersampled: its pixels are partly covered
    alpha = r.rgba[..., 3]
    assert ((alpha > 0.05) & (alpha < 0.95)).sum() > 20


def test_supersampled_edges_are_smooth():
    plain, smooth = _render(SPHERE, 64), _render(SPHERE, 64, aa=4)
    alpha = smooth.rgba[..., 3]
    assert set(np.unique(plain.rgba[..., 3])) <= {0.0, 1.0}
    assert len(np.unique(alpha)) > 10


def test_aa_1_marches_one_ray_per_pixel_either_way():
    on, off = _render(EGGCRATE, 48), _render(EGGCRATE, 48, settings={"adaptive_aa": 0})
    assert np.array_equal(on.rgba, off.rgba)
    assert on.stats["rays"] == off.stats["rays"] == 48 * 48
    assert on.stats["supersampled_fraction"] == 0.0


def test_a_tile_chooses_as_the_whole_image_does():
    scene = scene_from_text("x^2 + y^2 + z^2 = 1\nbounds -2:2\neye 4, 3, 5\nfov 35\naa 2\nsize 64x48")
    whole = render_scene(scene)
    window = (20, 10, 45, 30)
    tile = render_scene(scene, window=window)
    x0, y0, x1, y1 = window
    assert np.array_equal(tile.rgba, whole.rgba[y0:y1, x0:x1])
    assert np.array_equal(tile.depth, whole.depth[y0:y1, x0:x1])


def test_progress_rises_to_one():
    seen = []
    fsurf.render(**EGGCRATE, width=40, height=40, aa=3, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0)


def test_positions_are_the_hit_points():
    r = _render(SPHERE, 48)
    hit = r.hit
    expected = r.origins + r.depth[..., None] * r.directions
    assert np.array_equal(r.position[hit], expected[hit])
    assert np.isnan(r.position[~hit]).all() and np.isnan(r.normal[~hit]).all()
    assert np.allclose(np.linalg.norm(r.position[hit], axis=-1), 1, atol=1e-9)
    assert np.allclose(np.linalg.norm(r.normal[hit], axis=-1), 1)
    assert np.allclose(r.normal[hit], r.position[hit], atol=1e-6)  # a unit sphere's normal is its point
    assert np.isinf(r.depth[~hit]).all() and (r.rgba[~hit] == 0).all()


def test_exr_still_has_every_channel(tmp_path):
    r = _render(SPHERE, 32)
    r.save(tmp_path / "s.exr")
    got = image.read(tmp_path / "s.exr")
    assert got.channels == ["R", "G", "B", "A", "Z", "evals", "unproven", "N.x", "N.y", "N.z", "P.x", "P.y", "P.z"]
    p = got.pixels[..., 10:13]
    assert np.allclose(p[r.hit], r.position[r.hit], atol=1e-6)
    assert np.allclose(got.pixels[..., 7:10][r.hit], r.normal[r.hit], atol=1e-6)
    assert (got.pixels[..., 5] == r.evals).all()
    assert (got.pixels[..., 6] == (r.proof == UNPROVEN)).all()


def test_stats_print_the_share_supersampled(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "fsurf", "render", SPHERE["source"], "--bounds", "-2:2", "--eye", "4,3,5"]
        + ["--size", "48x48", "--aa", "2", "-o", str(tmp_path / "s.png"), "--stats"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    line = next(line for line in done.stdout.splitlines() if line.startswith("supersampled (2x2): "))
    assert 0 < float(line.split(": ")[1].split("%")[0]) < 50


def test_a_render_shows_itself_in_a_notebook(tmp_path):
    """Jupyter calls _repr_png_ on the last value of a cell: the PNG of the image, as save writes it."""
    r = fsurf.render("x^2 + y^2 + z^2 = 1", width=24, height=16, bounds=(-2, 2))
    png = r._repr_png_()
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    (tmp_path / "shown.png").write_bytes(png)
    r.save(tmp_path / "saved.png")
    np.testing.assert_array_equal(image.read(tmp_path / "shown.png").pixels, image.read(tmp_path / "saved.png").pixels)


def test_a_machines_first_render_compiles_the_certified_marcher_aside(monkeypatch):
    """With the shader not compiled yet (a machine's first render), a certified render starts the marcher's
    compile in a process of its own (fsurf.jitcache.Entry.compile_aside) before compiling the kernels; a robust
    render, or a certified one on a machine that has compiled before, does not."""
    from fsurf import jitcache, shade
    from fsurf.lang.parse import parse
    from fsurf.march import frustum
    from fsurf.scene import Scene

    asked = []
    monkeypatch.setattr(jitcache, "announce", None)
    monkeypatch.setattr(frustum.ENTRY, "compile_aside", lambda: asked.append("aside") or False)

    def render(method: str) -> None:
        scene = Scene().apply(parse("sin(x) sin(y) sin(z) = -0.1")[0][0])  # parsed outside the meaning cache: no plan
        fsurf.render(scene, width=16, height=16, method=method)

    render("certified")
    assert asked == []  # the shader is compiled here: not a first render
    monkeypatch.setattr(shade.ENTRY, "cached", lambda: False)
    render("robust")
    render("certified")
    assert asked == ["aside"]


def test_openmp_workers_sleep_between_parallel_loops_unless_told_otherwise():
    """The certified marcher's own threads share the cores with numba's OpenMP workers, which spin after
    each parallel loop unless OMP_WAIT_POLICY is PASSIVE: importing fsurf sets it (before numba loads
    libgomp), and leaves a user's own setting alone."""
    import os

    code = "import os, fsurf; print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    for preset, expected in ((None, "PASSIVE"), ("ACTIVE", "ACTIVE")):
        run_env = env if preset is None else {**env, "OMP_WAIT_POLICY": preset}
        out = subprocess.run([sys.executable, "-c", code], env=run_env, capture_output=True, text=True, check=True)
        assert out.stdout.strip() == expected
