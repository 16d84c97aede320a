"""The default marcher never skips a first root: against a dense reference march, on random surfaces and hard ones.

A dense float64 march of the same field written in NumPy (tests/helpers/exact.py,
nothing of fsurf's) finds each ray's first sign change; wherever it finds one
earlier than fsurf's hit (or fsurf has none), the test fails. The random
surfaces are a few shapes (high-frequency terms under abs, min and max)
whose constants are parameters, so hypothesis varies them without compiling
anything new: each shape compiles once per machine.
"""

import math
from fractions import Fraction

import numpy as np
import pytest
from helpers.exact import clip_to_box, dense_reference_depth
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fsurf
from fsurf.kernels import pruned
from fsurf.march import frustum, proven

SIZE = 24
DENSE = 2e-4  # the reference's step, as a share of the scene size


def first_hits(r, field, box, step=DENSE):
    """The dense reference's first-hit depth for the rays of render r."""
    lo, hi = (box[0],) * 3, (box[1],) * 3
    o, d = r.origins, r.directions
    t0, t1, inside = clip_to_box(o, d, lo, hi)
    depth = np.full(inside.shape, np.inf)
    depth[inside] = dense_reference_depth(field, o[inside], d[inside], t0[inside], t1[inside], step * r.scene.size())
    return depth


def missed(r, reference, tol=1e-6):
    """Rays where the reference meets the surface before fsurf's hit (by more than tol of the scene size)."""
    late = np.isfinite(reference) & (~r.hit | (r.depth > reference + tol * r.scene.size()))
    return np.argwhere(late)


def assert_never_late(r, reference):
    late = missed(r, reference)
    assert len(late) == 0, (
        f"{len(late)} rays miss their first root, e.g. pixel {tuple(late[0])}: reference "
        f"{reference[tuple(late[0])]}, fsurf {r.depth[tuple(late[0])]} (proof {r.proof[tuple(late[0])]})"
    )


# --- random surfaces: shapes with random constants ------------------------------------------------

# (fsurf text, NumPy field of (x, y, z, parameters)); a, b, c, k, m, w are the parameters
SHAPES = {
    "gyroid shell in a ball": (
        "max(sqrt(x^2 + y^2 + z^2) - a, abs(sin(k x) cos(k y) + sin(k y) cos(k z) + sin(k z) cos(k x)) - w) = 0",
        lambda x, y, z, q: np.maximum(
            np.sqrt(x * x + y * y + z * z) - q["a"],
            np.abs(
                np.sin(q["k"] * x) * np.cos(q["k"] * y)
                + np.sin(q["k"] * y) * np.cos(q["k"] * z)
                + np.sin(q["k"] * z) * np.cos(q["k"] * x)
            )
            - q["w"],
        ),
    ),
    "min of thin shells": (
        "min(abs(x^2 + y^2 + z^2 - a) - w, abs(sin(k x + b) + cos(m y)) - c) = 0",
        lambda x, y, z, q: np.minimum(
            np.abs(x * x + y * y + z * z - q["a"]) - q["w"],
            np.abs(np.sin(q["k"] * x + q["b"]) + np.cos(q["m"] * y)) - q["c"],
        ),
    ),
    "box minus waves": (
        "max(max(abs(x), max(abs(y), abs(z))) - a, -(abs(cos(k x) + cos(m y) + cos(k z)) - w)) = 0",
        lambda x, y, z, q: np.maximum(
            np.maximum(np.abs(x), np.maximum(np.abs(y), np.abs(z))) - q["a"],
            -(np.abs(np.cos(q["k"] * x) + np.cos(q["m"] * y) + np.cos(q["k"] * z)) - q["w"]),
        ),
    ),
    "product of ripples": (
        "sin(k x) sin(m y) sin(k z) + b x - c = w (x^2 + y^2)",
        lambda x, y, z, q: (
            np.sin(q["k"] * x) * np.sin(q["m"] * y) * np.sin(q["k"] * z)
            + q["b"] * x
            - q["c"]
            - q["w"] * (x * x + y * y)
        ),
    ),
}


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    shape=st.sampled_from(sorted(SHAPES)),
    a=st.floats(0.3, 0.9),
    b=st.floats(-1.0, 1.0),
    c=st.floats(0.05, 0.6),
    k=st.floats(4.0, 30.0),
    m=st.floats(4.0, 30.0),
    w=st.floats(0.02, 0.4),
    theta=st.floats(0.0, 2 * math.pi),
    height=st.floats(-2.0, 2.0),
)
def test_no_earlier_sign_change_than_the_hit(shape, a, b, c, k, m, w, theta, height):
    text, field_of = SHAPES[shape]
    q = dict(a=a, b=b, c=c, k=k, m=m, w=w)
    definitions = "; ".join(f"{name} := {value!r}" for name, value in q.items())
    eye = (3.0 * math.cos(theta), height, 3.0 * math.sin(theta))
    box = (-1.0, 1.0)
    r = fsurf.render(f"{definitions}; {text}", width=SIZE, height=SIZE, bounds=box, eye=eye)
    assert r.stats["method"] == "certified" and r.proof is not None
    assert_never_late(r, first_hits(r, lambda x, y, z: field_of(x, y, z, q), box))


# --- the hard scenes, small -----------------------------------------------------------------------

LATTICE = "max(sqrt(x^2+y^2+z^2)*30 - 25, abs(sin(30x) cos(30y) + sin(30y) cos(30z) + sin(30z) cos(30x)) - 0.2) = 0"
LATTICE_VIEW = dict(bounds=(-1, 1), eye=(0, 0, 3.2), fov=36)


def lattice_field(x, y, z):
    g = np.sin(30 * x) * np.cos(30 * y) + np.sin(30 * y) * np.cos(30 * z) + np.sin(30 * z) * np.cos(30 * x)
    return np.maximum(np.sqrt(x * x + y * y + z * z) * 30 - 25, np.abs(g) - 0.2)


def test_the_lattice_in_a_sphere_misses_no_first_hit():
    """The issue's scene, where the robust marcher misses 5-10% of the first hits."""
    r = fsurf.render(LATTICE, width=48, height=48, **LATTICE_VIEW)
    reference = first_hits(r, lattice_field, (-1, 1), step=1e-4)
    assert np.isfinite(reference).sum() > 500
    assert_never_late(r, reference)
    assert r.stats["unproven_fraction"] == 0.0 and r.stats["certified_fraction"] == 1.0
    robust = fsurf.render(LATTICE, width=48, height=48, method="robust", **LATTICE_VIEW)
    assert len(missed(robust, reference)) > 10  # the case is hard: the heuristic marcher does miss here


def test_sharing_cells_changes_no_answer():
    """Shared frustum cells only rule out space: with them (skip_empty, the default) and without, the same hits."""
    on = fsurf.render(LATTICE, width=32, height=32, **LATTICE_VIEW)
    off = fsurf.render(LATTICE, width=32, height=32, settings={"skip_empty": 0}, **LATTICE_VIEW)
    assert on.stats["shared_cells"] and not off.stats["shared_cells"]
    assert np.array_equal(on.hit, off.hit)
    assert np.abs(on.depth[on.hit] - off.depth[on.hit]).max() < 1e-8 * on.scene.size()
    assert on.stats["culled_fraction"] > 0.5 and off.stats["culled_fraction"] == 0.0
    assert on.stats["interval_evals_per_ray_mean"] < off.stats["interval_evals_per_ray_mean"]


def test_each_shared_cell_is_shared_out_whole():
    """A shared cell's interval evaluation is divided among the rays searching it, so the rays' shares add up to
    the cells bounded: a cell whose rays were listed wrongly (one left out, or counted twice) shows here."""
    for text, view in [(LATTICE, LATTICE_VIEW), ("sin(x) sin(y) sin(z) = -0.1", dict(bounds=(-5, 5)))]:
        r = fsurf.render(text, width=40, height=40, **view)
        cells = r.stats["cells"]
        shares = r.stats["shared_interval_evals_per_ray_mean"] * r.stats["pixels"]
        assert shares == pytest.approx(cells["value_bounded"] + cells["slope_bounded"], rel=1e-9), text


def test_a_proof_out_of_budget_still_answers_and_says_so(monkeypatch, tmp_path):
    """With almost no interval evaluations allowed, rays fall to dense stepping: they are marked unproven
    and counted (in stats, Render.proof and the EXR's `unproven` channel), and none that the reference
    hits is reported as a miss."""
    from fsurf import image

    monkeypatch.setattr(proven, "BUDGET", 1)
    r = fsurf.render(LATTICE, width=32, height=32, **LATTICE_VIEW)
    reference = first_hits(r, lattice_field, (-1, 1), step=1e-4)
    unproven = r.proof == frustum.UNPROVEN
    assert unproven.any() and not unproven.all()
    assert r.stats["unproven_fraction"] == pytest.approx(unproven.mean())
    r.save(tmp_path / "budget.exr")
    saved = image.read(tmp_path / "budget.exr")
    np.testing.assert_array_equal(saved.pixels[..., saved.channels.index("unproven")], unproven.astype(np.float32))
    assert not (np.isfinite(reference) & ~r.hit).any()
    assert_never_late(r, reference)


def test_a_polynomial_fallback_ray_gets_the_certified_march():
    """The exact polynomial solver hands back rays it cannot trust; they are marched by the certified marcher."""
    r = fsurf.render("(x^2 + y^2 + z^2 - 1)^3 = 0", width=24, height=24, bounds=(-2, 2), eye=(4, 3, 5))
    assert r.stats["solver"].startswith("polynomial")
    assert r.stats.get("polynomial_fallback_rays", 0) > 0  # a triple root: flat, the polynomial hands it back
    reference = first_hits(r, lambda x, y, z: (x * x + y * y + z * z - 1) ** 3, (-2, 2))
    assert_never_late(r, reference)
    assert r.proof.shape == r.depth.shape


# --- the kernels the marcher trusts: sound on random boxes ------------------------------------------


@pytest.mark.parametrize("shape", sorted(SHAPES))
def test_pruned_kernels_bound_every_point_of_their_box(shape):
    """F and ∇F·d at random points of random boxes lie within the kernels' bounds, also in sub-boxes
    evaluated with the choices (which branch of each min, max, abs won) their box proved. (Where F's
    bounds exclude 0 the slope kernel skips the derivative: the box is ruled out anyway.)"""
    text, _ = SHAPES[shape]
    q = dict(a=0.6, b=0.3, c=0.3, k=17.0, m=9.0, w=0.15)
    r = fsurf.render("; ".join(f"{n} := {v}" for n, v in q.items()) + "; " + text, width=4, height=4, method="robust")
    kernels = pruned.compile_pruned(r.kernel.expr, r.kernel.parameters, text)
    p = r.kernel.parameter_array(r.scene.env.parameters)
    rng = np.random.default_rng(7)
    pruned_boxes = 0
    for _ in range(200):
        centre, half = rng.uniform(-1, 1, 3), rng.uniform(0, 0.3, 3) * rng.choice([1, 0.1, 0.01])
        lo, hi = centre - half, centre + half
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        spread = rng.uniform(0, 0.1, 3)
        dlo, dhi = d - spread, d + spread
        choices = np.zeros(kernels.choices, dtype=np.int8)
        proved = np.zeros(kernels.choices, dtype=np.int8)
        outer = kernels.slope(*_interleave(lo, hi), *_interleave(dlo, dhi), p, choices, proved)
        pruned_boxes += bool(proved.any())
        inner_lo = rng.uniform(lo, hi)
        inner_hi = np.minimum(hi, inner_lo + (hi - lo) * rng.uniform(0, 0.5, 3))
        scratch = np.zeros_like(proved)
        inner = kernels.slope(*_interleave(inner_lo, inner_hi), *_interleave(dlo, dhi), p, proved, scratch)
        inner_value = kernels.value(*_interleave(inner_lo, inner_hi), p, proved, scratch)
        for _ in range(40):
            inside = rng.random() < 0.5
            x = rng.uniform(inner_lo, inner_hi) if inside else rng.uniform(lo, hi)
            dd = rng.uniform(dlo, dhi)
            f, gx, gy, gz = r.kernel.surface(*x, p)
            slope = gx * dd[0] + gy * dd[1] + gz * dd[2]
            for bounds in [outer] + ([inner, inner_value + (-math.inf, math.inf)] if inside else []):
                assert bounds[0] <= f <= bounds[1]
                if math.isfinite(slope) and bounds[0] <= 0.0 <= bounds[1]:  # (a box without a root: no slope)
                    assert bounds[2] <= slope <= bounds[3]
    if "max" in text or "min" in text:
        assert pruned_boxes > 20  # the choices were exercised


def _interleave(lo, hi):
    return lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]


# --- outward rounding: every bound the pruned kernels add holds the exact answer ------------------


def _exact_interval(pair):
    return Fraction(pair[0]), Fraction(pair[1])


def test_pruned_arithmetic_rounds_outward():
    """fadd, fsub, fmul, isquare and iscale against exact rational arithmetic: a result rounded to
    nearest (no outward step) lands inside the exact interval about half the time and fails here."""
    rng = np.random.default_rng(16)
    values = rng.normal(size=(400, 4)) * 10.0 ** rng.integers(-8, 8, size=(400, 4))
    for x0, x1, y0, y1 in values:
        a, b = (min(x0, x1), max(x0, x1)), (min(y0, y1), max(y0, y1))
        (alo, ahi), (blo, bhi) = _exact_interval(a), _exact_interval(b)
        lo, hi = pruned.fadd(a, b)
        assert Fraction(lo) <= alo + blo and ahi + bhi <= Fraction(hi)
        lo, hi = pruned.fsub(a, b)
        assert Fraction(lo) <= alo - bhi and ahi - blo <= Fraction(hi)
        products = [alo * blo, alo * bhi, ahi * blo, ahi * bhi]
        lo, hi = pruned.fmul(a, b)
        assert Fraction(lo) <= min(products) and max(products) <= Fraction(hi)
        lo, hi = pruned.isquare(a)
        squares = [alo * alo, ahi * ahi] + ([Fraction(0)] if alo <= 0 <= ahi else [])
        assert Fraction(lo) <= min(squares) and max(squares) <= Fraction(hi)
        lo, hi = pruned.iscale(a, float(y0))
        scaled = [alo * Fraction(y0), ahi * Fraction(y0)]
        assert Fraction(lo) <= min(scaled) and max(scaled) <= Fraction(hi)


def test_interval_sincos_holds_the_exact_range():
    """isincos over random intervals, narrow (bounded from the middle) and wide (from the ends and the
    peaks between), holds sin and cos at the ends and inside, computed exactly by mpmath."""
    import mpmath

    mpmath.mp.prec = 120
    rng = np.random.default_rng(17)
    for _ in range(600):
        centre = rng.normal() * 10.0 ** rng.integers(-3, 6)
        half = 10.0 ** rng.uniform(-17, 0.7)
        lo, hi = centre - half, centre + half
        half = 0.5 * (hi - lo)  # as rounded
        (slo, shi), (clo, chi) = pruned.isincos((lo, hi))
        for x in (lo, hi, *rng.uniform(lo, hi, 3)):
            s, c = mpmath.sin(mpmath.mpf(x)), mpmath.cos(mpmath.mpf(x))
            assert slo <= s <= shi and clo <= c <= chi, (lo, hi, x)
        if half < 0.25:  # and tight where it is narrow: |sin'| ≤ 1, plus the Taylor remainder
            assert shi - slo <= 2.0 * half * (1.0 + 1e-12) + half * half + 1e-14


# --- a surface whose proofs run out of budget ----------------------------------------------------

# SURFER's record surface "Vielesing" (degree 9, many singular points): the old per-ray bisection marcher
# returned no hit on 3% of its pixels and said every hit was certified
VIELESING = (
    "x^9 - 36 x^7 y^2 + 126 x^5 y^4 - 84 x^3 y^6 + 9 x y^8 + 64 z^9 - 9 x^8 + 126 x^6 y^2 - 126 x^2 y^6 + 9 y^8"
    " + 27 x^7 - 27 x^5 y^2 - 135 x^3 y^4 - 81 x y^6 - 144 z^7 - 21 x^6 - 225 x^4 y^2 + 45 x^2 y^4 - 39 y^6"
    " - 36 x^5 + 72 x^3 y^2 + 108 x y^4 + 108 z^5 + 54 x^4 + 108 x^2 y^2 + 54 y^4 + 9 x^3 - 27 x y^2 - 30 z^3"
    " - 27 x^2 - 27 y^2 + 2.25 z + 4.25 = 0"
)


def vielesing_field(x, y, z):
    x2, y2 = x * x, y * y
    return (
        x**9 - 36 * x**7 * y2 + 126 * x**5 * y2**2 - 84 * x**3 * y2**3 + 9 * x * y2**4 + 64 * z**9
        - 9 * x**8 + 126 * x**6 * y2 - 126 * x2 * y2**3 + 9 * y2**4 + 27 * x**7 - 27 * x**5 * y2
        - 135 * x**3 * y2**2 - 81 * x * y2**3 - 144 * z**7 - 21 * x**6 - 225 * x**4 * y2 + 45 * x2 * y2**2
        - 39 * y2**3 - 36 * x**5 + 72 * x**3 * y2 + 108 * x * y2**2 + 108 * z**5 + 54 * x**4 + 108 * x2 * y2
        + 54 * y2**2 + 9 * x**3 - 27 * x * y2 - 30 * z**3 - 27 * x2 - 27 * y2 + 2.25 * z + 4.25
    )  # fmt: skip


def test_a_degree_nine_surface_is_answered_and_its_unproven_pixels_counted(monkeypatch):
    """Marched (not solved: set polynomial=0) with a budget the singular points exhaust: every pixel the
    dense reference hits is hit, at the reference's first root, and the pixels that dense stepping
    answered are counted in stats and marked in Render.proof."""
    monkeypatch.setattr(proven, "BUDGET", 40)
    box = (-2.99, 2.99)
    r = fsurf.render(VIELESING, width=16, height=16, bounds=box, eye=(9, 7, 11), settings={"polynomial": 0})
    assert r.stats["solver"].startswith("marching (set polynomial=0)")
    unproven = r.proof == frustum.UNPROVEN
    assert unproven.any() and r.stats["unproven_fraction"] == pytest.approx(unproven.mean())
    reference = first_hits(r, vielesing_field, box)
    assert np.isfinite(reference).sum() > 25
    assert_never_late(r, reference)
