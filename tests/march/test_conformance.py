"""One surface suite run against every marcher, as Fidget runs one suite on each evaluator.

The methods that claim the exact first hit (METHODS: the polynomial path
with the default's never-miss fallback, robust and certified marching with
`set polynomial=0`) are held to the README's claims on every
case here — quadrics and a torus in closed form from three views, thin
shells, thin tori and the double root, singular equations (domain edges,
poles, branch cuts, even-multiplicity roots, overflow), unbounded scenes and
an eye inside the surface, spheres from 1e-4 to 1e4 and far from the origin,
the eggcrate against a dense reference march:

- depth: rays the polynomial solves to POLYNOMIAL_CLAIM of the scene size
  (the README's 1e-13), marched rays to MARCHED_CLAIM × tol; a certified
  touch (a root without a sign change) to TOUCH_CLAIM × tol;
- hit or miss: the exact answer's, except for rays passing within
  SILHOUETTE of the scene size of a silhouette (there, either answer is as
  right as a sampled image can be): no thin feature and no double root is
  missed;
- a tile or window of any size and place is the whole image's pixels, bit
  for bit (for monotone and newton too).

The paper's two faithful marchers are held to what they claim: monotone's
hits lie behind the surface by at most min_step, and it finds no double
root (it needs a sign change); newton's hits are on the surface, at the
first hit or beyond it.
"""

import math

import numpy as np
import pytest
from helpers.cases import THIN, wrong_hits
from helpers.exact import (
    clip_to_box,
    dense_reference_depth,
    eggcrate,
    ellipsoid_depth,
    ellipsoid_sdf_bound,
    sphere_depth,
    sphere_sdf,
    torus_depth,
    torus_sdf,
)

import fsurf
from fsurf.app.tiles import windows
from fsurf.march import skip
from fsurf.render import render_scene
from fsurf.scene import scene_from_text

# each method that claims the exact first hit, as render() keywords
METHODS = {
    "polynomial": dict(method="certified"),  # the default: the exact solver, its fallback rays marched certified
    "robust": dict(method="robust", settings={"polynomial": 0}),
    "certified": dict(method="certified", settings={"polynomial": 0}),  # the never-miss marcher itself
}
MARCHED = ("robust", "certified")  # for surfaces that are not polynomials the polynomial path is certified marching
POLYNOMIAL_CLAIM = 1e-13  # × the scene size: the README's "exact to rounding (1e-13 of the scene size)"
MARCHED_CLAIM = 2.0  # × tol: a bracket refined to tol
# × tol: certified calls a root without a sign change a touch where |F| ≤ 4·tol·|∇F·d| within a segment
# shorter than tol; at a double root F ≈ A·δ², so that is δ ≤ 8·tol, plus the segment
TOUCH_CLAIM = 9.0
SILHOUETTE = 1e-6  # × the scene size: rays passing this close to a silhouette may hit or miss

SIZE = 128
BOX = (-2.0, 2.0)
R_MAJOR, R_MINOR = 1.0, 0.35

SHAPES = {
    "sphere": (
        "x^2 + y^2 + z^2 = 1",
        lambda o, d, t0, t1: sphere_depth(o, d, (0, 0, 0), 1.0, t0, t1),
        lambda p: sphere_sdf(p, (0, 0, 0), 1.0),
    ),
    "ellipsoid": (
        "x^2/4 + y^2 + 4 z^2 = 1",
        lambda o, d, t0, t1: ellipsoid_depth(o, d, (0, 0, 0), (2.0, 1.0, 0.5), t0, t1),
        lambda p: ellipsoid_sdf_bound(p, (0, 0, 0), (2.0, 1.0, 0.5)),
    ),
    "torus": (
        f"(x^2 + y^2 + z^2 + {R_MAJOR**2 - R_MINOR**2:.6f})^2 = {4 * R_MAJOR**2:g} (x^2 + y^2)",
        lambda o, d, t0, t1: torus_depth(o, d, R_MAJOR, R_MINOR, t0, t1),
        lambda p: torus_sdf(p, R_MAJOR, R_MINOR),
    ),
}
VIEWS = {
    "front": dict(eye=(0.0, 0.0, 6.0), fov=40),
    "oblique": dict(eye=(4.0, 3.0, 5.0), fov=35, up=(0, 0, 1)),
    "inside-box": dict(eye=(1.2, 1.7, 1.5), fov=80),
}


def depth_claim(method: str, r, touch: bool = False) -> float:
    """The largest depth error `method` claims on this render, in world units."""
    tol = r.scene.march_settings().tol
    if method == "polynomial" and r.stats.get("polynomial_fallback_fraction") == 0.0:
        return POLYNOMIAL_CLAIM * r.scene.size()  # no ray was handed to the marcher
    if method in ("certified", "polynomial") and touch:  # (the polynomial's fallback rays are marched certified)
        return TOUCH_CLAIM * tol
    return MARCHED_CLAIM * tol


def check_against_exact(method, r, exact, sdf, t0, t1, touch=False):
    """Hit where the exact answer hits (away from silhouettes), at the claimed depth."""
    o, d = r.origins, r.directions
    missed, extra = wrong_hits(r.hit, exact, sdf, o, d, t0, t1, SILHOUETTE * r.scene.size())
    assert (missed, extra) == (0, 0), f"{missed} exact hits missed, {extra} hits where there is none"
    both = r.hit & np.isfinite(exact)
    assert both.any()
    error = np.abs(r.depth[both] - exact[both]).max()
    claim = depth_claim(method, r, touch)
    assert error <= claim, f"depth error {error:.3g} above the claimed {claim:.3g}"
    assert np.isfinite(r.rgba).all()
    assert r.stats.get("exhausted_fraction", 0.0) == 0.0  # nothing ran out of steps


def in_box(r, box):
    t0, t1, inside = clip_to_box(r.origins, r.directions, (box[0],) * 3, (box[1],) * 3)
    return np.where(inside, t0, 0.0), np.where(inside, t1, 0.0), inside


# --- exact shapes ------------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("shape", SHAPES)
def test_every_method_matches_the_exact_first_hit(shape, view, method):
    equation, depth_of, sdf = SHAPES[shape]
    r = fsurf.render(equation, width=SIZE, height=SIZE, bounds=BOX, look_at=(0, 0, 0), **VIEWS[view], **METHODS[method])
    assert r.stats["solver"].startswith("polynomial") == (method == "polynomial")
    if method == "polynomial":
        assert r.stats["polynomial_fallback_fraction"] == 0.0  # every ray solved: the 1e-13 claim applies
    t0, t1, inside = in_box(r, BOX)
    exact = np.where(inside, depth_of(r.origins, r.directions, t0, t1), np.inf)
    assert (r.hit & np.isfinite(exact)).sum() > 0.05 * SIZE * SIZE
    check_against_exact(method, r, exact, sdf, t0, t1)
    # normals are unit and point along the gradient
    assert np.allclose(np.linalg.norm(r.normal[r.hit], axis=-1), 1)
    assert np.isnan(r.normal[~r.hit]).all() and np.isnan(r.position[~r.hit]).all()


# --- thin features and the double root ----------------------------------------------------------


def polynomial_cases(names):
    return [(case, method) for case in names for method in METHODS if method != "polynomial" or case != "thin shell"]


@pytest.mark.parametrize("case, method", polynomial_cases(THIN))
def test_thin_features_and_the_double_root_are_never_missed(case, method):
    """A 0.0005-thick shell, tori of tube radius 0.02 and 0.01, the double root (x²+y²+z²−1)² = 0:
    the README's 0.00% misses, away from silhouettes."""
    c = THIN[case]
    r = fsurf.render(c.equation, width=96, height=96, bounds=c.box, eye=c.eye, **METHODS[method])
    exact, t0, t1 = c.exact(r.origins, r.directions)
    check_against_exact(method, r, exact, c.sdf, t0, t1, touch=case == "double root")


def first_lattice_crossing(o, d, spacing, t0, t1):
    """Exact first hit on the planes x, y or z = k·spacing (the zero set of sin(kx) sin(ky) sin(kz))."""
    best = np.full(o.shape[:-1], np.inf)
    for axis in range(3):
        oa, da = o[..., axis] + t0 * d[..., axis], d[..., axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(da > 0, np.floor(oa / spacing) + 1, np.ceil(oa / spacing) - 1)
            t = t0 + (k * spacing - oa) / da
        best = np.minimum(best, np.where((da != 0) & (t <= t1), t, np.inf))
    return best


@pytest.mark.parametrize("method", MARCHED)
def test_fine_oscillation_in_a_small_box(method):
    """sin(40x) sin(40y) sin(40z) = 0: three families of planes π/40 apart in a box 0.2 wide."""
    box = (-0.1, 0.1)
    r = fsurf.render(
        "sin(40x) sin(40y) sin(40z) = 0", width=96, height=96, bounds=box, eye=(0.21, 0.17, 0.26), **METHODS[method]
    )
    t0, t1, inside = in_box(r, box)
    exact = np.where(inside, first_lattice_crossing(r.origins, r.directions, math.pi / 40, t0, t1), np.inf)
    assert (r.hit == np.isfinite(exact)).all()  # no plane is grazed here: no silhouette to leave out
    assert np.abs(r.depth[r.hit] - exact[r.hit]).max() <= MARCHED_CLAIM * r.scene.march_settings().tol


# --- singular equations ------------------------------------------------------------------------

SINGULAR_VIEW = dict(width=64, height=64, bounds=BOX, eye=(4, 3, 5))
SINGULAR = [
    "sqrt(1 - x^2 - y^2) = z",  # undefined outside a cylinder
    "log(x^2 + y^2 + z^2) = 0",  # log 0 at the origin
    "1/x + 1/y + 1/z = 3",  # poles on three planes
    "tan(x) = y",  # poles every pi
    "x^2 + y^2 = z^-2",  # a pole on z = 0
    "sqrt(x) + sqrt(y) + sqrt(z) = 1.5",  # defined in one octant only
    "asin(x) + acos(y) = z",  # defined on a square prism
    "atan2(y, x) = z",  # the jump of 2π at y = 0, x < 0 is not a surface
]


def distance_to_surface(r) -> np.ndarray:
    """|F| / |∇F| at every hit: a first-order distance from the hit point to the surface."""
    p = r.kernel.parameter_array(r.scene.env.parameters)
    values = np.array([r.kernel.surface(x, y, z, p) for x, y, z in r.position[r.hit]])
    return np.abs(values[:, 0]) / np.maximum(np.linalg.norm(values[:, 1:], axis=1), 1e-300)


@pytest.mark.parametrize("method", MARCHED)
@pytest.mark.parametrize("equation", SINGULAR)
def test_singular_equations_hit_only_the_surface(equation, method):
    r = fsurf.render(equation, **SINGULAR_VIEW, **METHODS[method])
    assert r.hit.any() and np.isfinite(r.rgba).all()
    # every hit is on the surface: a pole's sign change or a jump is never taken for a root
    assert distance_to_surface(r).max() <= MARCHED_CLAIM * r.scene.march_settings().tol
    assert r.stats.get("exhausted_fraction", 0.0) == 0.0
    assert r.stats["evals_per_ray_max"] < 2000  # nothing came near the step cap


@pytest.mark.parametrize("method", MARCHED)
@pytest.mark.parametrize("equation", ["1/(x^2 + y^2 + z^2 - 1) = 0", "1/x = 0", "atan2(y, x) = 10"])
def test_equations_with_no_roots_show_nothing(equation, method):
    r = fsurf.render(equation, **SINGULAR_VIEW, **METHODS[method])
    assert not r.hit.any()


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    "equation, exact",
    [
        ("(x^2 + y^2 + z^2 - 1)^4 = 0", "sphere"),  # a root of multiplicity 4: no sign change, and flat
        ("(z - 0.5)^2 = 0", "plane"),  # a plane touched from one side
    ],
)
def test_even_multiplicity_roots_are_found(equation, exact, method):
    r = fsurf.render(equation, **SINGULAR_VIEW, **METHODS[method])
    assert r.stats["solver"].startswith("polynomial") == (method == "polynomial")
    t0, t1, inside = in_box(r, BOX)
    o, d = r.origins, r.directions
    if exact == "sphere":
        depth, sdf = sphere_depth(o, d, (0, 0, 0), 1.0, t0, t1), lambda p: sphere_sdf(p, (0, 0, 0), 1.0)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (0.5 - o[..., 2]) / d[..., 2]
        depth, sdf = np.where((t >= t0) & (t <= t1), t, np.inf), lambda p: p[..., 2] - 0.5
    check_against_exact(method, r, np.where(inside, depth, np.inf), sdf, t0, t1, touch=True)


@pytest.mark.parametrize("method", MARCHED)
@pytest.mark.parametrize(
    "equation, plane",
    [("exp(50x) = 1", 0.0), ("x^200 = 1", 1.0), ("1e200 x - 5e199 = 0", 0.5), ("1e-200 (x - 0.25) = 0", 0.25)],
)
def test_planes_behind_overflow_and_huge_coefficients(equation, plane, method):
    r = fsurf.render(equation, width=48, height=48, bounds=BOX, eye=(5, 1, 2), look_at=(0, 0, 0), **METHODS[method])
    assert r.hit.mean() > 0.3 and np.isfinite(r.rgba).all()
    assert np.abs(r.position[r.hit][:, 0] - plane).max() <= MARCHED_CLAIM * r.scene.march_settings().tol


# --- scenes: unbounded, inside, at any scale, the eggcrate, grazing rays ------------------------


@pytest.mark.parametrize("method", METHODS)
def test_unbounded_sphere_and_a_camera_inside_the_surface(method):
    r = fsurf.render(
        "x^2 + y^2 + z^2 = 4", width=48, height=48, bounds=None, eye=(0, 0, 1), look_at=(0, 0, 0), **METHODS[method]
    )
    assert r.hit.all()  # from inside a sphere of radius 2, every ray hits it
    exact = sphere_depth(r.origins, r.directions, (0, 0, 0), 2.0)
    assert np.abs(r.depth - exact).max() <= depth_claim(method, r)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("radius", [1e-4, 1.0, 1e4])
def test_the_same_sphere_at_any_scale(radius, method):
    """The radius is a parameter, so the one kernel serves every scale."""
    text = f"r := {radius!r}; x^2 + y^2 + z^2 = r^2"
    box, eye = (-2 * radius, 2 * radius), (3 * radius, 2 * radius, 4 * radius)
    r = fsurf.render(text, width=64, height=64, bounds=box, eye=eye, **METHODS[method])
    t0, t1, inside = in_box(r, box)
    exact = np.where(inside, sphere_depth(r.origins, r.directions, (0, 0, 0), radius, t0, t1), np.inf)
    assert (r.hit & np.isfinite(exact)).sum() > 300
    check_against_exact(method, r, exact, lambda p: sphere_sdf(p, (0, 0, 0), radius), t0, t1)


@pytest.mark.parametrize("method", METHODS)
def test_far_from_the_origin(method):
    c = 1e4
    box = (c - 2, c + 2)
    r = fsurf.render(
        f"c := {c!r}; (x - c)^2 + (y - c)^2 + (z - c)^2 = 1", width=64, height=64, bounds=(box,) * 3,
        eye=(c + 3, c + 2, c + 4), look_at=(c, c, c), **METHODS[method],
    )  # fmt: skip
    if method == "polynomial":  # F's coefficients along a ray cancel 1e8 down to 1: too ill-conditioned to trust
        assert r.stats["polynomial_fallback_fraction"] == 1.0
    t0, t1, inside = in_box(r, box)
    exact = np.where(inside, sphere_depth(r.origins, r.directions, (c, c, c), 1.0, t0, t1), np.inf)
    assert (r.hit & np.isfinite(exact)).sum() > 300
    check_against_exact(method, r, exact, lambda p: sphere_sdf(p, (c, c, c), 1.0), t0, t1)


@pytest.mark.parametrize("method", MARCHED)
def test_eggcrate_matches_a_dense_reference_march(method):
    box = (-5.0, 5.0)
    r = fsurf.render(
        "sin(x) sin(y) sin(z) = -0.1", width=SIZE, height=SIZE, bounds=box, eye=(12, 9, 15), **METHODS[method]
    )
    t0, t1, inside = in_box(r, box)
    reference = dense_reference_depth(eggcrate, r.origins, r.directions, t0, t1, step=0.002)  # bisected to 1e-18
    reference = np.where(inside, reference, np.inf)
    # the reference's fixed step passes over a crossing whose chord is shorter than 0.002: allow a pixel or two
    assert (r.hit != np.isfinite(reference)).sum() <= 2
    both = r.hit & np.isfinite(reference)
    assert np.abs(r.depth[both] - reference[both]).max() <= MARCHED_CLAIM * r.scene.march_settings().tol
    for key in ("evals_per_ray_mean", "evals_per_ray_max", "compile_s", "march_s"):
        assert key in r.stats
    assert r.stats["evals_per_ray_mean"] > 0


@pytest.mark.parametrize("method", MARCHED)
def test_surface_ending_at_the_edge_of_its_domain(method):
    """z = sqrt(1 - x² - y²) is undefined outside a cylinder: the upper unit hemisphere, exactly."""
    r = fsurf.render("sqrt(1 - x^2 - y^2) = z", width=96, height=96, bounds=BOX, eye=(2.5, 1.0, 3.0), **METHODS[method])
    o, d = r.origins, r.directions
    b = np.einsum("...i,...i", o, d)
    disc = b**2 - (np.einsum("...i,...i", o, o) - 1)
    with np.errstate(invalid="ignore"):
        roots = np.stack([-b - np.sqrt(disc), -b + np.sqrt(disc)])
    z = o[..., 2] + roots * d[..., 2]
    exact = np.where(np.isfinite(roots) & (z >= 0), roots, np.inf).min(axis=0)
    both = r.hit & np.isfinite(exact)
    assert both.sum() > 500
    assert np.abs(r.depth[both] - exact[both]).max() <= MARCHED_CLAIM * r.scene.march_settings().tol
    assert (r.hit != np.isfinite(exact)).mean() < 0.002  # only rays grazing the rim
    assert r.stats["evals_per_ray_max"] < 1000  # no ray ran to the step cap in the undefined region


def isolated(mask: np.ndarray) -> int:
    """Pixels whose hit/miss differs from all four neighbours: speckle."""
    m = mask.astype(int)
    core = m[1:-1, 1:-1]
    neighbours = m[:-2, 1:-1] + m[2:, 1:-1] + m[1:-1, :-2] + m[1:-1, 2:]
    return int(((core == 1) & (neighbours == 0)).sum() + ((core == 0) & (neighbours == 4)).sum())


@pytest.mark.parametrize("method", METHODS)
def test_grazing_rays_make_no_speckle(method):
    """At 256² robust marching runs the empty-space pre-pass too (once compiled: a machine's first render
    goes without it)."""
    skip.ENTRY.load()
    r = fsurf.render(
        "x^2 + y^2 + z^2 = 1", width=256, height=256, bounds=BOX, eye=(0.3, 0.2, 3.5), fov=45, **METHODS[method]
    )
    assert r.stats["skip_empty"] == (method == "robust")
    assert isolated(r.hit) == 0


# --- tiles and windows -------------------------------------------------------------------------

BUMPY = "x^2 + y^2 + z^2 + 0.3 sin(3x) = 1"  # not a polynomial: marched
# classic Newton iterates to max_steps on every ray that misses: 300 is plenty for these pictures, and cheap
EVERY_METHOD = {
    **METHODS,
    "monotone": dict(method="monotone"),
    "newton": dict(method="newton", settings={"max_steps": 300}),
}


def scene_for(method: str, size: str, aa: int):
    options = EVERY_METHOD[method]
    text = "x^2 + y^2 + z^2 = 1" if method == "polynomial" else BUMPY
    text += f"; size {size}; bounds -2:2; eye 3, 2, 4; method {options['method']}; aa {aa}"
    for key, value in options.get("settings", {}).items():
        text += f"; set {key}={value}"
    return scene_from_text(text)


def assert_window_is_the_whole_image(scene, whole, window):
    x0, y0, x1, y1 = window
    part = render_scene(scene, window=window)
    for name in ("depth", "normal", "rgba"):
        np.testing.assert_array_equal(
            getattr(part, name), getattr(whole, name)[y0:y1, x0:x1], err_msg=f"{window} {name}"
        )


@pytest.mark.parametrize("aa", [1, 2])
@pytest.mark.parametrize("method", EVERY_METHOD)
def test_tiles_and_windows_of_any_size_are_the_whole_image(method, aa):
    """Tiles of 20 and 36 pixels (render_tiled's windows) and windows at odd places, 70×50."""
    scene = scene_for(method, "70x50", aa)
    whole = render_scene(scene)
    assert whole.hit.any() and not whole.hit.all()
    for window in [*windows(70, 50, 20), *windows(70, 50, 36), (13, 7, 70, 50), (13, 7, 33, 43), (69, 49, 70, 50)]:
        assert_window_is_the_whole_image(scene, whole, window)


def test_windows_of_a_skipped_image_are_the_whole_image():
    """From 256² robust marching bounds blocks of rays first (certified shares its tiles' cells, above): a
    window's blocks must be the whole image's."""
    skip.ENTRY.load()  # (a machine's first render goes without it)
    scene = scene_for("robust", "260x256", 1)
    whole = render_scene(scene)
    assert whole.stats["skip_empty"]
    for window in [(13, 7, 260, 256), (100, 37, 136, 73), (0, 220, 20, 256), (255, 3, 260, 40)]:
        assert_window_is_the_whole_image(scene, whole, window)


# --- the paper's faithful marchers -------------------------------------------------------------


@pytest.mark.parametrize("view", ["front", "oblique"])
@pytest.mark.parametrize("shape", ["sphere", "torus"])
def test_monotone_stops_at_most_min_step_past_the_surface(shape, view):
    """Monotone takes the first sample whose sign differs from the start's, unrefined: behind the
    surface, by less than its last step, which is min_step near the surface. From outside the
    surface it hits and misses as the exact answer does."""
    equation, depth_of, sdf = SHAPES[shape]
    r = fsurf.render(equation, width=96, height=96, bounds=BOX, look_at=(0, 0, 0), **VIEWS[view], method="monotone")
    t0, t1, inside = in_box(r, BOX)
    exact = np.where(inside, depth_of(r.origins, r.directions, t0, t1), np.inf)
    missed, extra = wrong_hits(r.hit, exact, sdf, r.origins, r.directions, t0, t1, SILHOUETTE * r.scene.size())
    assert (missed, extra) == (0, 0)
    both = r.hit & np.isfinite(exact)
    behind = r.depth[both] - exact[both]
    min_step = r.scene.march_settings().min_step
    assert behind.min() >= 0 and behind.max() <= min_step * (1 + 1e-6), (behind.min(), behind.max() / min_step)


def test_monotone_finds_no_double_root():
    c = THIN["double root"]
    r = fsurf.render(c.equation, width=64, height=64, bounds=c.box, eye=c.eye, method="monotone")
    assert not r.hit.any()  # F ≥ 0 everywhere: its sign never changes


@pytest.mark.parametrize("view", ["front", "oblique"])
@pytest.mark.parametrize("shape", ["sphere", "torus"])
def test_newton_hits_are_on_the_surface_at_or_past_the_first_hit(shape, view):
    """Classic Newton converges to some root on the ray's line, kept only inside the box: on the
    surface, never nearer than the first hit (and so never where the exact answer misses). Every ray
    that misses iterates to max_steps: 1000 keeps the test quick."""
    equation, depth_of, _ = SHAPES[shape]
    view = dict(width=64, height=64, bounds=BOX, look_at=(0, 0, 0), **VIEWS[view])
    r = fsurf.render(equation, **view, method="newton", settings={"max_steps": 1000})
    t0, t1, inside = in_box(r, BOX)
    exact = np.where(inside, depth_of(r.origins, r.directions, t0, t1), np.inf)
    tol = r.scene.march_settings().tol
    assert r.hit.sum() > 0.05 * r.hit.size
    assert not (r.hit & ~np.isfinite(exact)).any()
    assert distance_to_surface(r).max() <= MARCHED_CLAIM * tol
    assert (r.depth[r.hit] >= exact[r.hit] - MARCHED_CLAIM * tol).all()
    assert math.isfinite(r.stats["exhausted_fraction"])
