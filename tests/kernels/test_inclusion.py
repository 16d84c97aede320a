"""Every inclusion function contains the exact range of its function, and is tight on narrow inputs.

The exact range of f over [lo, hi] is computed apart from floating point:
with exact rationals (fractions) for + − × ÷ and integer powers, and with
mpmath at 256 bits for the rest, from f at the ends, at the critical points
inside (the peaks of sin and cos, the poles of tan, 0 for cosh and abs) and
at the domain's edges, with limits at infinite ends. A result that rounds
to nearest instead of outward, that misses a peak or a pole, or that is
NaN where the function is defined fails. The strategies reach what
renders meet: infinite ends, huge ones (1e300, past where exp, sinh and
cosh overflow), tiny and subnormal ones, and intervals straddling poles,
peaks and domain edges.

Containment alone would pass (−inf, inf) for everything, so narrow inputs
(a few ulps wide) must give results within a few ulps of the exact range.
"""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from mpmath import mp, mpf

from fsurf.kernels import inclusion as iv

PRECISION = 256  # bits for mpmath: far beyond the 53 of a float, so its answers are exact for these comparisons
INF = math.inf
# where functions turn, blow up or stop being defined; and magnitudes where float arithmetic does
SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi, 2 * math.pi, 3 * math.pi / 2]
SPECIAL += [10.5 * math.pi, 1e6 * math.pi, 1e15, 2.0**52, 709.0, 710.0, -745.0, 1e300, -1e300, 1e-300, -1e-300]
SPECIAL += [5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308, INF, -INF]


def nudge(x: float, steps: int) -> float:
    """x moved `steps` ulps (towards +inf when positive)."""
    for _ in range(abs(steps)):
        x = math.nextafter(x, INF if steps > 0 else -INF)
    return x


ENDS = st.one_of(
    st.floats(allow_nan=False),  # anything: huge, tiny, subnormal, infinite
    st.floats(-60, 60),
    st.sampled_from(SPECIAL),
    st.builds(nudge, st.sampled_from(SPECIAL), st.integers(-3, 3)),
)


@st.composite
def turning_points(draw) -> float:
    """The double nearest a peak of sin or cos or a pole of tan, π/2·j + 2π·k for k up to 1e18: where
    the rounding of k·2π could misplace the peak by more than the interval's width."""
    reach = 10 ** draw(st.integers(0, 18))
    k = draw(st.integers(-reach, reach))
    quarter = draw(st.integers(0, 3))
    with mp.workprec(PRECISION + 64):
        return float(mp.pi / 2 * quarter + 2 * mp.pi * k)


@st.composite
def intervals(draw):
    """[lo, hi] with lo ≤ hi, never a single infinity ([inf, inf] holds no real number)."""
    choice = draw(st.integers(0, 4))
    if choice == 4:  # a few ulps, or a little more, about a peak or a pole of the trigonometric functions
        x = draw(turning_points())
        a = nudge(x, -draw(st.integers(0, 3))) - draw(st.sampled_from([0.0, 0.0, 1e-9 * abs(x), 0.01]))
        b = nudge(x, draw(st.integers(0, 3))) + draw(st.sampled_from([0.0, 0.0, 1e-9 * abs(x), 0.01]))
    elif choice == 0:  # an interval straddling a special point, by a little or a lot
        c = draw(st.sampled_from([s for s in SPECIAL if math.isfinite(s)]))
        left = draw(st.one_of(st.floats(0, 1e-6), st.floats(0, 10), st.sampled_from([0.0, INF])))
        right = draw(st.one_of(st.floats(0, 1e-6), st.floats(0, 10), st.sampled_from([0.0, INF])))
        a, b = c - left, c + right
    else:
        a, b = draw(ENDS), draw(ENDS)
    a, b = min(a, b), max(a, b)
    assume(not (a == b and math.isinf(a)))
    return (a, b)


def m(x: float) -> mpf:
    return mpf(x)  # exact: every float is an mpf


def contains(result, exact) -> bool:
    """Whether the float interval `result` holds the exact range (None: the function is defined nowhere there)."""
    if exact is None:
        return True
    lo, hi = result
    return (not math.isnan(lo)) and (not math.isnan(hi)) and m(lo) <= exact[0] and exact[1] <= m(hi)


def span(values) -> tuple:
    values = list(values)
    return (min(values), max(values))


# --- exact ranges of the unary functions ---------------------------------------------------------


def _clip(a, lo, hi):
    """a ∩ [lo, hi] as mpf ends, None when empty."""
    x0, x1 = max(m(a[0]), lo), min(m(a[1]), hi)
    return None if x0 > x1 else (x0, x1)


def _monotone(f, a, lo=-mp.inf, hi=mp.inf):
    """The range of a monotone f over a ∩ [lo, hi]."""
    a = _clip(a, lo, hi)
    return None if a is None else span([f(a[0]), f(a[1])])


def _open(a, lo, hi) -> bool:
    """Whether a meets the open domain (lo, hi): log is undefined at 0 itself, atanh at ±1."""
    return m(a[1]) > lo and m(a[0]) < hi


def _has(a, point) -> bool:
    return m(a[0]) <= point <= m(a[1])


def _periodic(a, f, peaks):
    """sin or cos: full range over a period or more, else the ends and any peak (phase, value) inside."""
    if math.isinf(a[0]) or math.isinf(a[1]):
        return (mpf(-1), mpf(1))
    exponent = max(abs(a[0]), abs(a[1]), 1.0)
    with mp.workprec(PRECISION + int(math.log2(exponent))):  # enough to place a peak next to 1e300
        x0, x1 = m(a[0]), m(a[1])
        if x1 - x0 >= 2 * mp.pi:
            return (mpf(-1), mpf(1))
        values = [f(x0), f(x1)]
        for phase, value in peaks:
            k = mp.ceil((x0 - phase) / (2 * mp.pi))
            if phase + k * 2 * mp.pi <= x1:
                values.append(mpf(value))
        return span(+v for v in values)


def _tan(a):
    if math.isinf(a[0]) or math.isinf(a[1]):
        return (-mp.inf, mp.inf)
    with mp.workprec(PRECISION + int(math.log2(max(abs(a[0]), abs(a[1]), 1.0)))):
        x0, x1 = m(a[0]), m(a[1])
        k = mp.ceil((x0 - mp.pi / 2) / mp.pi)
        if x1 - x0 >= mp.pi or mp.pi / 2 + k * mp.pi <= x1:
            return (-mp.inf, mp.inf)  # a pole inside
        return (+mp.tan(x0), +mp.tan(x1))


def _limit(f, at_inf, at_minus_inf):
    """f with its limits at ±inf (mpmath gives NaN or an error for some)."""

    def g(x):
        if x == mp.inf:
            return mpf(at_inf)
        if x == -mp.inf:
            return mpf(at_minus_inf)
        return f(x)

    return g


def _cbrt(x):
    return mp.sign(x) * mp.cbrt(abs(x)) if x != 0 else mpf(0)


def _cosh(a):
    values = [mp.cosh(m(a[0])), mp.cosh(m(a[1]))] + ([mpf(1)] if _has(a, 0) else [])
    return span(values)


def _abs(a):
    return span([abs(m(a[0])), abs(m(a[1]))] + ([mpf(0)] if _has(a, 0) else []))


def _sign(a):
    return span([mp.sign(m(a[0])), mp.sign(m(a[1]))] + ([mpf(0)] if _has(a, 0) else []))


def _heaviside(a):
    def h(x):
        return mpf(1) if x > 0 else (mpf(0) if x < 0 else mpf(0.5))

    return span([h(m(a[0])), h(m(a[1]))] + ([mpf(0.5)] if _has(a, 0) else []))


def _inv(a):
    lo, hi = a
    if lo < 0 < hi:
        return (-mp.inf, mp.inf)
    if lo == hi == 0:
        return None
    if lo == 0:
        return (1 / m(hi), mp.inf)
    if hi == 0:
        return (-mp.inf, 1 / m(lo))
    return span([1 / m(lo), 1 / m(hi)])  # 1/±inf is 0


EXACT_UNARY = {
    "isin": lambda a: _periodic(a, mp.sin, [(mp.pi / 2, 1), (-mp.pi / 2, -1)]),
    "icos": lambda a: _periodic(a, mp.cos, [(mpf(0), 1), (mp.pi, -1)]),
    "itan": _tan,
    "iasin": lambda a: _monotone(mp.asin, a, -1, 1),
    "iacos": lambda a: _monotone(mp.acos, a, -1, 1),
    "iatan": lambda a: _monotone(_limit(mp.atan, mp.pi / 2, -mp.pi / 2), a),
    "isinh": lambda a: _monotone(mp.sinh, a),
    "icosh": _cosh,
    "itanh": lambda a: _monotone(_limit(mp.tanh, 1, -1), a),
    "iasinh": lambda a: _monotone(mp.asinh, a),
    "iacosh": lambda a: _monotone(mp.acosh, a, 1, mp.inf),
    "iatanh": lambda a: _monotone(mp.atanh, a, -1, 1) if _open(a, -1, 1) else None,
    "iexp": lambda a: _monotone(mp.exp, a),
    "ilog": lambda a: (
        _monotone(lambda x: mp.log(x) if x > 0 else -mp.inf, a, 0, mp.inf) if _open(a, 0, mp.inf) else None
    ),
    "isqrt": lambda a: _monotone(mp.sqrt, a, 0, mp.inf),
    "icbrt": lambda a: _monotone(_cbrt, a),
    "iabs": _abs,
    "isign": _sign,
    "iheaviside": _heaviside,
    "ineg": lambda a: (-m(a[1]), -m(a[0])),
    "iinv": _inv,
}


def exact_unary(name, a):
    with mp.workprec(PRECISION):
        return EXACT_UNARY[name](a)


@pytest.mark.parametrize("name", EXACT_UNARY)
@settings(max_examples=300, deadline=None)
@given(a=intervals())
def test_unary_results_contain_the_exact_range(name, a):
    result = getattr(iv, name)(a)
    exact = exact_unary(name, a)
    assert contains(result, exact), (a, result, exact)


@st.composite
def about_a_turn(draw):
    """From the double just below a turning point π/2·j + 2π·k (k up to 1e18) to one a few ulps
    above it: the turn is inside by less than an ulp, where rounding k·2π can place it outside."""
    reach = 10 ** draw(st.integers(0, 18))
    k, quarter = draw(st.integers(-reach, reach)), draw(st.integers(0, 3))
    with mp.workprec(PRECISION + 64):
        turn = mp.pi / 2 * quarter + 2 * mp.pi * k
        below = float(turn)
        if m(below) > turn:
            below = nudge(below, -1)
    return (below, nudge(below, draw(st.integers(1, 3))))


@pytest.mark.parametrize("name", ["isin", "icos", "itan"])
@settings(max_examples=300, deadline=None)
@given(a=about_a_turn())
def test_peaks_and_poles_are_never_missed(name, a):
    result = getattr(iv, name)(a)
    assert contains(result, exact_unary(name, a)), (a, result)


# --- exact ranges of the binary functions, over a box -----------------------------------------------


def q(x: float):
    """A float as an exact rational; infinities stay floats (Fraction compares with them exactly)."""
    return x if math.isinf(x) else Fraction(x)


def _product(u, v):
    """u·v for interval ends, 0·inf counting as 0: a zero end is a real zero, and 0·v = 0 for every real v."""
    if u == 0 or v == 0:
        return Fraction(0)
    return u * v


def _quotient_corners(a, b):
    """The range of u/v over the box, v ≠ 0: each sign of b apart, with u/(±0) as its limits."""
    pieces = []
    if b[0] < 0:
        pieces.append((q(b[0]), min(q(b[1]), Fraction(0)), -1))
    if b[1] > 0:
        pieces.append((max(q(b[0]), Fraction(0)), q(b[1]), 1))
    values = []
    for v0, v1, sign in pieces:
        for v in (v0, v1):
            for u in (q(a[0]), q(a[1])):
                if v == 0:  # u/v as v → 0 from this piece's side
                    values.append(Fraction(0) if u == 0 else (INF if (u > 0) == (sign > 0) else -INF))
                elif math.isinf(v):
                    values.append(Fraction(0) if not math.isinf(u) else (INF if (u > 0) == (v > 0) else -INF))
                else:
                    values.append(u / v)
    return span(values) if values else None


def _atan2(y, x):
    """The range of atan2 over the box: the corners, or (−π, π] where the box meets the branch cut."""
    if y[0] <= 0 <= y[1] and x[0] <= 0:
        return (-mp.pi, mp.pi)
    # a corner at two infinities has no single limit; the corners beside it bound what it approaches
    return span(mp.atan2(m(yy), m(xx)) for yy in y for xx in x if not (math.isinf(yy) and math.isinf(xx)))


def _power(a, b):
    """The range of u^v for u ≥ 0: u^v is monotone in each argument, so the corners (with limits) bound it."""
    a = _clip(a, mpf(0), mp.inf)
    if a is None:
        return None

    def pw(u, v):
        if u == 0:
            return mpf(0) if v > 0 else (mpf(1) if v == 0 else mp.inf)
        if u == mp.inf:
            return mp.inf if v > 0 else (mpf(1) if v == 0 else mpf(0))
        if abs(v) == mp.inf:
            return mpf(1) if u == 1 else (mp.inf if (u > 1) == (v > 0) else mpf(0))
        return mp.power(u, v)

    return span(pw(u, m(v)) for u in a for v in b)


EXACT_BINARY = {
    "iadd": lambda a, b: (q(a[0]) + q(b[0]), q(a[1]) + q(b[1])),
    "isub": lambda a, b: (q(a[0]) - q(b[1]), q(a[1]) - q(b[0])),
    "imul": lambda a, b: span(_product(q(u), q(v)) for u in a for v in b),
    "idiv": _quotient_corners,
    "imin": lambda a, b: (min(q(a[0]), q(b[0])), min(q(a[1]), q(b[1]))),
    "imax": lambda a, b: (max(q(a[0]), q(b[0])), max(q(a[1]), q(b[1]))),
    "iatan2": _atan2,
    "ipow": _power,
}


def contains_rational(result, exact) -> bool:
    if exact is None:
        return True
    lo, hi = result
    return not (math.isnan(lo) or math.isnan(hi)) and q(lo) <= exact[0] and exact[1] <= q(hi)


@pytest.mark.parametrize("name", EXACT_BINARY)
@settings(max_examples=300, deadline=None)
@given(a=intervals(), b=intervals())
def test_binary_results_contain_the_exact_range(name, a, b):
    result = getattr(iv, name)(a, b)
    with mp.workprec(PRECISION):
        exact = EXACT_BINARY[name](a, b)
        ok = contains(result, exact) if name in ("iatan2", "ipow") else contains_rational(result, exact)
    assert ok, (a, b, result, exact)


# --- powers ---------------------------------------------------------------------------------------


def exact_power_int(a, n):
    """The range of u^n over a (u ≠ 0 when n < 0), in exact rationals."""
    lo, hi = q(a[0]), q(a[1])
    if n == 0:
        return (Fraction(1), Fraction(1))

    def pw(u):
        if math.isinf(u):
            if n < 0:
                return Fraction(0)
            return INF if (u > 0 or n % 2 == 0) else -INF
        return u**n

    if n > 0:
        return span([pw(lo), pw(hi)] + ([Fraction(0)] if lo < 0 < hi else []))
    odd = n % 2 != 0
    if lo == hi == 0:
        return None
    if lo < 0 < hi:
        return (-INF, INF) if odd else (min(pw(lo), pw(hi)), INF)
    if lo == 0:
        return (pw(hi), INF)
    if hi == 0:
        return (-INF, pw(lo)) if odd else (pw(lo), INF)
    return span([pw(lo), pw(hi)])


@settings(max_examples=400, deadline=None)
@given(a=intervals(), n=st.integers(-5, 7))
def test_integer_powers_contain_the_exact_range(a, n):
    result = iv.ipow_int(a, n)
    assert contains_rational(result, exact_power_int(a, n)), (a, n, result)


REAL_EXPONENTS = [0.5, 1 / 3, 1.5, 2.5, -0.5, -1.5, 0.1]


def exact_power_real(a, r):
    a = _clip(a, mpf(0), mp.inf)
    if a is None:
        return None

    def pw(u):
        if u == 0:
            return mpf(0) if r > 0 else mp.inf
        return mp.power(u, m(r))

    return span([pw(a[0]), pw(a[1])])


@settings(max_examples=300, deadline=None)
@given(a=intervals(), r=st.sampled_from(REAL_EXPONENTS))
def test_real_powers_contain_the_exact_range(a, r):
    result = iv.ipow_real(a, r)
    with mp.workprec(PRECISION):
        assert contains(result, exact_power_real(a, r)), (a, r, result)


# --- tightness -------------------------------------------------------------------------------------

ULPS = 8  # a narrow input's result may be this many ulps (of the range's size) wider than the exact range


def within_ulps(result, exact, ulps) -> bool:
    """Each end of `result` is within `ulps` ulps of the exact range's (on the outside)."""
    scale = float(max(abs(exact[0]), abs(exact[1])))
    slack = mpf(ulps * math.ulp(scale)) if math.isfinite(scale) else mpf(0)
    return m(result[0]) >= exact[0] - slack and m(result[1]) <= exact[1] + slack


# moderate points of each function's domain, a few ulps wide: away from overflow and from tan's poles
NARROW_DOMAINS = {
    "isin": (-1e6, 1e6),
    "icos": (-1e6, 1e6),
    "itan": (-1e3, 1e3),
    "iasin": (-1.0, 1.0),
    "iacos": (-1.0, 1.0),
    "iatan": (-1e6, 1e6),
    "isinh": (-700.0, 700.0),
    "icosh": (-700.0, 700.0),
    "itanh": (-20.0, 20.0),
    "iasinh": (-1e300, 1e300),
    "iacosh": (1.0, 1e300),
    "iatanh": (-0.999999, 0.999999),
    "iexp": (-700.0, 700.0),
    "ilog": (1e-300, 1e300),
    "isqrt": (0.0, 1e300),
    "icbrt": (-1e300, 1e300),
    "iabs": (-1e300, 1e300),
    "ineg": (-1e300, 1e300),
    "iinv": (1e-300, 1e300),
}


@st.composite
def narrow(draw, lo, hi):
    x = draw(st.floats(lo, hi))
    return (x, min(hi, nudge(x, draw(st.integers(0, 4)))))


def distance_to_a_pole_of_tan(x: float) -> mpf:
    with mp.workprec(PRECISION + 16):
        k = mp.nint((m(x) - mp.pi / 2) / mp.pi)
        return abs(m(x) - (mp.pi / 2 + k * mp.pi))


@pytest.mark.parametrize("name", NARROW_DOMAINS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_narrow_inputs_give_narrow_results(name, data):
    a = data.draw(narrow(*NARROW_DOMAINS[name]))
    if name == "itan":  # within a few ulps of a pole the answer is the whole line, rightly
        assume(distance_to_a_pole_of_tan(a[1]) > 1e-9 and distance_to_a_pole_of_tan(a[0]) > 1e-9)
    result = getattr(iv, name)(a)
    exact = exact_unary(name, a)
    ulps = ULPS
    if name == "icbrt":  # the point kernel's |u|**(1/3) is |ln |u|| × 1.9e-17 off, and the bound holds it too
        ulps += 0.4 * max(abs(math.log(abs(u))) if u else 0.0 for u in a)
    assert within_ulps(result, exact, ulps), (a, result, exact)


@pytest.mark.parametrize("name", ["iadd", "isub", "imul", "idiv", "imin", "imax", "iatan2", "ipow"])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_narrow_boxes_give_narrow_results(name, data):
    lo, hi = (0.5, 1e6) if name in ("ipow", "idiv", "iatan2") else (-1e6, 1e6)
    if name == "ipow":
        lo, hi = 0.5, 50.0  # u^v stays finite
    a, b = data.draw(narrow(lo, hi)), data.draw(narrow(-50.0 if name == "ipow" else lo, hi))
    result = getattr(iv, name)(a, b)
    ulps = ULPS
    if name == "ipow":  # exp(v log u): log and the product each widened outward, up to 3 ulps of w = v log u
        # on each side, and exp turns w's width into the result's relative width: 6 |w| ulps across
        ulps += 6 * max(abs(v * math.log(u)) for u in a for v in b)
    with mp.workprec(PRECISION):
        exact = EXACT_BINARY[name](a, b)
        exact = tuple(mpf(v.numerator) / v.denominator if isinstance(v, Fraction) else v for v in exact)
        assert within_ulps(result, exact, ulps), (a, b, result, exact)


@settings(max_examples=150, deadline=None)
@given(data=st.data(), n=st.integers(-5, 7))
def test_narrow_powers_give_narrow_results(data, n):
    a = data.draw(narrow(0.01, 1e30))
    result = iv.ipow_int(a, n)
    with mp.workprec(PRECISION):
        exact = tuple(mpf(v.numerator) / v.denominator for v in exact_power_int(a, n))
        # repeated multiplication: a rounding per factor, covered by a relative widening of |n| × 2.3e-16
        # (|n| to 2|n| ulps, as the value sits high or low in its binade)
        assert within_ulps(result, exact, 2 * abs(n) + ULPS), (a, n, result, exact)
    r = data.draw(st.sampled_from(REAL_EXPONENTS))
    with mp.workprec(PRECISION):
        assert within_ulps(iv.ipow_real(a, r), exact_power_real(a, r), ULPS)


def test_the_reference_sees_a_single_rounding():
    """0.1 + 0.2 rounded to nearest lies above the exact sum of the two floats: a sum not rounded
    outward would fail the containment check at once."""
    a, b = (0.1, 0.1), (0.2, 0.2)
    exact = EXACT_BINARY["iadd"](a, b)
    assert q(0.1 + 0.2) > exact[0]
    assert contains_rational(iv.iadd(a, b), exact)
