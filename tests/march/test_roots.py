"""The polynomial path: polynomial surfaces solved exactly along each ray, checked against exact answers.

Depths must match tests/helpers/exact.py's closed forms to 1e-9 of the scene size,
from outside the box, from inside it and from inside the surface (the
shared suite, tests/march/test_conformance.py, checks the shapes and views
every method is held to); the path must be chosen for polynomials (and say so in the stats) and not for
anything else; and wherever the polynomial cannot be trusted (its degree, its
conditioning, a flat root) the robust marcher takes over, counted in stats.
"""

import numpy as np
import pytest
import sympy
from helpers.exact import (
    clip_to_box,
    ellipsoid_depth,
    ellipsoid_sdf_bound,
    sphere_depth,
    sphere_sdf,
    torus_depth,
    torus_sdf,
)

import fsurf
from fsurf.kernels import polynomial
from fsurf.kernels import surface as kernel
from fsurf.march import roots
from fsurf.march.rays import MarchSettings
from fsurf.scene import scene_from_text
from fsurf.symbols import COORDINATES

SIZE = 64
BOX = (-2.0, 2.0)
SCENE = np.sqrt(3) * (BOX[1] - BOX[0])
R_MAJOR, R_MINOR = 1.0, 0.35

SHAPES = {
    "sphere": ("x^2 + y^2 + z^2 = 1", lambda o, d, t0, t1: sphere_depth(o, d, (0, 0, 0), 1.0, t0, t1)),
    "ellipsoid": (
        "x^2/4 + y^2 + 4 z^2 = 1",
        lambda o, d, t0, t1: ellipsoid_depth(o, d, (0, 0, 0), (2.0, 1.0, 0.5), t0, t1),
    ),
    "torus": (
        f"(x^2 + y^2 + z^2 + {R_MAJOR**2 - R_MINOR**2:.6f})^2 = {4 * R_MAJOR**2:g} (x^2 + y^2)",
        lambda o, d, t0, t1: torus_depth(o, d, R_MAJOR, R_MINOR, t0, t1),
    ),
}
SDFS = {
    "sphere": lambda p: sphere_sdf(p, (0, 0, 0), 1.0),
    "ellipsoid": lambda p: ellipsoid_sdf_bound(p, (0, 0, 0), (2.0, 1.0, 0.5)),
    "torus": lambda p: torus_sdf(p, R_MAJOR, R_MINOR),
}
VIEWS = {
    "front": dict(eye=(0.0, 0.0, 6.0), fov=40),
    "oblique": dict(eye=(4.0, 3.0, 5.0), fov=35, up=(0, 0, 1)),
    "inside-box": dict(eye=(1.2, 1.7, 1.5), fov=80),
}


def exact_depth(shape, r, box=BOX):
    o, d = r.origins, r.directions
    t0, t1, inside = clip_to_box(o, d, (box[0],) * 3, (box[1],) * 3)
    t0, t1 = np.where(inside, t0, 0.0), np.where(inside, t1, 0.0)
    return np.where(inside, SHAPES[shape][1](o, d, t0, t1), np.inf), t0, t1


def test_degrees_and_the_polynomial_switch_in_stats():
    sphere = "x^2 + y^2 + z^2 = 1"
    on = fsurf.render(sphere, width=32, height=32, bounds=BOX, eye=(0, 0, 6))
    off = fsurf.render(sphere, width=32, height=32, bounds=BOX, eye=(0, 0, 6), settings={"polynomial": 0})
    assert on.stats["solver"] == "polynomial (degree 2)"
    assert on.stats["polynomial_fallback_fraction"] == 0.0
    assert off.stats["solver"] == "marching (set polynomial=0)"
    assert "polynomial_fallback_fraction" not in off.stats
    assert (on.hit == off.hit).all()
    assert np.abs(on.depth[on.hit] - off.depth[on.hit]).max() < 1e-8 * SCENE
    newton = fsurf.render(sphere, width=16, height=16, bounds=BOX, eye=(0, 0, 6), method="newton")
    assert newton.stats["solver"] == "newton marching"
    torus = fsurf.render(SHAPES["torus"][0], width=16, height=16, bounds=BOX)
    assert torus.stats["solver"] == "polynomial (degree 4)"


@pytest.mark.parametrize(
    "equation",
    ["sin(x) + y^2 + z^2 = 0.5", "abs(x) + abs(y) + abs(z) = 1", "sqrt(x^2 + y^2) = 1 - z^2", "x^2 + y^2 = 1/z"],
)
def test_non_polynomials_are_marched(equation):
    r = fsurf.render(equation, width=16, height=16, bounds=BOX, eye=(0, 0, 6))
    assert r.stats["solver"] == "marching (F is not a polynomial in x, y, z)"
    assert r.hit.any()


def test_fourier_terms_are_marched(tmp_path):
    np.save(tmp_path / "blob.npy", np.random.default_rng(1).normal(size=(4, 4, 4)))
    path = (tmp_path / "blob.npy").as_posix()
    expr = scene_from_text(f'fourier("{path}") = x^2').equation.expr  # planned, not rendered: no compile
    plan = polynomial.plan(expr, (), "", method="robust", enabled=True)
    assert plan.surface is None and plan.reason == "marching (F is not a polynomial in x, y, z)"


def test_a_parameter_changes_the_sphere_without_recompiling():
    text = "r := {}; x^2 + y^2 + z^2 = r^2"
    fsurf.render(text.format(1.0), width=8, height=8, bounds=BOX)  # compiles (or loads) once
    compiled = kernel.compile_count
    for radius in (1.5, 0.7):
        r = fsurf.render(text.format(radius), width=SIZE, height=SIZE, bounds=BOX, eye=(3, 2, 4))
        assert r.stats["solver"] == "polynomial (degree 2)"
        o, d = r.origins, r.directions
        t0, t1, inside = clip_to_box(o, d, (BOX[0],) * 3, (BOX[1],) * 3)
        exact = np.where(inside, sphere_depth(o, d, (0, 0, 0), radius, np.where(inside, t0, 0), t1), np.inf)
        both = r.hit & np.isfinite(exact)
        assert both.sum() > 100
        assert np.abs(r.depth[both] - exact[both]).max() < 1e-9 * SCENE
    assert kernel.compile_count == compiled


def test_unbounded_and_an_eye_inside_the_surface():
    r = fsurf.render("x^2 + y^2 + z^2 = 4", width=32, height=32, bounds=None, eye=(0, 0, 1), look_at=(0, 0, 0))
    assert r.stats["solver"] == "polynomial (degree 2)"
    assert r.hit.all()  # from inside a sphere of radius 2 every ray hits it
    assert np.abs(np.linalg.norm(r.position, axis=-1) - 2).max() < 1e-9 * 4


def solve(equation, origins, directions, bounds=(BOX,) * 3):
    """polynomial.march on hand-made rays, the same way a render calls it."""
    expr = fsurf.render(equation, width=1, height=1, bounds=BOX).kernel.expr
    surface = kernel.compile_surface(expr, (), equation).surface
    plan = polynomial.plan(expr, (), equation, method="robust", enabled=True)
    settings = MarchSettings(min_step=1e-5 * SCENE, max_step=SCENE / 50, tol=1e-9 * SCENE, max_steps=10_000,
                             max_distance=10 * SCENE)  # fmt: skip
    o = np.broadcast_to(np.asarray(origins, dtype=float), np.shape(directions))
    return roots.march(plan.surface, surface, np.zeros(1), o, np.asarray(directions, dtype=float), bounds, settings)


def test_grazing_rays_segment_ends_and_degenerate_rays():
    # rays along z at distance h from the unit sphere's centre: a hit exactly when h <= 1
    h = np.array([0.0, 0.5, 0.999, 1 - 1e-7, 1 + 1e-7, 1.001, 1.5])
    o = np.stack([h, np.zeros_like(h), np.full_like(h, 5.0)], axis=-1)
    d = np.broadcast_to([0.0, 0.0, -1.0], o.shape)
    t = solve("x^2 + y^2 + z^2 = 1", o, d).t
    exact = sphere_depth(o, d, (0, 0, 0), 1.0)
    assert np.isfinite(t[h < 1]).all() and not np.isfinite(t[h > 1]).any()
    assert np.abs(t[h < 1] - exact[h < 1]).max() < 1e-6  # a graze's root is only as sharp as sqrt(rounding)
    assert np.abs(t[h <= 0.999] - exact[h <= 0.999]).max() < 1e-9 * SCENE
    # the surface meets the box's faces: the plane z = 2 is hit exactly where the ray enters
    t = solve("z = 2", [[0.3, 0.2, 5.0], [0.3, 0.2, 1.0]], [[0, 0, -1.0], [0, 0, 1.0]]).t
    assert np.allclose(t, [3.0, 1.0], atol=1e-9 * SCENE)
    # a zero direction, a NaN direction, a ray touching only the box's edge: no hit, no crash
    o = [[0.0, 0.0, 5.0], [0.0, 0.0, 5.0], [2.0, -5.0, 2.0]]
    d = [[0.0, 0.0, 0.0], [np.nan, 0.0, -1.0], [0.0, 1.0, 0.0]]
    assert not np.isfinite(solve("x^2 + y^2 + z^2 = 1", o, d).t).any()


def test_double_roots_and_flat_roots_are_still_found():
    """(q)^2 touches zero on the sphere without changing sign; q^3 is flat at it: both are the unit sphere."""
    for equation in ("(x^2 + y^2 + z^2 - 1)^2 = 0", "(x^2 + y^2 + z^2 - 1)^3 = 0"):
        r = fsurf.render(equation, width=32, height=32, bounds=BOX, eye=(0, 0, 6))
        assert r.stats["solver"].startswith("polynomial")
        exact, *_ = exact_depth("sphere", r)
        inner = np.isfinite(exact) & (np.linalg.norm(r.directions[..., :2], axis=-1) < 0.13)  # away from the rim
        assert r.hit[inner].all()
        assert np.abs(r.depth[inner] - exact[inner]).max() < 1e-5 * SCENE


def test_ill_conditioned_rays_fall_back_to_marching():
    # (x - 3)^10 expanded: coefficients up to 1e7 cancel to 1e-10 near x = 3; the marcher takes such rays
    box = ((2.5, 3.5), (-1, 1), (-1, 1))
    r = fsurf.render("(x - 3)^10 = 1e-10", width=16, height=16, bounds=box, eye=(3.2, 0.5, 6), look_at=(3, 0, 0))
    assert r.stats["solver"] == "polynomial (degree 10)"
    assert r.stats["polynomial_fallback_rays"] > 0
    near = np.abs(np.abs(r.position[r.hit][:, 0] - 3) - 0.1)  # the roots: x = 3 ± 1e-1
    assert r.hit.any() and near.max() < 1e-6


def test_a_fallen_back_ray_that_runs_out_of_steps_is_counted():
    """Under method robust the rays the polynomial hands to the marcher keep the marcher's exhausted
    flag: with max_steps=5 their hits are lost, and each lost one is counted in exhausted_fraction.
    (Under the certified default they go to the never-miss path, which counts them unproven.)"""
    box = ((2.5, 3.5), (-1, 1), (-1, 1))
    view = dict(width=16, height=16, bounds=box, eye=(3.2, 0.5, 6), look_at=(3, 0, 0), method="robust")
    roomy = fsurf.render("(x - 3)^10 = 1e-10", **view)
    r = fsurf.render("(x - 3)^10 = 1e-10", **view, settings={"max_steps": 5})
    assert r.stats["polynomial_fallback_rays"] > 0 and roomy.stats["exhausted_fraction"] == 0.0
    lost = int((roomy.hit & ~r.hit).sum())
    assert 0 < lost <= round(r.stats["exhausted_fraction"] * r.hit.size)


def test_high_degree_falls_back_with_the_reason():
    r = fsurf.render("(x^2 + y^2 + z^2)^7 = 1", width=16, height=16, bounds=BOX, eye=(0, 0, 6))
    assert r.stats["solver"] == f"marching (degree 14 is above {polynomial.MAX_DEGREE})"
    assert r.hit.any()
    # degree 10, but 286 monomials: too long an expansion to be worth compiling
    r = fsurf.render("(x + y + z + 1)^10 = 2", width=8, height=8, bounds=BOX)
    assert r.stats["solver"] == "marching (286 monomials: 7833 operations a ray, above 4000)"
    # terms that cancel: the degree is what is left, not what was written
    r = fsurf.render("(x^2 + y^2 + z^2)^7 - (x^2 + y^2 + z^2)^7 + x^2 + y^2 + z^2 = 1", width=8, height=8, bounds=BOX)
    assert r.stats["solver"] == "polynomial (degree 2)"


def test_barth_sextic_matches_the_robust_marcher():
    barth = (
        "phi := (1 + sqrt(5)) / 2; 4 (phi^2 x^2 - y^2) (phi^2 y^2 - z^2) (phi^2 z^2 - x^2)"
        " - (1 + 2 phi) (x^2 + y^2 + z^2 - 1)^2 = 0"
    )
    view = dict(width=96, height=96, bounds=(-1.8, 1.8), eye=(4.5, 3.5, 5.5), fov=38)
    fast = fsurf.render(barth, **view)
    marched = fsurf.render(barth, **view, settings={"polynomial": 0})
    assert fast.stats["solver"] == "polynomial (degree 6)"
    assert (fast.hit == marched.hit).mean() >= 0.999
    both = fast.hit & marched.hit
    assert np.median(np.abs(fast.depth[both] - marched.depth[both])) < 1e-8
    assert fast.stats["evals_per_ray_mean"] < marched.stats["evals_per_ray_mean"]


def test_generated_source_reads_like_the_surface_kernel():
    x, y, z = COORDINATES
    f = x**2 + y**2 + z**2 - 1
    source, operations = polynomial.generate_source(
        f, sorted(sympy.Poly(f, x, y, z).terms()), (), "x^2 + y^2 + z^2 = 1"
    )
    assert "# equation:   x^2 + y^2 + z^2 = 1" in source
    assert "def along_ray(bx, by, bz, dx, dy, dz, p, c):" in source
    assert "    x2_1 = bx * dx + dx * bx" in source
    assert "    c[2] = " in source and "c[3]" not in source
    assert operations > 0


def test_progress_reaches_the_end():
    seen = []
    fsurf.render("x^2 + y^2 + z^2 = 1", width=16, height=16, bounds=BOX, progress=seen.append)
    assert seen and seen == sorted(seen) and seen[-1] == pytest.approx(1.0)
