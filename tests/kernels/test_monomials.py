"""Long polynomials: a table of monomials in p (numeric coefficients) or code linear in their number (parameters).

The table's evaluators must agree with sympy on F and its gradient, the
interval evaluator must enclose every value it bounds, every long numeric
polynomial must share one kernel (so a new one compiles nothing), and the
generated code for a long polynomial with parameters must stay linear in its
number of terms.
"""

import math
import random
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy

import fsurf
from fsurf.kernels import cache, interval, monomials, surface
from fsurf.lang.parse import parse
from fsurf.symbols import COORDINATES, X, Y, Z

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lang"))
from test_long_input import polynomial  # noqa: E402


def random_polynomial(rng: random.Random, terms: int, degree: int) -> sympy.Expr:
    total = sympy.Integer(0)
    for _ in range(terms):
        i, j, k = (rng.randint(0, degree) for _ in range(3))
        total += sympy.Rational(rng.randint(-90, 90), rng.randint(1, 9)) * X**i * Y**j * Z**k
    return total


def exact(expr, point):
    values = dict(zip(COORDINATES, (sympy.Rational(v) for v in point), strict=True))
    return [float(e.xreplace(values)) for e in (expr, *(sympy.diff(expr, c) for c in COORDINATES))]


@pytest.mark.parametrize("seed", range(6))
def test_the_table_evaluates_f_and_its_gradient(seed):
    rng = random.Random(seed)
    expr = random_polynomial(rng, rng.choice([1, 2, 5, 40]), rng.choice([1, 3, 12, 20])) + rng.choice([0, 3])
    terms = monomials.terms_of(sympy.expand(expr))
    block = monomials.table(terms)
    p = np.concatenate([[1.0], block])
    for point in np.random.default_rng(seed).uniform(-1.2, 1.2, (8, 3)):
        got = monomials._evaluate(p, 1, *point)
        want = exact(expr, point)
        scale = 1 + sum(abs(float(c)) * 1.2 ** sum(e) for e, c in terms) * 30
        assert np.allclose(got, want, rtol=1e-12, atol=1e-13 * scale), (got, want)


@pytest.mark.parametrize("seed", range(4))
def test_the_interval_table_encloses_what_it_bounds(seed):
    rng = random.Random(100 + seed)
    expr = sympy.expand(random_polynomial(rng, 30, 8) - 2)
    p = np.concatenate([[1.0], monomials.table(monomials.terms_of(expr))])
    gen = np.random.default_rng(seed)
    for _ in range(10):
        lo = gen.uniform(-1.5, 1.0, 3)
        hi = lo + gen.uniform(0, 0.6, 3)
        bounds = monomials._ievaluate(p, 1, *((a, b) for a, b in zip(lo, hi, strict=True)))
        for point in gen.uniform(lo, hi, (40, 3)):
            for value, (a, b) in zip(monomials._evaluate(p, 1, *point), bounds, strict=True):
                assert a <= value <= b


def test_every_long_numeric_polynomial_shares_one_kernel():
    """A new long polynomial compiles nothing: its kernel's code is the same, its monomials are data in p."""
    first, second = (parse(polynomial(300, seed=s))[0][0] for s in (1, 2))
    assert first.expr != second.expr
    a = surface.generate_source(first.expr, (), first.text)[0]
    b = surface.generate_source(second.expr, (), second.text)[0]
    assert cache.digest(a) == cache.digest(b)
    assert len(a.splitlines()) < 30  # whatever the number of terms
    ka = surface.compile_surface(first.expr, (), first.text)
    compiled = surface.compile_count
    kb = surface.compile_surface(second.expr, (), second.text)
    assert surface.compile_count == compiled and kb.surface is ka.surface
    pa, pb = ka.parameter_array({}), kb.parameter_array({})
    for point in ((0.3, -0.2, 0.5), (1.1, 0.7, -0.9)):
        assert kb.surface(*point, pb)[0] == pytest.approx(exact(second.expr, point)[0], rel=1e-12)
        assert ka.surface(*point, pa)[0] == pytest.approx(exact(first.expr, point)[0], rel=1e-12)
    source = interval.generate_source(second.expr, None, (), second.text)
    assert "ipolynomial_eval" in source and cache.digest(source) == cache.digest(
        interval.generate_source(first.expr, None, (), first.text)
    )


def test_a_long_polynomial_with_a_parameter_is_code_linear_in_its_terms():
    sizes = []
    for n in (60, 240):
        text = "a := 0.5; " + polynomial(n, seed=n).replace(" = 1", " + a x^3 y = 1")
        equation = parse(text)[0][-1]
        source, operations = surface.generate_source(equation.expr, equation.parameters, equation.text)
        assert "polynomial_eval" not in source and "c0 = " in source  # the coefficient with a, computed from p
        code = [line for line in source.splitlines() if not line.startswith("#")]
        assert max(len(line) for line in code) < 100 * surface.SUM_CHUNK  # sums are split into lines
        sizes.append((len(equation.expr.args), operations))
        kernel = surface.compile_surface(equation.expr, equation.parameters, equation.text)
        p = kernel.parameter_array({"a": 0.5})
        expr = equation.expr.xreplace({sympy.Symbol("a", real=True): sympy.Rational(1, 2)})
        for point in ((0.3, -0.2, 0.5), (-1.1, 0.4, 0.9)):
            assert np.allclose(kernel.surface(*point, p), exact(expr, point), rtol=1e-12, atol=1e-9)
    (n1, ops1), (n2, ops2) = sizes
    assert ops2 / ops1 < 1.5 * n2 / n1  # operations grow with the terms, not faster


def test_a_long_polynomial_renders_and_its_gradient_is_fast():
    equation = parse(polynomial(250))[0][0]
    grad = surface.gradient(equation.expr)  # read off the monomials, not sympy.diff
    assert sympy.expand(grad[0] - sympy.diff(equation.expr, X)) == 0
    r = fsurf.render(polynomial(250), width=32, height=32, bounds=(-1.5, 1.5))
    assert r.kernel.tables and np.isfinite(r.rgba).all()
    assert "monomials" in r.stats["solver"]


def test_the_tables_along_ray_matches_the_generated_one():
    """The polynomial solver's coefficients read from the table agree with the code generated for the same F."""
    from fsurf.kernels import polynomial as poly

    equation = parse(polynomial(40, degree=6, seed=3))[0][0]
    terms = surface.monomials(equation.expr)
    table = poly.compile_table(equation.expr, equation.text)
    generated = cache.load_generated(poly.generate_source(equation.expr, terms, (), equation.text)[0], "poly")
    p = surface.compile_surface(equation.expr, (), equation.text).parameter_array({})
    assert table.degree == 6 and table.monomials == len(terms)
    for ray in np.random.default_rng(4).uniform(-1.5, 1.5, (6, 6)):
        a, b = np.empty(7), np.empty(7)
        size_a, size_b = table.along_ray(*ray, p, a), generated.along_ray(*ray, p, b)
        assert size_a == pytest.approx(size_b, rel=1e-12)
        assert np.allclose(a, b, rtol=0, atol=1e-13 * size_b)


def test_the_table_path_draws_the_image_the_generated_code_draws(monkeypatch):
    """Same F, rendered from its table and from generated code (the table path switched off): the same surface."""
    text = polynomial(40, degree=6, seed=5)
    kwargs = dict(width=24, height=24, bounds=(-1.5, 1.5))
    table = fsurf.render(text, **kwargs)
    from fsurf.kernels import polynomial as poly

    monkeypatch.setattr(surface, "LONG_POLYNOMIAL_TERMS", 10**9)
    for remembered in (surface._generated, poly._generated, poly.compile_polynomial):
        remembered.cache_clear()
    generated = fsurf.render(text, **kwargs)
    for remembered in (surface._generated, poly._generated, poly.compile_polynomial):
        remembered.cache_clear()  # nothing generated without the table stays for the tests after this one
    assert table.kernel.tables and not generated.kernel.tables
    assert "table" in table.stats["solver"] and "table" not in generated.stats["solver"]
    assert table.hit.sum() > 50 and (table.hit == generated.hit).all()
    scale = np.linalg.norm(table.origins[0, 0])  # the eye's distance: the depths' scale
    hit = table.hit
    assert np.abs(table.depth[hit] - generated.depth[hit]).max() < 1e-6 * scale
    assert np.abs(table.normal[hit] - generated.normal[hit]).max() < 1e-6


def test_the_interval_table_holds_the_exact_value_on_a_point_box():
    """A box of one point: the bounds hold F's exact value (exact coefficients, exact point): rounding is outward."""
    equation = parse(polynomial(60, degree=12, seed=8).replace(" = 1", " + 0.1 x y = 1"))[0][0]
    kernel = interval.compile_interval(equation.expr, (), equation.text)
    p = surface.compile_surface(equation.expr, (), equation.text).parameter_array({})
    gen = np.random.default_rng(9)
    for point in gen.uniform(-1.3, 1.3, (12, 3)):
        bounds = kernel(*(v for v in point for _ in (0, 1)), p)
        pairs = zip(bounds[::2], bounds[1::2], strict=True)
        for (lo, hi), value in zip(pairs, exact_values(equation.expr, point), strict=True):
            assert lo <= value <= hi and hi - lo <= 1e-9 * (1 + abs(value))


def exact_values(expr, point):
    """F and ∇F at `point`, exactly (rationals), compared as rationals would round: returned as sympy Rationals."""
    values = dict(zip(COORDINATES, (sympy.Rational(float(v)) for v in point), strict=True))
    return [e.xreplace(values) for e in (expr, *(sympy.diff(expr, c) for c in COORDINATES))]


def test_the_polynomial_solver_still_applies_where_it_did():
    """A long polynomial with a parameter keeps its generated along_ray; a numeric one reads the table; both solve."""
    from fsurf.kernels import polynomial as poly

    text = polynomial(40, degree=6, seed=3)
    for source, parameters in ((text, ()), ("a := 2; " + text.replace(" = 1", " + a x y = 1"), ("a",))):
        equation = parse(source)[0][-1]
        plan = poly.plan(equation.expr, parameters, equation.text, method="robust", enabled=True)
        assert plan.surface is not None and plan.reason.startswith("polynomial (degree 6")
        assert ("table" in plan.reason) == (not parameters)
        assert ("along_eval" in plan.surface.source) == (not parameters)


def test_the_tables_along_ray_is_within_its_stated_rounding():
    """Every coefficient along a ray is within solver.rounding() × the returned size of the exact one.

    The exact expansion uses the table's own doubles (coefficients, base point,
    direction) in rational arithmetic, so only the kernel's rounding is measured;
    mixed signs and a base point far from the box's centre make it cancel.
    """
    from fsurf.kernels import polynomial as poly

    rng = random.Random(11)
    s = sympy.Symbol("s")
    for degree, terms in ((12, 300), (8, 60)):
        expr = sympy.expand(random_polynomial(rng, terms, degree // 3) + 7 * X ** (degree - 1) * Y - 3 * Z**degree)
        table = poly.compile_table(expr)
        assert table.degree == degree and table.rounding() < 1e-13
        p = surface.compile_surface(expr).parameter_array({})
        for ray in np.random.default_rng(degree).uniform(-2.0, 2.0, (4, 6)):
            c = np.empty(degree + 1)
            size = table.along_ray(*ray, p, c)
            b, d = [sympy.Rational(float(v)) for v in ray[:3]], [sympy.Rational(float(v)) for v in ray[3:]]
            line = {v: bv + s * dv for v, bv, dv in zip(COORDINATES, b, d, strict=True)}
            stored = sum(
                sympy.Rational(float(value)) * X**i * Y**j * Z**k for (i, j, k), value in monomials.terms_of(expr)
            )
            want = sympy.Poly(sympy.expand(stored.xreplace(line)), s).all_coeffs()[::-1]
            want += [0] * (degree + 1 - len(want))
            error = max(abs(sympy.Rational(float(got)) - w) for got, w in zip(c, want, strict=True))
            assert error <= table.rounding() * size, (float(error), table.rounding() * size)


def test_every_long_numeric_polynomial_shares_one_certified_kernel():
    """The certified marcher's pruned kernels read the table too: a new long polynomial compiles none of them,
    and their bounds of F and of ∇F·d hold every value sampled in the box."""
    from fsurf.kernels import pruned

    first, second = (parse(polynomial(200, seed=s))[0][0] for s in (21, 22))
    a, b = (pruned.generate_source(e.expr, (), e.text) for e in (first, second))
    assert first.expr != second.expr and cache.digest(a.source) == cache.digest(b.source)
    assert "ipolynomial_value" in a.source and len(a.source.splitlines()) < 50
    kernels = pruned.compile_pruned(second.expr, (), second.text)
    point = surface.compile_surface(second.expr, (), second.text)
    p = point.parameter_array({})
    c, o = np.zeros(kernels.choices, np.int8), np.zeros(kernels.choices, np.int8)
    gen = np.random.default_rng(23)
    straddled = 0
    for _ in range(40):
        lo = gen.uniform(-1.4, 1.2, 3)
        hi = lo + gen.uniform(0, 0.3, 3)
        d = gen.normal(size=3)
        dlo, dhi = d - 0.05, d + 0.05
        box = [v for pair in zip(lo, hi, strict=True) for v in pair]
        vlo, vhi = kernels.value(*box, p, c, o)
        flo, fhi, slo, shi = kernels.slope(*box, *(v for pair in zip(dlo, dhi, strict=True) for v in pair), p, c, o)
        assert (vlo, vhi) == (flo, fhi)  # F's bounds: the same Horner steps with and without the gradient
        straddled += flo <= 0.0 <= fhi
        for xyz in gen.uniform(lo, hi, (30, 3)):
            f, fx, fy, fz = point.surface(*xyz, p)[:4]
            assert vlo <= f <= vhi
            if flo <= 0.0 <= fhi:
                for dd in gen.uniform(dlo, dhi, (3, 3)):
                    assert slo <= fx * dd[0] + fy * dd[1] + fz * dd[2] <= shi
    assert straddled >= 5  # the slope's bounds were tested, not only skipped


def test_the_interval_tables_rounding_is_outward_without_nextafter():
    """`below`/`above` bound a double at least as far out as nextafter does, and not far beyond: at every
    scale, at powers of two, subnormals and zero; infinite and NaN ends as nextafter leaves them."""
    values = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.0, -1.0, 0.75, 2.0**-1022, 2.0**1023]
    values += [1.7976931348623157e308, -1.7976931348623157e308, math.inf, -math.inf]
    gen = np.random.default_rng(3)
    values += list(gen.normal(size=200) * 10.0 ** gen.integers(-300, 300, 200))
    for v in values:
        lo, hi = monomials.below(v), monomials.above(v)
        with np.errstate(over="ignore"):  # nextafter of the largest double is inf, as it should be
            assert lo <= np.nextafter(v, -np.inf) and hi >= np.nextafter(v, np.inf), v
        if math.isfinite(v) and abs(v) < 1e300:
            assert lo >= np.nextafter(np.nextafter(np.nextafter(v, -np.inf), -np.inf), -np.inf), v
            assert hi <= np.nextafter(np.nextafter(np.nextafter(v, np.inf), np.inf), np.inf), v
    assert math.isnan(monomials.below(math.nan)) and math.isnan(monomials.above(math.nan))


def test_a_table_polynomials_certified_fallback_is_loaded_only_when_a_ray_needs_it():
    """Solved from its table, a polynomial's first image needs the certified marcher only for the rays the solver
    leaves (none, mostly): its pruned kernels and the marcher load then, and answer as the eager ones do."""
    from fsurf.kernels import pruned
    from fsurf.march import frustum, marcher, roots
    from fsurf.render import compiled
    from fsurf.scene import scene_from_text

    text = polynomial(120, seed=41)
    r = fsurf.render(text, width=24, height=24, bounds=(-1.5, 1.5))
    expr = r.kernel.expr
    assert "table" in r.stats["solver"] and r.stats.get("polynomial_fallback_rays", 0) == 0
    assert r.hit.any() and (expr, ()) not in pruned._compiled  # nothing fell back: nothing of certified loaded
    scene = scene_from_text(text)
    _, kernel, chosen, _ = compiled(scene)
    assert isinstance(chosen.interval, marcher._Fallback) and chosen.entries == (roots.ENTRY,)
    origins, directions = r.origins.reshape(-1, 3)[::7], r.directions.reshape(-1, 3)[::7]
    lazy = chosen.certified(origins, directions)  # as roots.march's fallback calls it: (N, 3) rays
    assert (expr, ()) in pruned._compiled
    eager = frustum.march(
        kernel.surface, pruned.compile_pruned(expr), chosen.params, origins, directions, scene.bounds,
        scene.march_settings(),
    )  # fmt: skip
    assert np.isfinite(lazy.t).any() and np.array_equal(lazy.t, eager.t, equal_nan=True)
