"""Polynomials as canonical sympy objects, built directly: what sympy's Mul and Add would return, without their search.

A pasted polynomial's terms are numbers times x^i y^j z^k, and sympy's
general Mul and Add spend most of a long polynomial's time finding out so,
then sort with `Basic.compare`, one Python call per comparison. Here a
term is put together from its powers, like terms are summed in a dict, and
the arguments are sorted by `sort_key`, a tuple that orders exactly as
`Basic.compare` does (compared in C, computed once per term). Both
fsurf.lang.parse's tree walker and fsurf.lang.plain's scanner build
through these, and tests/lang/test_long_input.py checks that every result
equals sympy's own, argument for argument.
"""

from __future__ import annotations

from fractions import Fraction

import sympy
from sympy.core.basic import ordering_of_classes

from fsurf.symbols import COORDINATES

AXIS = {c: i for i, c in enumerate(COORDINATES)}
_SHAPES: dict[tuple[int, int, int], tuple] = {}  # x^i y^j z^k → its powers, in the order sympy sorts a Mul's args
_POWERS: dict[tuple[int, int], tuple] = {}  # (axis, n) → (x^n, its sort key)
_SHAPE_KEYS: dict[tuple[int, int, int], tuple] = {}  # x^i y^j z^k → the sort keys of its powers
_MAX_SHAPES = 100_000

# ---- the order of Basic.compare, as a key --------------------------------------------------

_RANK = {name: i for i, name in enumerate(ordering_of_classes)}
_UNKNOWN = len(ordering_of_classes) + 1
_SORTABLE = (sympy.Symbol, sympy.Pow, sympy.Mul, sympy.Rational)  # the classes sort_key knows (Integer is a Rational)
_KEYS: dict = {}  # symbols and their powers → sort key
_MUL = _RANK["Mul"]


def sort_key(expr: sympy.Basic) -> tuple | None:
    """A key that orders like sympy's `Basic.compare` (Add's and Mul's argument order); None outside _SORTABLE.

    compare orders by class (its place in `ordering_of_classes`, else its
    name), then by the length of the hashable content, then item by item,
    recursively: this tuple holds the same things in the same order.
    """
    known = _KEYS.get(expr)
    if known is not None:
        return known
    cls = type(expr)
    if not isinstance(expr, _SORTABLE) or (isinstance(expr, sympy.Symbol) and cls is not sympy.Symbol):
        return None
    name = cls.__name__
    rank = _RANK.get(name, _UNKNOWN)
    content = expr._hashable_content()
    items = []
    for item in content:
        if isinstance(item, sympy.Basic):
            item = sort_key(item)
            if item is None:
                return None
        elif not isinstance(item, (str, int, tuple)):
            return None
        items.append(item)
    key = (rank, name if rank == _UNKNOWN else "", len(content), tuple(items))
    if not expr.is_Number and len(_KEYS) < _MAX_SHAPES:
        _KEYS[expr] = key
    return key


def _number_key(value: sympy.Rational) -> tuple:
    """sort_key of a number, without the general walk (a long polynomial has one per term)."""
    name = type(value).__name__
    return (_RANK[name], "", 2, (value.p, value.q))


def sort_args(args: list) -> None:
    """Sort an Add's or a Mul's arguments in place, in sympy's canonical order."""
    keys = [sort_key(a) for a in args]
    if None in keys:
        from sympy.core.add import _addsort  # a class sort_key does not know: sympy sorts

        _addsort(args)
        return
    order = sorted(range(len(args)), key=keys.__getitem__)
    args[:] = [args[i] for i in order]


# ---- terms and sums --------------------------------------------------------------------------


def shape_parts(shape: tuple[int, int, int]) -> tuple:
    """x^i y^j z^k's factors in Mul's canonical order (remembered)."""
    parts = _SHAPES.get(shape)
    if parts is None:
        made = [_power(axis, n) for axis, n in enumerate(shape) if n]
        made.sort(key=lambda pair: pair[1])
        parts = tuple(power for power, _ in made)
        if len(_SHAPES) < _MAX_SHAPES:
            _SHAPES[shape] = parts
            _SHAPE_KEYS[shape] = tuple(key for _, key in made)
    return parts


def _power(axis: int, n: int) -> tuple[sympy.Expr, tuple]:
    """(x^n, its sort key) (likewise y, z), remembered."""
    known = _POWERS.get((axis, n))
    if known is None:
        power = COORDINATES[axis] if n == 1 else sympy.Pow(COORDINATES[axis], n)
        known = _POWERS[axis, n] = (power, sort_key(power))
    return known


def shape_of(expr: sympy.Expr) -> tuple[int, int, int] | None:
    """(i, j, k) when a canonical expression is x^i y^j z^k (i + j + k > 0), else None."""
    exponents = [0, 0, 0]
    for factor in sympy.Mul.make_args(expr):
        if factor in AXIS:
            exponents[AXIS[factor]] += 1
        elif factor.is_Pow and factor.base in AXIS and factor.exp.is_Integer and factor.exp.p > 0:
            exponents[AXIS[factor.base]] += int(factor.exp.p)
        else:
            return None
    return tuple(exponents)


def number(p: int, q: int = 1) -> sympy.Rational:
    return sympy.Integer(p) if q == 1 else sympy.Rational(p, q)


def term(coefficient: sympy.Rational, shape: tuple[int, int, int]) -> sympy.Expr:
    """coefficient · x^i y^j z^k as sympy.Mul would give it."""
    if coefficient == 0 or not any(shape):
        return coefficient
    parts = shape_parts(shape)
    if coefficient == 1:
        return parts[0] if len(parts) == 1 else sympy.Mul._from_args(parts, True)
    return sympy.Mul._from_args((coefficient, *parts), True)


def _keyed_term(coefficient: sympy.Rational, shape: tuple[int, int, int]) -> tuple[tuple, sympy.Expr]:
    """(sort_key(term), term(coefficient, shape)) for a nonzero coefficient and a nonconstant shape, at once."""
    parts = shape_parts(shape)
    keys = _SHAPE_KEYS.get(shape) or tuple(sort_key(p) for p in parts)
    if coefficient == 1:
        if len(parts) == 1:
            return keys[0], parts[0]
        return (_MUL, "", len(keys), keys), sympy.Mul._from_args(parts, True)
    key = (_MUL, "", len(keys) + 1, (_number_key(coefficient), *keys))
    return key, sympy.Mul._from_args((coefficient, *parts), True)


def monomial(factors: list) -> sympy.Expr | None:
    """sympy.Mul(*factors) built directly when the factors are numbers and powers of x, y, z; else None.

    The term of a pasted polynomial (3*x^2*y^4*z) is this, and sympy's
    general Mul spends most of a long polynomial's parse time finding out so.
    """
    p, q = 1, 1  # the coefficient p/q
    exponents = [0, 0, 0]
    for factor in factors:
        if factor.is_Rational:
            p, q = p * factor.p, q * factor.q
        elif factor in AXIS:
            exponents[AXIS[factor]] += 1
        elif factor.is_Pow and factor.base in AXIS and factor.exp.is_Integer and factor.exp.p > 0:
            exponents[AXIS[factor.base]] += int(factor.exp.p)
        else:
            return None
    return term(sympy.Rational(p, q) if q != 1 else sympy.Integer(p), tuple(exponents))


def polynomial(coefficients: dict) -> sympy.Expr:
    """The canonical sympy sum of {(i, j, k): Fraction coefficient}: what sympy.Add of its terms gives."""
    constant = sympy.S.Zero
    keyed = []
    for shape, value in coefficients.items():
        if not value:
            continue
        coefficient = number(value.numerator, value.denominator)
        if not any(shape):
            constant = coefficient
        else:
            keyed.append(_keyed_term(coefficient, shape))
    keyed.sort(key=lambda pair: pair[0])  # distinct terms: the keys never tie
    out = [t for _, t in keyed]
    if constant != 0:
        out.insert(0, constant)
    if len(out) < 2:
        return out[0] if out else sympy.S.Zero
    return sympy.Add._from_args(out, True)


def polynomial_sum(terms: list) -> sympy.Expr:
    """sympy.Add(*terms), with like terms combined here when every term is a number times x^i y^j z^k.

    A pasted polynomial is such a sum; any other sum goes to sympy.
    """
    combined: dict = {}  # x^i y^j z^k → its coefficient
    shapes: dict = {}  # x^i y^j z^k as sympy → (i, j, k)
    for t in terms:
        if t.is_Rational:
            coefficient, shape = t, (0, 0, 0)
        else:
            coefficient, rest = t.as_coeff_Mul()
            shape = shapes.get(rest)
            if shape is None:
                shape = shapes[rest] = shape_of(rest)
            if shape is None or not coefficient.is_Rational:
                return sympy.Add(*terms)
        value = int(coefficient.p) if coefficient.is_Integer else Fraction(int(coefficient.p), int(coefficient.q))
        combined[shape] = combined.get(shape, 0) + value
    return polynomial(combined)
