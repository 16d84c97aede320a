"""Empty-space skipping (fsurf.skip): the robust marcher gives the same picture with it on and
off, fewer evaluations with it on, and no surface is ever skipped, however small or thin.

By default it runs only where it pays (`skip.pays_off`: a fourier() term, or a big image); these
tests force it on for every surface, so that its safety is tested on all of them.
"""

import functools
import math

import numpy as np
import pytest
from helpers.exact import clip_to_box, near_silhouette, sphere_depth, sphere_sdf

import fsurf
from fsurf.app.sampling import sample
from fsurf.fourier import files
from fsurf.march import skip
from fsurf.render import render_scene
from fsurf.scene import scene_from_text

SIZE = 64
render = functools.partial(fsurf.render, method="robust")  # the marcher the pre-pass serves (certified shares cells)
PAYS_OFF = skip.pays_off  # the real rule, before the fixture below forces skipping everywhere


@pytest.fixture(autouse=True)
def skip_everywhere(monkeypatch):
    skip.ENTRY.load()  # compiled, so that a machine's first render (which goes without it) is not what runs
    monkeypatch.setattr(skip, "pays_off", lambda expr, rays: True)


def test_a_machines_first_render_goes_without_compiling_the_pre_pass(monkeypatch, tmp_path):
    """Compiling the pre-pass costs a first render more than it saves for elementary F; Fourier terms keep it."""
    from fsurf.app.sampling import sample_to_file

    sample_to_file("x^2 + y^2 + z^2 - 1", 12, tmp_path / "ball.npz", bounds=(-1.5, 1.5))
    fourier = f'fourier("{tmp_path / "ball.npz"}") = 0'
    assert render("sin(x) sin(y) sin(z) = -0.1", width=16, height=16).stats["skip_empty"]
    monkeypatch.setattr(skip.ENTRY, "cached", lambda: False)  # as on a machine that has not compiled it
    assert not render("sin(x) sin(y) sin(z) = -0.2", width=16, height=16).stats["skip_empty"]
    assert render(fourier, width=16, height=16, bounds=(-1.5, 1.5)).stats["skip_empty"]


@functools.cache
def on_and_off(equation: str, bounds=(-2.0, 2.0), eye=(4.0, 3.0, 5.0), size=SIZE):
    """The same render with skip_empty on and off, marched (polynomials too: no exact solver)."""
    renders = [
        render(equation, width=size, height=size, bounds=bounds, eye=eye, settings=dict(skip_empty=on, polynomial=0))
        for on in (1, 0)
    ]
    return tuple(renders)


def assert_same_picture(on, off):
    """Identical hit masks, and depths equal to the marcher's tolerance."""
    assert on.stats["skip_empty"] and not off.stats["skip_empty"]
    assert np.array_equal(on.hit, off.hit), f"{int(np.sum(on.hit != off.hit))} pixels hit/miss differently"
    tol = on.scene.march_settings().tol
    assert np.abs(on.depth[on.hit] - off.depth[off.hit]).max() <= 4 * tol


def test_eggcrate_is_unchanged_and_cheaper():
    on, off = on_and_off("sin(x) sin(y) sin(z) = -0.1", bounds=(-5.0, 5.0), eye=(12.0, 9.0, 15.0))
    assert_same_picture(on, off)
    assert on.hit.mean() > 0.3
    assert on.stats["evals_per_ray_mean"] < off.stats["evals_per_ray_mean"]
    assert 0 < on.stats["interval_evals_per_ray_mean"] < 1
    assert "interval_evals_per_ray_mean" not in off.stats


def test_sphere_matches_the_exact_answer():
    on, off = on_and_off("x^2 + y^2 + z^2 = 1")
    o, d = on.origins, on.directions
    t0, t1, inside = clip_to_box(o, d, (-2.0,) * 3, (2.0,) * 3)
    t0, t1 = np.where(inside, t0, 0.0), np.where(inside, t1, 0.0)
    exact = np.where(inside, sphere_depth(o, d, (0, 0, 0), 1.0, t0, t1), np.inf)
    both = on.hit & np.isfinite(exact)
    assert both.sum() > 0.1 * SIZE * SIZE
    assert np.abs(on.depth[both] - exact[both]).max() < 1e-6 * on.scene.size()
    differ = on.hit != np.isfinite(exact)
    if differ.any():
        sdf = functools.partial(sphere_sdf, center=(0, 0, 0), radius=1.0)
        assert near_silhouette(sdf, o[differ], d[differ], t0[differ], t1[differ], 1e-4).all()
    assert_same_picture(on, off)
    # the march from the box entry to near the sphere is what is skipped
    assert on.stats["evals_per_ray_mean"] < 0.5 * off.stats["evals_per_ray_mean"]


def test_a_small_sphere_far_from_a_big_one_is_not_skipped():
    """The coarse 32×32 blocks see a radius-0.12 sphere as a speck: the bounds still find it."""
    centre, radius = (2.2, 2.0, 1.5), 0.12
    small = f"((x - {centre[0]})^2 + (y - {centre[1]})^2 + (z - {centre[2]})^2 - {radius**2})"
    on, off = on_and_off(f"(x^2 + y^2 + z^2 - 0.25) {small} = 0", bounds=(-3.0, 3.0), eye=(9.0, 7.0, 11.0), size=96)
    o, d = on.origins, on.directions
    t0, t1, inside = clip_to_box(o, d, (-3.0,) * 3, (3.0,) * 3)
    t0, t1 = np.where(inside, t0, 0.0), np.where(inside, t1, 0.0)
    exact_small = np.where(inside, sphere_depth(o, d, centre, radius, t0, t1), np.inf)
    big = np.where(inside, sphere_depth(o, d, (0, 0, 0), 0.5, t0, t1), np.inf)
    seen = np.isfinite(exact_small) & (exact_small < big)
    seen[seen] = ~near_silhouette(lambda p: sphere_sdf(p, centre, radius), o[seen], d[seen], t0[seen], t1[seen], 1e-3)
    assert seen.sum() >= 4  # the small sphere covers a few pixels
    assert on.hit[seen].all()
    assert np.abs(on.depth[seen] - exact_small[seen]).max() < 1e-6 * on.scene.size()
    assert_same_picture(on, off)


def test_a_thin_shell_is_not_skipped():
    on, off = on_and_off("abs(x^2 + y^2 + z^2 - 1) = 0.001", bounds=(-1.5, 1.5), eye=(2.5, 1.5, 3.0))
    assert on.hit.mean() > 0.2
    assert_same_picture(on, off)


@pytest.mark.parametrize(
    "equation",
    ["sqrt(1 - x^2 - y^2) = z", "log(x^2 + y^2 + z^2) = 0", "sqrt(x) + sqrt(y) + sqrt(z) = 2"],
)
def test_functions_undefined_in_places(equation):
    on, off = on_and_off(equation)
    assert on.hit.mean() > 0.05
    assert_same_picture(on, off)


def test_fourier_terms(tmp_path):
    data, box = sample("x^2 + y^2 + z^2 - 1", 16, bounds=(-1.5, 1.5))
    path = tmp_path / "ball.npz"
    files.save(path, data, box, False)
    on, off = on_and_off(f'fourier("{path}") = 0', bounds=(-1.5, 1.5), eye=(3.0, 2.0, 4.0))
    assert on.hit.mean() > 0.1
    assert_same_picture(on, off)
    assert on.stats["evals_per_ray_mean"] < off.stats["evals_per_ray_mean"]


def test_starts_and_ends_never_cut_into_the_surface():
    """Every ray's [start, end] holds both of its crossings of a sphere, and rays that miss
    the sphere by a wide margin are left with nothing to march."""
    r = on_and_off("x^2 + y^2 + z^2 = 1")[0]
    interval = skip.interval_kernel(r.scene, r.kernel.expr, r.kernel.parameters)
    params = r.kernel.parameter_array(r.scene.env.parameters)
    settings = r.scene.march_settings()
    starts, ends, evals = skip.tile_span(interval, params, r.origins, r.directions, r.scene.bounds, settings)
    o, d = r.origins, r.directions
    b = np.einsum("...i,...i", o, d)
    disc = b**2 - (np.einsum("...i,...i", o, o) - 1.0)
    hits = disc >= 0
    near, far = -b[hits] - np.sqrt(disc[hits]), -b[hits] + np.sqrt(disc[hits])
    assert (starts[hits] <= near).all() and (ends[hits] >= far).all()
    wide = disc < -0.5  # rays passing well clear of the sphere
    assert np.isinf(starts[wide]).mean() > 0.5
    assert (evals > 0).all() and evals.mean() < 1.0


def test_only_the_robust_marcher_skips_and_the_switch_turns_it_off():
    eggcrate = "sin(x) sin(y) sin(z) = -0.1"
    for method in ("newton", "monotone"):
        r = render(eggcrate, width=16, height=16, method=method)
        assert not r.stats["skip_empty"]
    r = render(eggcrate + "; set skip_empty=0", width=16, height=16)
    assert not r.stats["skip_empty"] and "interval_evals_per_ray_mean" not in r.stats
    assert render(eggcrate, width=16, height=16).stats["skip_empty"]


def test_unbounded_scene():
    on, off = on_and_off("sin(x) sin(y) sin(z) = -0.1", bounds=None, eye=(12.0, 9.0, 15.0))
    assert on.hit.mean() > 0.9
    assert_same_picture(on, off)
    assert math.isfinite(on.stats["interval_evals_per_ray_mean"])


@pytest.mark.parametrize("aa", [1, 2])
def test_a_tile_is_the_whole_image_pixel_for_pixel(aa):
    """Blocks follow the whole image's grid, so a window's partial blocks skip what the whole one does."""
    scene = scene_from_text(f"sin(x) sin(y) sin(z) = -0.1\nsize 80x56\naa {aa}\nmethod robust")
    whole = render_scene(scene)
    assert whole.stats["skip_empty"]
    x0, y0, x1, y1 = window = (13, 7, 50, 41)
    tile = render_scene(scene, window=window)
    assert np.array_equal(tile.depth, whole.depth[y0:y1, x0:x1])
    assert np.array_equal(tile.rgba, whole.rgba[y0:y1, x0:x1])


def test_by_default_it_runs_only_where_it_pays(monkeypatch, tmp_path):
    monkeypatch.setattr(skip, "pays_off", PAYS_OFF)
    eggcrate = render("sin(x) sin(y) sin(z) = -0.1", width=16, height=16)
    assert not eggcrate.stats["skip_empty"]
    assert PAYS_OFF(eggcrate.kernel.expr, 256 * 256) and not PAYS_OFF(eggcrate.kernel.expr, 128 * 128)
    data, box = sample("x^2 + y^2 + z^2 - 1", 8, bounds=(-1.5, 1.5))
    files.save(tmp_path / "ball.npz", data, box, False)
    r = render(f'fourier("{tmp_path / "ball.npz"}") - 0.1 x = 0', width=16, height=16, bounds=(-1.5, 1.5))
    assert r.stats["skip_empty"] and r.stats["interval_evals_per_ray_mean"] > 0
