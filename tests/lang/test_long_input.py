"""Long and deep input: linear-time parsing, a stated nesting limit, and sympy built once per sum.

Sums and products are n-ary in the grammar, so a pasted polynomial of
thousands of terms is a flat list; nesting (calls, powers, signs, brackets)
deeper than MAX_NESTING is refused in one sentence before anything recursive
walks it, and definitions that would expand past what sympy can walk are
refused where they are used.
"""

import random
import time

import pytest
import sympy

from fsurf.errors import FsurfError
from fsurf.lang import canonical, plain
from fsurf.lang.parse import MAX_DEPTH, MAX_NESTING, parse
from fsurf.lang.statements import Env
from fsurf.symbols import COORDINATES, X, Y, Z


def polynomial(terms: int, degree: int = 12, seed: int = 1) -> str:
    """A pasted polynomial: `terms` random monomials of degree ≤ `degree`, like 3*x^2*y^4*z (repeats allowed)."""
    rng = random.Random(seed)
    out = []
    for _ in range(terms):
        d = rng.randint(0, degree)
        i = rng.randint(0, d)
        j = rng.randint(0, d - i)
        k = d - i - j
        powers = [f"{v}^{e}" if e > 1 else v for v, e in zip("xyz", (i, j, k), strict=True) if e]
        parts = [str(rng.randint(1, 9)), *powers]
        out.append(("-" if rng.random() < 0.3 else "+") + " " + "*".join(parts))
    return " ".join(out).lstrip("+ ") + " = 1"


def expected(text: str) -> dict:
    """The same polynomial's coefficients, summed from the text with no parser: {(i, j, k): coefficient}."""
    lhs = text.split("=")[0]
    total: dict = {(0, 0, 0): -1}
    sign = 1
    for token in lhs.split():
        if token in "+-":
            sign = -1 if token == "-" else 1
            continue
        coefficient, powers = sign, [0, 0, 0]
        for factor in token.split("*"):
            base, _, power = factor.partition("^")
            if base.isdigit():
                coefficient *= int(base)
            else:
                powers["xyz".index(base)] += int(power or 1)
        total[tuple(powers)] = total.get(tuple(powers), 0) + coefficient
    return {k: v for k, v in total.items() if v}


@pytest.mark.parametrize("prefix", ["", "sin(0) + "])
@pytest.mark.parametrize("terms", [1, 2, 250, 2000])
def test_a_long_polynomial_parses_to_the_same_expression(terms, prefix):
    text = polynomial(terms)
    (equation,), _ = parse(prefix + text)
    assert sympy.Poly(equation.expr, *COORDINATES).as_dict() == expected(text)


def test_the_issue_sums_parse():
    """The issue's cases: 250 terms, 1 + 2 + … + 400 = x (both were RecursionError tracebacks)."""
    (equation,), _ = parse(" + ".join("3*x^2*y^4*z + 7*y^3*z^2".split(" + ") * 125) + " = 0")
    assert equation.expr == 375 * X**2 * Y**4 * Z + 875 * Y**3 * Z**2
    (equation,), _ = parse(" + ".join(str(k) for k in range(1, 401)) + " = x")
    assert equation.expr == 80200 - X


@pytest.mark.parametrize("prefix", ["", "sin(0) + "])  # the scanner, and the grammar (a call is not plain text)
def test_parsing_is_linear_in_the_length(prefix):
    """Twenty times the terms take about twenty times as long (quadratic would be four hundred)."""
    parse("sin(x) = 1")  # the parser is built once per process

    def seconds(n):
        text = prefix + polynomial(n)
        best = float("inf")
        for _ in range(3):
            start = time.process_time()
            parse(text)
            best = min(best, time.process_time() - start)
        return best

    small, large = seconds(100), seconds(2000)
    assert large < 60 * small, (small, large)


def test_ten_thousand_terms_parse_in_seconds():
    """The issue's target is under a second (0.13 s of CPU here under load); the shared test machine gets a margin."""
    text = polynomial(10_000)
    assert plain.equation(text, Env()) is not None  # fsurf.lang.plain's scanner reads it, not the grammar
    start = time.process_time()
    (equation,), _ = parse(text)
    assert time.process_time() - start < 3
    assert len(equation.expr.args) > 400  # degree 12: at most 455 distinct monomials


def test_monomials_are_the_canonical_mul():
    """The fast path builds exactly what sympy.Mul would: same args, same order, same hash."""
    rng = random.Random(7)
    pool = [*COORDINATES, *(c**k for c in COORDINATES for k in (2, 3, 7))]
    pool += [sympy.Integer(n) for n in (-2, -1, 0, 1, 3)] + [sympy.Rational(1, 2), sympy.Rational(-4, 6)]
    for _ in range(2000):
        factors = [rng.choice(pool) for _ in range(rng.randint(1, 6))]
        fast, slow = canonical.monomial(factors), sympy.Mul(*factors)
        assert fast == slow and fast.args == slow.args and type(fast) is type(slow) and hash(fast) == hash(slow)
    assert canonical.monomial([X, sympy.sin(Y)]) is None


def test_polynomial_sums_are_the_canonical_add():
    rng = random.Random(8)
    pool = [*COORDINATES, *(c**k for c in COORDINATES for k in (2, 3))]
    pool += [sympy.Integer(n) for n in (-2, -1, 0, 1, 3)] + [sympy.Rational(1, 2)]
    for _ in range(1000):
        terms = [canonical.monomial([rng.choice(pool) for _ in range(3)]) for _ in range(rng.randint(1, 8))]
        if rng.random() < 0.2:
            terms.append(sympy.sin(X))  # not a polynomial: sympy's Add does it
        fast, slow = canonical.polynomial_sum(terms), sympy.Add(*terms)
        assert fast == slow and fast.args == slow.args and type(fast) is type(slow) and hash(fast) == hash(slow)


@pytest.mark.parametrize(
    "make",
    [
        lambda d: "sin(" * d + "x" + ")" * d + " = y",
        lambda d: "-" * d + "x = y",
        lambda d: "+" * d + "x = y",
        lambda d: "(" * d + "x" + ")" * d + " = y",
        lambda d: "x" + "^x" * d + " = y",
        lambda d: "min(x, " * d + "y" + ")" * d + " = z",
        lambda d: "(" * d + "x" + ")*y" * d + " = 1",
    ],
    ids=["calls", "minus", "plus", "brackets", "powers", "min", "products"],
)
def test_nesting_deeper_than_the_limit_is_one_sentence(make):
    for depth in (MAX_NESTING + 1, 3000):
        with pytest.raises(FsurfError) as err:
            parse(make(depth))
        message = str(err.value)
        assert f"deeper than {MAX_NESTING} levels" in message and message.count("\n") == 2  # the line, the caret


def test_nesting_at_the_limit_parses():
    (equation,), _ = parse("sin(" * (MAX_NESTING - 1) + "x" + ")" * (MAX_NESTING - 1) + " = y")
    assert equation.expr.count(sympy.sin) == MAX_NESTING - 1


def test_definitions_that_nest_too_deep_are_refused_where_used():
    text = "g0 := x; " + "".join(f"g{i + 1} := sin(g{i}); " for i in range(MAX_DEPTH + 5)) + "g1 = y"
    with pytest.raises(FsurfError) as err:
        parse(text)
    assert f"deeper than {MAX_DEPTH} levels" in str(err.value)
    assert err.value.column > 1  # at the definition that went too deep


def test_definitions_that_double_are_refused_not_walked():
    """f(u) := u + sin(u) applied to itself 60 times is 2^60 nodes as a tree: refused at once, not a hang."""
    text = "f(u) := u + sin(u); " + "f(" * 60 + "x" + ")" * 60 + " = y"
    start = time.process_time()
    with pytest.raises(FsurfError) as err:
        parse(text)
    assert "operations, more than fsurf compiles" in str(err.value)
    assert time.process_time() - start < 5
    text = "g0 := x; " + "".join(f"g{i + 1} := g{i}^2 + g{i}; " for i in range(60)) + "g60 = y"
    with pytest.raises(FsurfError):
        parse(text)


def test_a_long_plain_polynomial_reaches_a_scene_without_lark(monkeypatch, tmp_path):
    """Scenes read text through the meaning cache, which keys a text by lark's tree: seconds for 10,000
    terms. A long plain polynomial goes to fsurf.lang.plain instead, with the same equation."""
    from fsurf.lang import grammar, meaning
    from fsurf.scene import scene_from_text

    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    text = polynomial(10_000)
    expected = parse(text)[0][0].expr

    def no_lark():
        raise AssertionError("lark's parser was asked for a plain polynomial")

    monkeypatch.setattr(meaning, "_parser", no_lark)
    monkeypatch.setattr(grammar, "_parser", no_lark)
    assert scene_from_text(text).equation.expr == expected


def test_a_plain_polynomial_read_from_a_table_skips_lark_however_short(monkeypatch, tmp_path):
    """A plain polynomial of numbers with more monomials than fsurf.kernels.surface.LONG_POLYNOMIAL_TERMS gets
    table kernels and no render plan, so the meaning cache's key (lark's tree) would cost its first image for
    nothing: it goes to the scanner. One with fewer monomials, or with a parameter, keeps its key and its plan."""
    from fsurf.kernels import surface
    from fsurf.lang import grammar, meaning, plain
    from fsurf.scene import scene_from_text

    assert plain.TABLE_TERMS == meaning.TABLE_TERMS == surface.LONG_POLYNOMIAL_TERMS
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    asked = []
    real = grammar._parser

    def counted():
        asked.append(1)
        return real()

    monkeypatch.setattr(meaning, "_parser", counted)
    monkeypatch.setattr(grammar, "_parser", counted)
    table = polynomial(200, seed=31)
    assert len(table) < meaning.LONG_PLAIN
    scene = scene_from_text(table)
    assert not asked and getattr(scene.equation, "meaning", None) is None
    expr = scene.equation.expr
    assert surface.is_long_polynomial(expr) and surface.numeric_terms(expr) is not None
    env = parse("a := 2")[1]  # a parameter the scanner reads from the Env
    for text in (polynomial(6, seed=32), polynomial(200, seed=33).replace(" = 1", " + a x = 1")):
        asked.clear()
        scene = scene_from_text(text, env)
        assert asked and getattr(scene.equation, "meaning", None) is not None, text[:40]
    shortest = " + ".join(f"x^{i}" for i in range(surface.LONG_POLYNOMIAL_TERMS + 1)) + " = 1"
    assert len(shortest) > meaning.PLAIN_TABLE_CHARS  # no text this short holds a table's worth of monomials
