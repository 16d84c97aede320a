"""fourier(file) terms: the interpolant, its evaluators, files, the syntax, rendering and `fsurf sample`.

The direct sum is the reference: it must pass through every sample to 1e-12
with no imaginary part, agree with textbook trigonometric interpolation in
1-D, and its gradient must be the derivative of its values. The spline
evaluator is held to the error it achieves against the direct sum (stated in
SPLINE_* below). Renders compare with the analytic equation and with the
exact distance to an octahedron.
"""

import io
import math
import os
import subprocess
import sys

import numpy as np
import pytest
import sympy

import fsurf
from fsurf.app.sampling import sample
from fsurf.errors import FsurfError
from fsurf.fourier import evaluate, files, series, spec
from fsurf.kernels import surface as kernel
from fsurf.lang.parse import parse
from fsurf.lang.statements import Equation
from fsurf.march.frustum import PROVEN
from fsurf.symbols import X, Y, Z

RNG = np.random.default_rng(7)
TAU = 2 * np.pi
# What the spline evaluator achieves against the exact series with its default grid
# (cubic B-splines; 4× finer up to 51 samples an axis, 3× at 64³), about half of each bound:
# name → (largest f error / max |f|, largest ∇f error / max |∇f|)
SPLINE_ERRORS = {
    "cos": (5e-7, 2e-5),  # a band-limited field, cos x + cos y + cos z on 16³ (measured 1.9e-7, 7.6e-6)
    "oct": (1e-5, 2e-3),  # the 32³ octahedron distance field (4.2e-6, 8.8e-4; ∇f's worst is at the creases)
    "oct64": (1e-5, 4e-3),  # the 64³ one, on its 3× grid (6.0e-6, 2.3e-3)
}


def grid_points(box, shape, periodic):
    axes = files.grid_axes(box, shape, periodic)
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def series_sum(ks, c, periods, t):
    """The complex series Σ c_k e^{2πi k·t/T} at points t, materialised (small sizes only)."""
    phase = sum(np.multiply.outer(t[:, a] / periods[a], k).reshape(len(t), *(1,) * a, len(k), *(1,) * (2 - a))
                for a, k in enumerate(ks))  # fmt: skip
    return (c[None] * np.exp(2j * np.pi * phase)).reshape(len(t), -1).sum(axis=1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Data files shared by the tests: name → path."""
    folder = tmp_path_factory.mktemp("fourier")
    box = ((-np.pi, np.pi),) * 3
    p = grid_points(box, (16, 16, 16), True)
    cos = np.cos(p).sum(axis=1).reshape(16, 16, 16)
    files.save(folder / "cos.npz", cos, box, True)
    for name, n in (("oct", 32), ("oct64", 64)):
        octahedron, obox = sample("abs(x) + abs(y) + abs(z) - 1", n, bounds=(-1.5, 1.5))
        files.save(folder / f"{name}.npz", octahedron, obox, False)
    np.save(folder / "random.npy", RNG.normal(size=(5, 6, 7)))
    np.save(folder / "odd.npy", RNG.normal(size=(5, 7, 9)))
    return {name: str(folder / f"{name}.{ext}") for name, ext in [("cos", "npz"), ("oct", "npz"), ("oct64", "npz"),
            ("random", "npy"), ("odd", "npy")]}  # fmt: skip


# ---- the interpolant ---------------------------------------------------------------------


@pytest.mark.parametrize("name, periodic", [("random", False), ("random", True), ("odd", True), ("odd", False)])
def test_direct_sum_reproduces_every_sample_and_is_real(data, name, periodic):
    values = np.load(data[name])
    box = ((0.0, 1.0), (-1.0, 2.0), (0.5, 0.75))
    term = series.series(data[name], box=box, periodic=periodic, eval="direct")
    assert term.prepared.mode == evaluate.DENSE
    nodes = grid_points(box, values.shape, periodic)
    f, _ = term.evaluate(nodes)
    assert np.abs(f - values.ravel()).max() < 1e-12 * np.abs(values).max()

    ks, c = series.centred_coefficients(values, periodic)
    periods = [(hi - lo) * (1 if periodic else 2) for lo, hi in box]
    lows = np.array([lo for lo, _ in box])
    anywhere = RNG.uniform(-1, 2, size=(50, 3))
    for t in (nodes - lows, anywhere):
        full = series_sum(ks, c, periods, t)
        assert np.abs(full.imag).max() < 1e-12 * np.abs(values).max()
    assert np.allclose(term.evaluate(anywhere + lows)[0], series_sum(ks, c, periods, anywhere).real, atol=1e-12)


@pytest.mark.parametrize("n", [8, 9])
def test_centred_frequencies_are_trigonometric_interpolation_1d(n):
    values = RNG.normal(size=n)
    ks, c = series.centred_coefficients(values, periodic=True)
    x = RNG.uniform(0, TAU, 200)
    ours = (c[None, :] * np.exp(1j * np.outer(x, ks[0]))).sum(axis=1)
    # the textbook interpolant: f_j times the periodic Dirichlet kernel of n nodes
    d = x[:, None] - TAU * np.arange(n)[None, :] / n
    if n % 2:
        kernel_values = np.sin(n * d / 2) / (n * np.sin(d / 2))
    else:
        kernel_values = np.sin(n * d / 2) / (n * np.tan(d / 2))
    assert np.abs(ours.imag).max() < 1e-13
    assert np.allclose(ours.real, kernel_values @ values, atol=1e-12)


def test_mirrored_data_is_even_at_the_box_faces(data):
    term = series.series(data["random"], box=((0, 1),) * 3, eval="direct")
    inside = RNG.uniform(0.1, 0.9, size=(20, 3))
    for axis in range(3):
        for face in (0.0, 1.0):
            a, b = inside.copy(), inside.copy()
            a[:, axis] = face - 0.05
            b[:, axis] = face + 0.05
            fa, ga = term.evaluate(a)
            fb, gb = term.evaluate(b)
            assert np.allclose(fa, fb, atol=1e-12)
            assert np.allclose(ga[:, axis], -gb[:, axis], atol=1e-10)  # no ringing: the normal slope turns over


def test_gradient_is_the_derivative_of_the_series(data):
    for mode in ("direct", "spline"):
        term = series.series(data["random"], box=((0, 1), (0, 2), (-1, 1)), eval=mode)
        p = RNG.uniform(-0.5, 1.5, size=(30, 3))
        f, g = term.evaluate(p)
        h = 1e-6
        for axis in range(3):
            e = np.zeros(3)
            e[axis] = h
            numeric = (term.evaluate(p + e)[0] - term.evaluate(p - e)[0]) / (2 * h)
            assert np.allclose(g[:, axis], numeric, rtol=1e-5, atol=1e-5 * np.abs(g).max()), mode


@pytest.mark.parametrize("name", SPLINE_ERRORS)
def test_spline_agrees_with_the_direct_sum(data, name):
    value_bound, gradient_bound = SPLINE_ERRORS[name]
    spline = series.series(data[name])
    assert spline.prepared.mode == evaluate.SPLINE
    assert spline.prepared.upsample == (3 if name == "oct64" else 4)
    direct = series.series(data[name], eval="direct")
    lo, hi = spline.box[0]
    # inside the box and beyond it, where the grid is folded (periodic) or mirrored
    p = RNG.uniform(lo - 0.3 * (hi - lo), hi + 0.3 * (hi - lo), size=(200 if name == "cos" else 60, 3))
    fs, gs = spline.evaluate(p)
    fd, gd = direct.evaluate(p)
    scale = np.abs(np.load(data[name])["data"]).max()
    assert np.abs(fs - fd).max() < value_bound * scale
    assert np.abs(gs - gd).max() < gradient_bound * np.abs(gd).max()


def test_spline_is_continuous_at_the_box_faces_and_folds_outside(data):
    """On a face the spline is its limit from inside; mirrored or shifted by a period, it is the same spline."""
    box = ((0.0, 1.0), (-1.0, 2.0), (0.5, 0.75))
    for periodic in (False, True):
        term = series.series(data["random"], box=box, periodic=periodic, eval="spline", upsample=2)
        lows, highs = np.array(box).T
        inside = RNG.uniform(lows, highs, size=(60, 3))
        faces, near = inside.copy(), inside.copy()
        for axis in range(3):
            rows = slice(20 * axis, 20 * axis + 10), slice(20 * axis + 10, 20 * axis + 20)
            faces[rows[0], axis], near[rows[0], axis] = highs[axis], highs[axis] - 1e-9
            faces[rows[1], axis], near[rows[1], axis] = lows[axis], lows[axis] + 1e-9
        f, g = term.evaluate(faces)
        fn, gn = term.evaluate(near)
        assert np.isfinite(f).all() and np.isfinite(g).all()
        assert np.allclose(f, fn, rtol=0, atol=1e-6 * np.abs(fn).max())
        span = highs - lows
        if periodic:
            twin = inside + span * np.array([1, -2, 3])
            sign = np.ones(3)
        else:
            twin = 2 * lows - inside  # the mirror image in the low faces
            sign = -np.ones(3)
        ft, gt = term.evaluate(twin)
        fi, gi = term.evaluate(inside)
        assert np.allclose(ft, fi, rtol=0, atol=1e-12 * np.abs(fi).max())
        assert np.allclose(gt, gi * sign, rtol=0, atol=1e-9 * np.abs(gi).max())


def test_gradient_bound_holds(data):
    for options in ({}, {"eval": "direct"}, {"terms": 40}):
        term = series.series(data["oct"], **options)
        p = RNG.uniform(-2, 2, size=(300, 3))
        _, g = term.evaluate(p)
        assert np.linalg.norm(g, axis=1).max() <= term.gradient_bound


def test_curvature_bound_holds(data):
    """Each ∂f/∂x_i changes no faster than the curvature bound: what the interval kernels' Taylor bounds rest on."""
    for options in ({"eval": "direct"}, {"terms": 40}, {"eval": "direct", "terms": 300}):
        term = series.series(data["oct"], **options)
        assert term.prepared.mode != evaluate.SPLINE and 0 < term.curvature_bound < math.inf
        a = RNG.uniform(-2, 2, size=(3000, 3))
        b = a + RNG.normal(size=(3000, 3)) * RNG.choice([1e-1, 1e-2, 1e-3], size=(3000, 1))
        change = np.abs(term.evaluate(a)[1] - term.evaluate(b)[1]).max(axis=1) / np.linalg.norm(a - b, axis=1)
        assert change.max() <= term.curvature_bound
        assert change.max() > 0.05 * term.curvature_bound  # a bound, not a guess too large to matter
    assert series.series(data["oct"], eval="spline").curvature_bound == math.inf


@pytest.mark.parametrize("name", ["oct", "random"])
def test_interval_kernels_of_a_fourier_term_hold_and_tighten_on_small_boxes(data, name):
    """F and ∇F·d at random points of random boxes lie within the pruned kernels' bounds; on small boxes the
    bounds of ∇F·d come from the Taylor expansion at the centre, so they shrink with the box and can exclude 0
    (the Lipschitz bound alone gives ±L|d| at every size: no cell could be proven monotone)."""
    text = f"fourier({data[name]}, box=-1.5:1.5, eval=direct) = 0.1"
    monotone = _bounds_hold_on_boxes_near_the_surface(text, reach=1.3, boxes=300, points=30, seed=3, largest=1)
    assert monotone > 10


def _bounds_hold_on_boxes_near_the_surface(text, reach, boxes, points, seed, largest):
    """For random boxes (centres within ±reach, moved by Newton steps towards the surface, where bounds of
    ∇F·d matter; half sides up to 0.3 × `largest` and down to 1e-4 of that), F and ∇F·d at random points of
    each box (and its two far corners) lie within the pruned slope kernel's bounds. Returns how many boxes
    that hold a root the kernel proved monotone along a random direction."""
    from fsurf.kernels import pruned

    r = fsurf.render(text, width=4, height=4, bounds=(-1.5, 1.5), method="robust")
    kernels = pruned.compile_pruned(r.kernel.expr, r.kernel.parameters, text)
    p = r.kernel.parameter_array(r.scene.env.parameters)
    rng = np.random.default_rng(seed)
    monotone = 0
    for _ in range(boxes):
        centre = rng.uniform(-reach, reach, 3)
        half = rng.uniform(0, 0.3, 3) * rng.choice([largest, 1, 0.1, 0.01, 0.001, 1e-4])
        for _ in range(8):
            f, gx, gy, gz = r.kernel.surface(*centre, p)
            step = f * np.array([gx, gy, gz]) / (gx * gx + gy * gy + gz * gz + 1e-300)
            centre = np.clip(centre - step, -reach, reach)
        lo, hi = centre - half, centre + half
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        box = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
        flo, fhi, slo, shi = kernels.slope(*box, d[0], d[0], d[1], d[1], d[2], d[2], p, np.zeros(0, np.int8),
                                           np.zeros(0, np.int8))  # fmt: skip
        crossed = flo <= 0.0 <= fhi  # (else the kernel skips ∇F·d: the box is ruled out anyway)
        monotone += crossed and not (slo <= 0.0 <= shi)
        for x in np.concatenate([rng.uniform(lo, hi, size=(points, 3)), [lo, hi]]):
            f, gx, gy, gz = r.kernel.surface(*x, p)
            assert flo <= f <= fhi
            assert not crossed or slo <= gx * d[0] + gy * d[1] + gz * d[2] <= shi
    return monotone


@pytest.mark.parametrize("name", ["oct", "random"])
def test_the_brick_pyramid_holds_every_node_it_is_asked_for(data, name):
    """spline_hull over any range of nodes holds the min and max of c and of c's differences there, and is
    exact where the range is one brick (the first level's bricks are the hulls of their own nodes). The
    grids are 127³ and 19 × 23 × 27 nodes: neither side a whole number of bricks."""
    term = series.series(data[name], box=((-1, 1),) * 3, eval="spline")
    grid = term.prepared.data.reshape(term.prepared.shape)
    n = grid.shape
    differences = [np.diff(grid, axis=axis) for axis in range(3)]
    for _ in range(400):
        lo = RNG.integers(0, n)
        hi = np.minimum(np.array(n) - 1, lo + RNG.choice([0, 3, 10, 60, 200], size=3))
        box = tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True))
        got = evaluate.spline_hull(term.block, 0, lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
        assert got[0] <= grid[box].min() and grid[box].max() <= got[1]
        for axis, step in enumerate(differences):
            if step[box].size:
                assert got[2 + 2 * axis] <= step[box].min() and step[box].max() <= got[3 + 2 * axis]
    one = tuple(slice(evaluate.BRICK, 2 * evaluate.BRICK) for _ in range(3))
    got = evaluate.spline_hull(term.block, 0, *[evaluate.BRICK, 2 * evaluate.BRICK - 1] * 3)
    assert (got[0], got[1]) == (grid[one].min(), grid[one].max())


@pytest.mark.parametrize("q", [24, 30])
@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("spike", [(12, 16, 8), (1, 2, 23), (0, 9, 26)])
def test_a_splines_bounds_hold_around_a_single_coefficient(periodic, spike, q):
    """A grid of zeros but one node is one B-spline basis function: positive out to two cells from its node,
    zero beyond. Boxes near the edge of its support see only the tail of it, some past the grid's faces,
    where it is mirrored or repeats; every point's f and ∇f must lie within the bounds of its box (a
    stencil one node short, a brick left out, or a face folded the wrong way fails here). The spikes sit
    at the first node of a brick and at the faces; q = 30 makes 33 nodes a side, one past a slab of bricks."""
    from fsurf.fourier.options import FourierSpec
    from fsurf.kernels import inclusion

    if periodic:  # the stored nodes −1 … q+1 of a grid of q nodes that repeats
        nodes = np.zeros((q,) * 3)
        nodes[tuple((i - 1) % q for i in spike)] = 1.0
        grid = nodes[np.ix_(*[np.arange(-1, q + 2) % q] * 3)]
    else:
        grid = np.zeros((q + 3,) * 3)
        grid[spike] = 1.0
    prepared = series.Prepared(evaluate.SPLINE, periodic, (q,) * 3, grid.shape, (float(q),) * 3, 0, grid.ravel(),
                               0, 1, (1.0,) * 3, series.brick_pyramid(grid))  # fmt: skip
    term = series.FourierTerm(FourierSpec("spike", "spike"), prepared, ((0.0, float(q)),) * 3)  # world = fine cells
    block = term.block
    rng = np.random.default_rng(11)
    at = np.array(spike, dtype=float) - 1.0  # grid index i holds node i − 1, at u = i − 1
    images = np.array([at, at - q, at + q, -at, 2 * q - at])  # where the folds repeat it (either kind of fold)
    for _ in range(3000):
        lo = images[rng.integers(0, len(images), 3), [0, 1, 2]] + rng.uniform(-3.5, 3.2, 3)
        hi = lo + rng.uniform(0, 1.5, 3) * rng.choice([1, 0.1], 3)
        (flo, fhi), *gs = inclusion.ifourier(block, 0, (lo[0], hi[0]), (lo[1], hi[1]), (lo[2], hi[2]))
        f, g = term.evaluate(rng.uniform(lo, hi, size=(20, 3)))
        assert (flo <= f).all() and (f <= fhi).all()
        for axis, (glo, ghi) in enumerate(gs):
            assert (glo <= g[:, axis]).all() and (g[:, axis] <= ghi).all()


@pytest.mark.parametrize("name, monotone_boxes", [("oct", 60), ("random", 0)])
def test_interval_kernels_of_a_spline_hold_past_its_faces_and_prove_small_boxes_monotone(data, name, monotone_boxes):
    """F and ∇F·d at random points of random boxes lie within the bounds the brick pyramid gives, inside the
    data's box and past its faces, where the grid is mirrored (oct: the derivative's sign turns) or repeats
    (random, made periodic); and small boxes on the octahedron are proven monotone (the Lipschitz bound never
    could; random data is too rough for more than one box in a few draws of it)."""
    extra = ", box=-1:1, periodic=true" if name == "random" else ""
    text = f"fourier({data[name]}, eval=spline{extra}) = 0.1"
    term = series.series(data[name], eval="spline", **({"box": ((-1, 1),) * 3, "periodic": True} if extra else {}))
    assert term.prepared.mode == evaluate.SPLINE
    reach = 1.15 * max(abs(term.box[0][0]), abs(term.box[0][1]))  # boxes cross the faces
    monotone = _bounds_hold_on_boxes_near_the_surface(text, reach, boxes=400, points=40, seed=5, largest=3)
    assert monotone >= monotone_boxes


def test_truncation_keeps_whole_orbits(data):
    lowest = series.series(data["cos"], terms=125, select="lowest")
    assert lowest.prepared.terms == 125
    assert lowest.prepared.mode == evaluate.DENSE and lowest.prepared.shape == (5, 5, 3)  # k in −2 … 2, k2 ≥ 0
    p = RNG.uniform(-4, 4, size=(100, 3))
    assert np.allclose(lowest.evaluate(p)[0], np.cos(p).sum(axis=1), atol=1e-12)  # cos x lives in |k| ≤ 1

    values = np.load(data["random"])
    box = ((0.0, 1.0),) * 3
    modes = set()
    for periodic in (True, False):
        ks, c = series.centred_coefficients(values, periodic)
        m = series.periods(values.shape, periodic)
        for select, terms in (("lowest", 27), ("largest", 30)):
            term = series.series(data["random"], box=box, periodic=periodic, terms=terms, select=select)
            mask = series.truncate(ks, c, m, periodic, terms, select)
            assert term.prepared.terms == mask.sum() >= terms
            t = RNG.uniform(-0.5, 1.5, size=(40, 3))
            reference = series_sum(ks, np.where(mask, c, 0), [1 if periodic else 2] * 3, t)
            assert np.abs(reference.imag).max() < 1e-12  # whole orbits: still a real series
            assert np.allclose(term.evaluate(t)[0], reference.real, atol=1e-12)
            modes.add(term.prepared.mode)
            if not periodic:  # whole mirror orbits: still even about every face
                a, b = t.copy(), t.copy()
                a[:, 0], b[:, 0] = -0.1, 0.1
                assert np.allclose(term.evaluate(a)[0], term.evaluate(b)[0], atol=1e-12)
    assert modes == {evaluate.DENSE, evaluate.SPARSE}  # compact sets are stored dense, scattered ones sparse


def test_lanczos_damping_tames_the_overshoot(tmp_path):
    step = np.zeros((24, 4, 4))
    step[12:] = 1.0
    np.save(tmp_path / "step.npy", step)
    x = np.linspace(0, 1, 400)
    line = np.stack([x, np.full_like(x, 0.5), np.full_like(x, 0.5)], axis=1)
    plain = series.series(tmp_path / "step.npy", box=((0, 1),) * 3).evaluate(line)[0]
    damped = series.series(tmp_path / "step.npy", box=((0, 1),) * 3, damping="lanczos").evaluate(line)[0]
    assert damped.max() - 1 < 0.5 * (plain.max() - 1)


def test_nan_in_nan_out(data):
    for mode in ("spline", "direct"):
        f, g = series.series(data["random"], box=((0, 1),) * 3, eval=mode).evaluate([[np.nan, 0.5, 0.5]])
        assert np.isnan(f[0]) and np.isnan(g).all()


# ---- in equations and kernels -----------------------------------------------------------------


def compile_text(text):
    statements, env = parse(text)
    eq = statements[-1]
    names = tuple(sorted(s.name for s in eq.expr.free_symbols if s not in (X, Y, Z)))
    k = kernel.compile_surface(eq.expr, names, eq.text)
    return k, k.parameter_array(env.parameters)


def test_each_term_is_evaluated_once_and_the_chain_rule_applies(data):
    path = data["cos"]
    k, p = compile_text(
        f"g(x, y, z) := fourier({path}); g(2x, y, z)^2 + fourier({path}) - fourier({data['oct']}) = 0.1"
    )
    body = k.source[k.source.index("def surface") :]
    assert body.count("fourier_eval(") == 3  # g at (2x, y, z), the term at (x, y, z), the octahedron
    assert f"# evaluator:  fsurf.fourier.evaluate {evaluate.SOURCE_HASH}" in k.source
    cos, octa = series.series(path), series.series(data["oct"])
    for x, y, z in RNG.uniform(-1.4, 1.4, size=(10, 3)):
        (a,), (ga,) = cos.evaluate([[2 * x, y, z]])
        (b,), (gb,) = cos.evaluate([[x, y, z]])
        (c,), (gc,) = octa.evaluate([[x, y, z]])
        f, fx, fy, fz = k.surface(x, y, z, p)
        assert f == pytest.approx(a * a + b - c - 0.1, abs=1e-12)
        expected = 2 * a * ga * np.array([2, 1, 1]) + gb - gc
        assert np.allclose([fx, fy, fz], expected, atol=1e-10)


def test_sympy_differentiates_through_other_functions(data):
    (eq,), _ = parse(f"min(fourier({data['cos']}), x^2 + y^2 + z^2 - 1) = 0")
    assert isinstance(eq, Equation)
    grad = kernel.gradient(eq.expr)
    assert all(g.has(spec.FourierGradient) for g in grad)
    assert sympy.diff(spec.term(eq.expr.atoms(spec.Fourier).pop().spec), X).func is spec.FourierGradient


def test_new_data_in_the_same_file_needs_no_recompile(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, np.ones((4, 4, 4)))
    k1, p1 = compile_text(f"fourier({path}, box=-1:1) = 0.5")
    count = kernel.compile_count
    os.utime(path, ns=(1, 1))  # an older file first: the cache key is path, mtime and size
    np.save(path, 3 * np.ones((6, 5, 4)))
    k2, p2 = compile_text(f"fourier({path}, box=-1:1) = 0.5")
    assert kernel.compile_count == count and k2.surface is k1.surface
    assert k1.surface(0.1, 0.2, 0.3, p1)[0] == pytest.approx(0.5)
    assert k2.surface(0.1, 0.2, 0.3, p2)[0] == pytest.approx(2.5)
    assert k2.gradient_bound == pytest.approx(0.0, abs=1e-9)


def test_gradient_bound_on_the_kernel(data):
    assert compile_text(f"2 fourier({data['cos']}) = 0.1")[0].gradient_bound == pytest.approx(
        2 * series.series(data["cos"]).gradient_bound
    )
    assert compile_text(f"fourier({data['cos']}) + x = 0")[0].gradient_bound is None


# ---- rendering ----------------------------------------------------------------------------------

VIEW = dict(width=48, height=48, eye=(7.0, 5.0, 9.0), look_at=(0, 0, 0), fov=40)


@pytest.mark.parametrize("mode", ["direct", "spline"])
def test_a_band_limited_field_renders_like_its_equation(data, mode):
    exact = fsurf.render("cos(x) + cos(y) + cos(z) = 0", bounds=(-3, 3), **VIEW)
    r = fsurf.render(f"fourier({data['cos']}, eval={mode}) = 0", bounds=(-3, 3), **VIEW)
    assert (r.hit == exact.hit).all() and r.hit.mean() > 0.3
    size = 6 * np.sqrt(3)
    assert np.abs(r.depth[r.hit] - exact.depth[exact.hit]).max() < 1e-6 * size


def test_periodic_data_tiles_an_unbounded_scene(data):
    view = dict(VIEW, eye=(2.0, 1.0, 9.0), look_at=(0.5, 0.3, 0))
    exact = fsurf.render("cos(x) + cos(y) + cos(z) = 0.5", bounds=None, **view)
    r = fsurf.render(f"fourier({data['cos']}) = 0.5", bounds=None, **view)
    both = r.hit & exact.hit
    assert both.mean() > 0.9 and (r.hit == exact.hit).mean() > 0.99
    assert np.median(np.abs(r.depth[both] - exact.depth[both])) < 1e-6 * 9


def exact_octahedron_distance(p):
    """The Euclidean distance from points to the surface |x| + |y| + |z| = 1 (Quílez's closed form)."""
    p = np.abs(p)
    m = p.sum(axis=-1) - 1
    q = np.where((3 * p[:, 0] < m)[:, None], p, np.nan)
    q = np.where(((3 * p[:, 1] < m) & np.isnan(q[:, 0]))[:, None], p[:, [1, 2, 0]], q)
    q = np.where(((3 * p[:, 2] < m) & np.isnan(q[:, 0]))[:, None], p[:, [2, 0, 1]], q)
    k = np.clip(0.5 * (q[:, 2] - q[:, 1] + 1), 0, 1)
    corner = np.sqrt(q[:, 0] ** 2 + (q[:, 1] - 1 + k) ** 2 + (q[:, 2] - k) ** 2)
    return np.abs(np.where(np.isnan(q[:, 0]), m / np.sqrt(3), corner))


def test_the_octahedron_distance_field(data):
    view = dict(width=64, height=64, bounds=(-1.5, 1.5), eye=(3.0, 2.2, 4.0), look_at=(0, 0, 0), fov=35)
    spacing = 3 / 31
    full = fsurf.render(f"fourier({data['oct']}) = 0", **view)
    distance = exact_octahedron_distance(full.position[full.hit])
    assert full.hit.mean() > 0.1
    assert (distance < 0.1 * spacing).mean() > 0.9  # 93% of hit pixels at 96 px; the rest near edges
    paper = fsurf.render(f"fourier({data['oct']}, terms=125, select=lowest) = 0", **view)  # the paper's 125 terms
    assert paper.hit.mean() > 0.1
    assert paper.kernel.fourier[0].prepared.terms == 125


def test_a_spline_scene_is_proven_from_its_coefficients_hulls(data):
    """The certified marcher on a sampled field: with the brick pyramid's bounds its cells are culled and
    proven monotone, so a ray needs about 1.3 interval evaluations of its own at 48² (9.6 with the Lipschitz
    bound alone, which left more hits decided as touches, up to 4 tol off), it finds the hits the robust
    marcher finds, and every proven one within tol of robust's."""
    view = dict(width=48, height=48, bounds=(-1.5, 1.5), eye=(3.0, 2.2, 4.0), look_at=(0, 0, 0), fov=35)
    text = f"fourier({data['oct']}) = 0"
    certified = fsurf.render(text, method="certified", **view)
    robust = fsurf.render(text, method="robust", **view)
    stats = certified.stats
    own = stats["interval_evals_per_ray_mean"] - stats["shared_interval_evals_per_ray_mean"]
    assert own < 3.0, f"{own:.2f} interval evaluations a ray of its own"
    assert stats["unproven_fraction"] == 0.0
    assert stats["decided_fraction"] < 0.01  # touches at the silhouette, told apart at tol
    assert np.array_equal(certified.hit, robust.hit) and certified.hit.mean() > 0.1
    proven = certified.hit & (certified.proof == PROVEN)
    tol = certified.scene.march_settings().tol
    assert np.abs(certified.depth[proven] - robust.depth[proven]).max() < 2 * tol


def test_an_unbounded_scene_needs_a_box(data):
    with pytest.raises(FsurfError, match="no box and the scene is unbounded"):
        fsurf.render(f"fourier({data['random']}) = 0", bounds=None, width=8, height=8)


# ---- files ------------------------------------------------------------------------------------------


def bad_files(folder):
    """name → (path, what the error says)."""
    cases = {}

    def npy(name, array, **kw):
        np.save(folder / name, array, **kw)
        return folder / name

    cases["missing"] = (folder / "nothing.npy", "No such file")
    cases["folder"] = (folder, "is a folder")
    (folder / "text.npy").write_text("1 2 3\n")
    cases["not numpy"] = (folder / "text.npy", "not a NumPy .npy or .npz file")
    cases["2-D"] = (npy("flat.npy", np.zeros((4, 4))), "2-D array")
    cases["one sample"] = (npy("thin.npy", np.zeros((4, 1, 4))), "at least 2 samples")
    cases["complex"] = (npy("complex.npy", np.zeros((2, 2, 2), complex)), "complex numbers")
    cases["strings"] = (npy("str.npy", np.full((2, 2, 2), "a")), "not real numbers")
    cases["pickled"] = (npy("obj.npy", np.full((2, 2, 2), None, dtype=object), allow_pickle=True), "Python objects")
    nan = np.zeros((3, 3, 3))
    nan[1, 2, 0] = np.nan
    nan[2, 2, 2] = np.inf
    cases["nan"] = (npy("nan.npy", nan), "2 NaN or infinite values (the first at (1, 2, 0))")
    with open(folder / "huge.npy", "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False, "shape": (1 << 14,) * 3})
    cases["too large"] = (folder / "huge.npy", "too large for memory")
    buffer = io.BytesIO()
    np.save(buffer, np.zeros((8, 8, 8)))
    (folder / "cut.npy").write_bytes(buffer.getvalue()[:300])
    cases["truncated"] = (folder / "cut.npy", "damaged")
    np.savez(folder / "nodata.npz", values=np.zeros((2, 2, 2)))
    cases["npz without data"] = (folder / "nodata.npz", "no array named 'data' (it holds values)")
    np.savez(folder / "badbox.npz", data=np.zeros((2, 2, 2)), box=np.zeros(4))
    cases["npz bad box"] = (folder / "badbox.npz", "box must be lo, hi or three pairs")
    np.savez(folder / "flatbox.npz", data=np.zeros((2, 2, 2)), box=np.array([1.0, 1.0]))
    cases["npz empty box"] = (folder / "flatbox.npz", "box needs min < max")
    (folder / "bad.npz").write_bytes(b"PK\x03\x04 not really a zip")
    cases["damaged npz"] = (folder / "bad.npz", "damaged")
    return cases


def test_every_bad_file_gives_one_clear_error(tmp_path):
    for name, (path, message) in bad_files(tmp_path).items():
        with pytest.raises(FsurfError) as info:
            files.load(str(path))
        assert message in info.value.message, name
        with pytest.raises(FsurfError) as info:  # and in an equation, pointed at the file name
            parse(f'fourier("{path}", box=-1:1) = 0')
        assert message in info.value.message and info.value.column == 9, name


def test_npz_box_and_periodic_are_defaults(tmp_path, data):
    term = series.series(data["cos"])
    assert term.box == ((-np.pi, np.pi),) * 3 and term.prepared.periodic
    assert not series.series(data["cos"], periodic=False, box=(0, 1)).prepared.periodic


# ---- syntax -----------------------------------------------------------------------------------------


def test_every_fourier_syntax_form(data, monkeypatch):
    monkeypatch.chdir(os.path.dirname(data["cos"]))
    forms = {
        "fourier(cos.npz)": {},
        'fourier("cos.npz")': {},
        "fourier(cos.npz, box=-1:1)": {"box": ((-1, 1),) * 3},
        "fourier(cos.npz, box=-1:1, 0:2, -pi:pi, periodic=false)": {
            "box": ((-1, 1), (0, 2), (-np.pi, np.pi)),
            "periodic": False,
        },
        "fourier(cos.npz, box=(-1:1, 0:2, 0:3), terms=125, select=lowest)": {
            "box": ((-1, 1), (0, 2), (0, 3)),
            "terms": 125,
            "select": "lowest",
        },
        "fourier(cos.npz, periodic=true, eval=spline, upsample=3, damping=lanczos)": {
            "periodic": True,
            "eval_mode": "spline",
            "upsample": 3,
            "damping": "lanczos",
        },
        "fourier(cos.npz, eval=direct, terms=2*5)": {"eval_mode": "direct", "terms": 10},
    }
    for text, fields in forms.items():
        (eq,), _ = parse(f"{text} = 0.1")
        (node,) = eq.expr.atoms(spec.Fourier)
        asked = node.spec
        assert asked.file == os.path.abspath("cos.npz"), text
        for key, value in fields.items():
            assert np.allclose(getattr(asked, key), value) if key == "box" else getattr(asked, key) == value, text
    for text in (
        "fourier(cos.npz) + 0.05 sin(8x) = 0",
        "min(fourier(cos.npz), x^2 + y^2 + z^2 - 1) = 0",
        "2 fourier(cos.npz)^2 = fourier(oct.npz)",
        "s := fourier(cos.npz); s - 1",
    ):
        parse(text)


FOURIER_ERRORS = {
    "fourier()": ("fourier takes a file first", 9),
    "fourier(cos.npz x)": ("options follow the file after a comma", 17),
    "fourier(cos.npz, )": ("fourier options are key=value", 18),
    "fourier(cos.npz, box=)": ("missing operand after '='", 22),
    "fourier(cos.npz, boxx=-1:1)": ("unknown fourier option 'boxx' — did you mean 'box'?", 18),
    "fourier(cos.npz, box=1:2, box=1:2)": ("'box' is given twice", 27),
    "fourier(cos.npz, box=1:2, 3:4)": ("box takes one range or three (x, y, z), got 2", 18),
    "fourier(cos.npz, box=2:1)": ("box needs min < max", 22),
    "fourier(cos.npz, box=3)": ("box takes ranges lo:hi", 18),
    "fourier(cos.npz, 1:2)": ("a range here must follow box=", 18),
    "fourier(cos.npz, periodic=ture)": ("periodic is true or false — did you mean 'true'?", 27),
    "fourier(cos.npz, select=lowest)": ("give terms=K too", 18),
    "fourier(cos.npz, terms=0)": ("terms must be a whole number", 24),
    "fourier(cos.npz, terms=1:2)": ("terms takes one value, not a range", 24),
    "fourier(cos.npz, eval=fast)": ("eval is spline or direct", 23),
    "fourier(cos.npz, eval=direct, upsample=2)": ("upsample is for eval=spline", 31),
    "fourier(nothing.npy)": ("cannot read 'nothing.npy'", 9),
    "fourier + x": ("'fourier' is a function", 1),
    "fourier := 2": ("'fourier' is a built-in function and cannot be redefined", 1),
    "fourier(u) := u": ("'fourier' is a built-in function and cannot be redefined", 1),
}


@pytest.mark.parametrize("text", FOURIER_ERRORS)
def test_fourier_syntax_errors(data, monkeypatch, text):
    monkeypatch.chdir(os.path.dirname(data["cos"]))
    message, column = FOURIER_ERRORS[text]
    with pytest.raises(FsurfError) as info:
        parse(text)
    assert message in info.value.message
    assert (info.value.line, info.value.column) == (1, column)
    assert "^" in str(info.value)


# ---- fsurf sample -------------------------------------------------------------------------------------


def fsurf_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "fsurf", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_fsurf_sample_writes_data_box_and_periodic(tmp_path):
    r = fsurf_cli("sample", "a := 2; x + a y", "--grid", "4x3x2", "--bounds", "-1:1, 0:3, 0:1", "--periodic",
                  "-o", "xy.npz", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    with np.load(tmp_path / "xy.npz") as f:
        assert f["data"].shape == (4, 3, 2) and bool(f["periodic"])
        assert np.allclose(f["box"], [(-1, 1), (0, 3), (0, 1)])
        assert np.allclose(f["data"][:, 0, 0], [-1, -0.5, 0, 0.5])  # N samples per period
        assert np.allclose(f["data"][0, :, 0], [-1, 1, 3])
    r = fsurf_cli("sample", "x", "--grid", "3", "--bounds", "-1:1", "-o", "x.npy", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert np.allclose(np.load(tmp_path / "x.npy")[:, 0, 0], [-1, 0, 1])  # both ends included
    r = fsurf_cli("sample", "sqrt(x)", "--grid", "4", "--bounds", "-1:1", "-o", "bad.npz", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("error:") and "Traceback" not in r.stderr
    assert "undefined or infinite" in r.stderr and not (tmp_path / "bad.npz").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.npy", "xy.npz"]  # no temporary files left
