"""Each `set` setting changes what the marchers do as the README says, and an exhausted budget is never silent.

`tol` (refine to it), `min_step` and `max_step` (the clamp on every step),
`max_steps` (the budget: a ray that spends it is counted in
stats["exhausted_fraction"], never left as an unexplained miss) and
`max_distance` (the reach of an unbounded scene); and their defaults,
relative to the scene size S.
"""

import math

import numpy as np
import pytest
from helpers.cases import THIN, wrong_hits
from helpers.exact import clip_to_box, sphere_depth

import fsurf
from fsurf.scene import scene_from_text

SPHERE = "x^2 + y^2 + z^2 = 1"
VIEW = dict(width=48, height=48, bounds=(-2, 2), eye=(4, 3, 5))
S = 4 * math.sqrt(3)  # VIEW's scene size: the box diagonal
METHODS = {
    "polynomial": dict(method="robust"),
    "robust": dict(method="robust", settings={"polynomial": 0}),
    "certified": dict(method="certified", settings={"polynomial": 0}),
    "monotone": dict(method="monotone"),
    "newton": dict(method="newton", settings={"max_steps": 1000}),  # every miss iterates to max_steps
}


def render(equation, method, view=VIEW, **settings):
    options = METHODS[method]
    return fsurf.render(
        equation, **view, method=options["method"], settings={**options.get("settings", {}), **settings}
    )


def test_the_defaults_are_relative_to_the_scene_size():
    """README: tol 1e-9 S, min_step 1e-5 S, max_step S/50, max_steps 10 000, unbounded reach 10 S."""
    for text, size in [("x^2 = 1; bounds -2:2", S), ("x^2 = 1; bounds none; eye 3, 4, 0; look_at 0, 0, 0", 5.0)]:
        s = scene_from_text(text).march_settings()
        assert (s.tol, s.min_step, s.max_step) == pytest.approx((1e-9 * size, 1e-5 * size, size / 50), rel=1e-12)
        assert s.max_steps == 10_000 and s.max_distance == pytest.approx(10 * size, rel=1e-12)
    s = scene_from_text(
        "x^2 = 1; set tol=1e-3, min_step=0.01, max_step=0.5, max_steps=77, max_distance=9"
    ).march_settings()
    assert (s.tol, s.min_step, s.max_step, s.max_steps, s.max_distance) == (1e-3, 0.01, 0.5, 77, 9.0)


def depth_error(r) -> float:
    exact = sphere_depth(r.origins, r.directions, (0, 0, 0), 1.0)
    both = r.hit & np.isfinite(exact)
    assert both.sum() > 100 and (r.hit == np.isfinite(exact)).all()
    return float(np.abs(r.depth[both] - exact[both]).max())


@pytest.mark.parametrize("method", ["polynomial", "robust", "certified", "newton"])
def test_tol_is_how_far_a_root_is_refined(method):
    """A looser tol stops refining sooner (fewer evaluations) and still lands within 2·tol."""
    fine, loose = render(SPHERE, method), render(SPHERE, method, tol=1e-2 * S)
    assert depth_error(loose) <= 2 * 1e-2 * S
    assert depth_error(fine) <= 2 * 1e-9 * S
    assert loose.stats["evals_per_ray_mean"] < fine.stats["evals_per_ray_mean"]


@pytest.mark.parametrize("min_step", [1e-4 * S, 1e-3 * S])
def test_min_step_is_monotone_s_depth_error(min_step):
    """Monotone's last step before the sign change is min_step: its hits lie behind the surface by up to that."""
    r = render(SPHERE, "monotone", min_step=min_step)
    exact = sphere_depth(r.origins, r.directions, (0, 0, 0), 1.0)
    behind = r.depth[r.hit] - exact[r.hit]
    assert behind.min() >= 0 and 0.5 * min_step < behind.max() <= min_step * (1 + 1e-6)


@pytest.mark.parametrize("method", ["robust", "monotone"])
@pytest.mark.parametrize("fraction", [1 / 20, 1 / 100])
def test_max_step_is_the_longest_step(method, fraction):
    """Inside a box the sphere x²+y²+z² = 100 never reaches, Newton's distance is always past max_step:
    each ray takes exactly ceil(length / max_step) steps (robust samples its start as well)."""
    box = (-1.0, 1.0)
    size = 2 * math.sqrt(3)
    r = render(
        "x^2 + y^2 + z^2 = 100", method, dict(width=32, height=32, bounds=box, eye=(4, 3, 5)), max_step=fraction * size
    )
    assert not r.hit.any()
    t0, t1, inside = clip_to_box(r.origins, r.directions, (box[0],) * 3, (box[1],) * 3)
    steps = np.ceil((t1 - t0)[inside] / (fraction * size)) + (1 if method == "robust" else 0)
    assert r.stats["evals_per_box_ray_mean"] == pytest.approx(steps.mean(), rel=1e-12)
    assert r.stats["evals_per_ray_max"] == steps.max()


@pytest.mark.parametrize("case", THIN)
def test_robust_misses_no_thin_feature_with_steps_of_a_tenth_of_the_scene(case):
    """README: the default settings miss 0.00% of the thin shell, the thin torus and the double root;
    so does max_step S/10."""
    c = THIN[case]
    size = math.sqrt(3) * (c.box[1] - c.box[0])
    r = render(c.equation, "robust", dict(width=96, height=96, bounds=c.box, eye=c.eye), max_step=size / 10)
    exact, t0, t1 = c.exact(r.origins, r.directions)
    missed, extra = wrong_hits(r.hit, exact, c.sdf, r.origins, r.directions, t0, t1, 1e-6 * size)
    assert (missed, extra) == (0, 0)


@pytest.mark.parametrize("method, budget", [("robust", 20), ("monotone", 8), ("newton", 8)])
def test_max_steps_bounds_the_work_and_an_exhausted_ray_is_counted(method, budget):
    """A small max_steps loses hits of the double-root sphere (robust) or of the sphere (monotone,
    which never finds a double root, and newton): every one of them is a ray counted in
    exhausted_fraction. With the default budget nothing runs out (newton: only the rays that miss)."""
    c = THIN["double root"]
    equation = c.equation if method == "robust" else SPHERE
    view = dict(width=64, height=64, bounds=c.box, eye=c.eye)
    r = render(equation, method, view, max_steps=budget)
    exact, t0, t1 = c.exact(r.origins, r.directions)
    missed, extra = wrong_hits(r.hit, exact, c.sdf, r.origins, r.directions, t0, t1, 1e-6 * r.scene.size())
    exhausted = round(r.stats["exhausted_fraction"] * r.hit.size)
    assert extra == 0 and 0 < missed <= exhausted
    # monotone and newton stop at max_steps exactly; robust may finish refining the bracket it is in
    most = budget if method != "robust" else budget + 150
    assert r.stats["evals_per_ray_max"] <= most
    full = render(SPHERE, method, view, **({"max_steps": 10_000} if method == "newton" else {}))
    _, t0, t1 = c.exact(full.origins, full.directions)
    in_box = np.isfinite(clip_to_box(full.origins, full.directions, (c.box[0],) * 3, (c.box[1],) * 3)[0])
    expected = (in_box & ~full.hit).mean() if method == "newton" else 0.0
    assert full.stats["exhausted_fraction"] == pytest.approx(expected, abs=1e-12)


def test_max_steps_is_the_certified_budget():
    """It caps the interval evaluations a ray may spend on proofs (fsurf.march.frustum.budget); where a
    small one runs out, dense stepping answers and the pixel is counted unproven, and no hit is lost
    (that none is missed is test_certified's)."""
    c = THIN["double root"]
    r = render(c.equation, "certified", dict(width=48, height=48, bounds=c.box, eye=c.eye), max_steps=10)
    roomy = render(c.equation, "certified", dict(width=48, height=48, bounds=c.box, eye=c.eye))
    assert r.stats["unproven_fraction"] > 0.0 and roomy.stats["unproven_fraction"] == 0.0
    assert r.hit.sum() >= roomy.hit.sum()


@pytest.mark.parametrize("method", METHODS)
def test_max_distance_is_the_reach_of_an_unbounded_scene(method):
    """The plane z = −63, 69 or more away from an eye 6 from look_at: beyond the default reach of
    10 S = 60, within a max_distance of 80 (on every pixel), and a max_distance of 68 stops short of it."""
    view = dict(width=24, height=24, bounds=None, eye=(0, 0, 6), look_at=(0, 0, 0), fov=10)
    far = "z = -63"
    assert not render(far, method, view).hit.any()
    assert not render(far, method, view, max_distance=68).hit.any()
    r = render(far, method, view, max_distance=80)
    assert r.hit.all()
    exact = (6 + 63) / -r.directions[..., 2]
    assert np.abs(r.depth - exact).max() <= max(2e-9 * 6, r.scene.march_settings().min_step * 1.000001)
