"""Fuzzing: equations generated from the grammar render, every hit is on the surface, and no earlier root is skipped.

The strategy writes equations the way the grammar allows them to be
written (grammar/fsurf.lark): numbers in every form, coordinates,
constants, a parameter, + − * / ^ and **, unary minus, juxtaposition
(2x, x y, 3 sin(x), (x+1)(y−1)), every built-in function with each number
of arguments it takes, and a user function defined and called. Singular,
undefined and overflowing cases come up by themselves. Each equation is
rendered small by a method that claims first hits, and then:

- every hit lies on the surface: |F|/|∇F| (a first-order distance) within
  2·tol, where the gradient says anything (F can be zero where ∇F is not
  defined, as at a kink of abs);
- a dense reference march (helpers.exact.dense_reference_depth, steps of
  1e-4 of the scene size) finds no root before the hit, nor, for the
  certified method, on a ray it calls a miss — a root being a sign change
  whose bisection ends at |F| within 1e-9 of F's scale along the ray (a
  pole's grows without bound, a jump's stays). Robust marching is a
  heuristic that may step over a root with a pole or a jump less than
  max_step after it (the README says so); those are left out for it.

The hypothesis profile `ci` (tests/conftest.py, loaded when CI is set, as
.ci/run does) makes the examples the same on every CI run; locally they
differ from run to run. Random text is covered in tests/lang/test_parse.py.
"""

import math
import re

import numpy as np
import pytest
from helpers.exact import clip_to_box, dense_reference_depth
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from numba import njit, types

import fsurf
from fsurf.errors import FsurfError
from fsurf.kernels.signatures import surface_type
from fsurf.lang.words import BUILTIN_FUNCTIONS

SIZE = 12
BOX = (-3.0, 3.0)
VIEW = dict(width=SIZE, height=SIZE, bounds=BOX, eye=(6.0, 4.0, 7.0))
DENSE = 1e-4  # the reference's step, × the scene size
ROOT_SCALE = 1e-9  # a bisected sign change is a root when |F| there is this small beside F's scale on the ray
METHODS = {
    "robust": dict(method="robust"),  # the polynomial solver where F is a polynomial
    "marched": dict(method="robust", settings={"polynomial": 0}),
    "certified": dict(method="certified"),
}

# --- equations, as the grammar writes them -------------------------------------------------------

NUMBERS = st.one_of(
    st.sampled_from(["2", "0.5", ".5", "1e-3", "2.5E+1", "3", "10", "0.25"]),
    st.floats(0.01, 20).map(lambda v: f"{v:.3g}"),
)
LEAVES = st.one_of(
    st.sampled_from(["x", "y", "z"]),  # the coordinates, often
    st.sampled_from(["x", "y", "z"]),
    NUMBERS,
    st.sampled_from(["pi", "e", "tau", "a"]),  # constants, and the parameter the script defines
)


def calls(inner):
    """f(args) for every built-in, with a number of arguments it takes."""
    names = sorted(BUILTIN_FUNCTIONS)

    def call(draw_name, args):
        return f"{draw_name}({', '.join(args)})"

    @st.composite
    def one(draw):
        name = draw(st.sampled_from(names))
        lo, hi = BUILTIN_FUNCTIONS[name]
        count = draw(st.integers(lo, hi if hi is not None else lo + 2))
        return call(name, [draw(inner) for _ in range(count)])

    return one()


def extend(inner):
    word = st.one_of(calls(inner), inner.map(lambda e: f"({e})"))  # what may follow by juxtaposition
    return st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/"]), inner).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(inner, st.sampled_from(["^", "**"]), st.sampled_from(["2", "3", "0.5", "-1", "(1/3)"])).map(
            lambda t: f"({t[0]}){t[1]}{t[2]}"
        ),
        st.tuples(inner, word).map(lambda t: f"{t[0]} {t[1]}"),  # juxtaposition: 2x, x y, 3 sin(x)
        calls(inner),
        calls(inner),
        inner.map(lambda e: f"-{e}"),
        inner.map(lambda e: f"g({e}, y)"),  # the user function
    )


EXPRESSIONS = st.recursive(LEAVES, extend, max_leaves=6)


@st.composite
def scripts(draw):
    """`a := …; g(u, v) := …; lhs = rhs`, with a coordinate in lhs (an equation of constants is a user error)."""
    lhs = draw(EXPRESSIONS)
    assume(re.search(r"(?<![A-Za-z_])[xyz](?![A-Za-z0-9_])", lhs))
    rhs = draw(st.one_of(NUMBERS, EXPRESSIONS))
    a = draw(NUMBERS)
    g = draw(st.sampled_from(["u^2 + v", "u v - 1", "sin(u) + v/2", "sqrt(u^2 + v^2)"]))
    return f"a := {a}; g(u, v) := {g}; {lhs} = {rhs}"


# --- the checks --------------------------------------------------------------------------------


@njit(types.void(surface_type, types.float64[::1], types.float64[::1], types.float64[::1], types.float64[::1],
                 types.float64[::1]))  # fmt: skip
def _field(surface, x, y, z, p, out):
    for i in range(x.size):
        out[i] = surface(x[i], y[i], z[i], p)[0]


def field_of(r):
    """F as a vectorised numpy function of x, y, z arrays, through the render's own kernel."""
    p = np.ascontiguousarray(r.kernel.parameter_array(r.scene.env.parameters), dtype=np.float64)

    def F(x, y, z):
        x, y, z = np.broadcast_arrays(x, y, z)
        out = np.empty(x.size)
        flat = [np.ascontiguousarray(a, dtype=np.float64).reshape(-1) for a in (x, y, z)]
        _field(r.kernel.surface, *flat, p, out)
        return out.reshape(x.shape)

    return F, p


def distance_to_surface(r, p) -> np.ndarray:
    """|F| / |∇F| at every hit (NaN where ∇F is zero or undefined: it says nothing there)."""
    values = np.array([r.kernel.surface(*q, p) for q in r.position[r.hit]]).reshape(-1, 4)
    norm = np.linalg.norm(values[:, 1:], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(
            (norm > 0) & np.isfinite(norm), np.abs(values[:, 0]) / norm, np.where(values[:, 0] == 0, 0, np.nan)
        )


def first_crossings(F, o, d, t0, t1, step):
    """The dense reference's first sign change on each ray in [t0, t1] (inf: none), and whether it is a
    root: its bisection ends at |F| within ROOT_SCALE of F's scale on the ray (a pole's |F| grows
    without bound there, a jump's stays as large as the jump)."""
    found = dense_reference_depth(F, o, d, t0, t1, step=step)
    root = np.zeros(found.shape, dtype=bool)
    crossing = np.flatnonzero(np.isfinite(found))
    if crossing.size:
        oc, dc, a, b = o[crossing], d[crossing], t0[crossing], t1[crossing]
        value = F(*(oc + found[crossing, None] * dc).T)
        u = np.linspace(0, 1, 257)
        points = oc[:, None, :] + (a[:, None] + u * (b - a)[:, None])[..., None] * dc[:, None, :]
        samples = np.abs(F(*points.transpose(2, 0, 1)))
        scale = np.nanmax(np.where(np.isfinite(samples), samples, np.nan), axis=1)
        root[crossing] = (np.abs(value) <= ROOT_SCALE * np.nan_to_num(scale, nan=0.0)) | (value == 0)
    return found, root


def skipped_roots(r, F, before, finer_than: float):
    """Rays on which the dense reference finds a root before `before` (per ray), not counting a root
    in the same run of exact zeros as the hit (a tangency, where F rounds to 0 over more than tol);
    with `finer_than` > 0, not those whose root has another sign change (a pole, a jump or a root)
    within that distance after it: a feature finer than a step, which the robust marcher may step
    over (the README says so)."""
    o, d = r.origins.reshape(-1, 3), r.directions.reshape(-1, 3)
    t0, t1, inside = clip_to_box(o, d, (BOX[0],) * 3, (BOX[1],) * 3)
    t1 = np.minimum(t1, before.reshape(-1))
    rays = np.flatnonzero(inside & (t0 < t1))
    step = DENSE * r.scene.size()
    found, root = first_crossings(F, o[rays], d[rays], t0[rays], t1[rays], step)
    rays, found = rays[root], found[root]
    hits = r.depth.reshape(-1)[rays]
    if rays.size:  # F exactly 0 from the reference's root to the hit: one root, rounded flat
        u = np.linspace(0, 1, 33)
        ts = found[:, None] + u * (np.where(np.isfinite(hits), hits, found) - found)[:, None]
        flat = np.all(F(*(o[rays][:, None, :] + ts[..., None] * d[rays][:, None, :]).transpose(2, 0, 1)) == 0, axis=1)
        rays, found = rays[~(flat & np.isfinite(hits))], found[~(flat & np.isfinite(hits))]
    if finer_than > 0 and rays.size:
        # the next sign change after the root, within finer_than: from the reference's next step on, so
        # that a dip whose two crossings lie a few steps apart counts as the feature it is
        after = found + 1.5 * step
        _, t_end, _ = clip_to_box(o[rays], d[rays], (BOX[0],) * 3, (BOX[1],) * 3)
        nxt, _ = first_crossings(F, o[rays], d[rays], after, np.minimum(after + finer_than, t_end), step)
        rays = rays[~np.isfinite(nxt)]
    return rays


@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(text=scripts())
def test_generated_equations_hit_only_the_surface_and_skip_no_root(method, text):
    hits_only_the_surface_and_skips_no_root(method, text)


@pytest.mark.parametrize("method", METHODS)
def test_a_root_beside_a_domain_edge_is_refined_to_and_not_the_edge(method):
    """Found by the property test above, exploring: y^(1/3) is undefined below 0 and infinitely steep at it,
    so Newton's steps from the edge move less than tol while F stays far from zero. Those steps ended the
    refinement, and robust reported the edge as a hit 6.5 tol off the surface, the root just before it
    skipped; a step must halve |F| to end it (fsurf.march.rays.refine)."""
    hits_only_the_surface_and_skips_no_root(method, "g(u, v) := sin(u) + v/2; g(g((y)^(1/3), y), y) = 0.01")


def hits_only_the_surface_and_skips_no_root(method: str, text: str) -> None:
    try:
        r = fsurf.render(text, **VIEW, **METHODS[method])
    except FsurfError as err:  # an equation the language refuses: one clear sentence
        assert str(err).startswith("error:") and "\n" not in str(err).strip().split("\n")[0]
        return
    assert np.isfinite(r.rgba).all() and r.depth.shape == (SIZE, SIZE)
    assert r.stats["evals_per_ray_max"] <= 10_000 + 400  # every ray ends
    tol = r.scene.march_settings().tol
    F, p = field_of(r)
    distance = distance_to_surface(r, p)
    assert not (distance > 2 * tol).any(), f"{text}: hits off the surface by {np.nanmax(distance):.3g} (tol {tol:.3g})"
    # the first root: nothing before a hit; for certified, nothing on a ray it calls empty. Robust
    # marching may step over a root that has another sign change within max_step after it (the README)
    certified = method == "certified"
    before = np.where(r.hit, r.depth - 2 * tol, np.inf if certified else -np.inf)
    skipped = skipped_roots(r, F, before, 0.0 if certified else r.scene.march_settings().max_step)
    assert skipped.size == 0, f"{text}: a root before the reported hit on rays {skipped.tolist()[:5]}"
    if method == "certified":
        assert math.isfinite(r.stats["certified_fraction"])


def test_the_root_beside_a_pole_that_fuzzing_found_is_not_stepped_over():
    """1/y = (x² + y)² + y: the fuzz test found robust marching stepping over the root beside the pole
    at y = 0 (two samples heading towards zero, the second further from it: now marched again in
    eighth steps). No ray may skip a root there, pole or not; without the finer march 33 of these
    1024 rays do."""
    r = fsurf.render("1/y = (x^2 + y)^2 + y", **{**VIEW, "width": 32, "height": 32}, **METHODS["marched"])
    tol = r.scene.march_settings().tol
    F, _ = field_of(r)
    assert r.hit.sum() > 400
    assert skipped_roots(r, F, np.where(r.hit, r.depth - 2 * tol, -np.inf), 0.0).size == 0
