"""Plain polynomial text → its Equation without the grammar: the fast path for pasted polynomials (issue 18).

A pasted polynomial is one long equation made of numbers, x, y, z, parameter
names, + - * / ^ ** and juxtaposition. lark's lexer and LALR parser take
about 1.4 s of CPU for 10,000 such terms (3 s when every monomial differs),
a Python call per token and per tree node, and walking the tree costs as
much again. `equation` reads exactly that language with one regular
expression and builds the polynomial's coefficients in a dict; the sympy
sum is then put together once, in canonical form (fsurf.lang.canonical),
so the Equation is the one the grammar's builder makes: the same
expression, argument for argument, and the same text, line and column
(tests/lang/test_plain.py checks it on random texts).

Anything else returns None and fsurf.lang.parse runs the grammar: a call,
a bracket, a constant, a named expression, a definition, a setting, a
comment, a `;`, a second line, non-ASCII text, a number to a power, a
power that is not a whole number, and every mistake (`x y2`, `x 2`, `x +`,
`x/0`). So every error message, caret and position is the grammar's, and
this module never has to explain anything.

Alternatives measured against it: lark's `lexer='basic'` saves only the
contextual lexer's state switching (about a tenth); a cheaper tree does
not touch the per-token cost; building `Add(*terms, evaluate=False)` and
one `Poly` would make a non-canonical expression that compares unequal to
what every other path builds, and Poly costs more than the dict. The
scanner is the simplest route that is both fast and exactly equal.
"""

from __future__ import annotations

import re
from fractions import Fraction

import sympy

from fsurf.lang import canonical
from fsurf.lang.statements import Env, Equation
from fsurf.lang.words import ANIMATE_WORDS, CONSTANTS, FOURIER, FUNCTIONS, KEYWORDS, MESH_WORDS, RANGE_WORD
from fsurf.symbols import COORDINATES, parameter

# A token: the grammar's NUMBER; a NAME with the whole-number power that may follow it (x^2, y ** 10, but not
# x^2.5 or x^2e3, which the grammar reads as other numbers); an operator; or anything else, which the scan refuses.
_TOKEN = re.compile(
    r"[ \t]*(?:"
    r"((?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)"
    r"|([A-Za-z_][A-Za-z0-9_]*)(?:[ \t]*(?:\^|\*\*)[ \t]*(\d+)(?![.\d]|[eE][-+]?\d))?"
    r"|([-+*/=])"
    r"|(.))",
    re.S,
)
_TERM, _FACTOR, _OPERAND = 0, 1, 2  # the scan is at a term's start, after * or /, after an operand
_SPACE = " \t\n"
_KEYWORDS = frozenset({*KEYWORDS, *ANIMATE_WORDS, RANGE_WORD, *MESH_WORDS, FOURIER, *CONSTANTS, *FUNCTIONS})
_AXES = {str(c): i for i, c in enumerate(COORDINATES)}
TABLE_TERMS = 24  # fsurf.kernels.surface.LONG_POLYNOMIAL_TERMS: a numeric polynomial with more terms is a table
MAX_EXPONENT = 400  # decimal exponents beyond this are not worth computing exactly (the grammar's rule too)
_DECIMAL = re.compile(r"[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?")


def fraction(text: str) -> Fraction | None:
    """The exact value of a decimal literal, or None if malformed or out of range."""
    match = _DECIMAL.fullmatch(text)
    if not match or (match[3] and abs(int(match[3][1:])) > MAX_EXPONENT):
        return None
    try:
        return Fraction(text)
    except ValueError:  # more digits than Python converts
        return None


def _value(text: str) -> int | Fraction | None:
    if text.isdigit() and len(text) < 100:  # the common case: what the builder's number() does, fast
        return int(text)
    value = fraction(text)
    return value.numerator if value is not None and value.denominator == 1 else value


class _Refused(Exception):
    """The text is not plain polynomial text: the grammar decides."""


def equation(text: str, env: Env) -> tuple[Equation, int | None] | None:
    """(the Equation of a text that is one plain polynomial equation, its sympy tree size or None), or None.

    The size (nodes written out as a tree) is what fsurf.lang.parse checks
    against MAX_SIZE; None where parameters make it cheaper to measure.
    """
    if not text.isascii() or "\r" in text:
        return None
    start = len(text) - len(text.lstrip(_SPACE))
    body = text.strip(_SPACE)
    if not body or "\n" in body:
        return None
    try:
        sides = _scan(body, env)
    except _Refused:
        return None
    if len(sides) > 2:
        return None
    line = text.count("\n", 0, start) + 1
    column = start - (text.rfind("\n", 0, start) + 1) + 1
    if any(symbolic for _, symbolic in sides):
        expr = _symbolic(sides)
        size = None
    else:
        combined: dict = {}
        for sign, (coefficients, _) in zip((1, -1), sides, strict=False):
            for shape, value in coefficients.items():
                combined[shape] = combined.get(shape, 0) + sign * value
        expr = canonical.polynomial(combined)
        size = _size(combined)
        if not any(any(shape) for shape, value in combined.items() if value):
            return None  # the grammar's error: no x, y or z
    if size is None and not expr.free_symbols & set(COORDINATES):
        return None
    return Equation(expr, body, line, column), size


def is_table(equation: Equation) -> bool:
    """Whether the scanner's equation is a polynomial of numbers whose kernels read a table of its monomials:
    more than TABLE_TERMS terms, no parameters (fsurf.kernels.surface.is_long_polynomial and numeric_terms)."""
    expr = equation.expr
    return isinstance(expr, sympy.Add) and len(expr.args) > TABLE_TERMS and expr.free_symbols <= set(COORDINATES)


def _size(coefficients: dict) -> int:
    """The number of nodes of the canonical sum of these terms, written out as a tree (the builder's _measure)."""
    total, count = 0, 0
    for shape, value in coefficients.items():
        if not value:
            continue
        count += 1
        factors = sum(1 if n == 1 else 3 for n in shape if n)  # x, or Pow(x, n) with its two leaves
        parts = sum(1 for n in shape if n)
        if not parts:
            total += 1
        elif value == 1 and parts == 1:
            total += factors
        else:
            total += 1 + factors + (value != 1)  # the Mul, its factors, its coefficient
    return total + (count > 1)


def _scan(body: str, env: Env) -> list[tuple[dict, list]]:
    """The sides of `lhs = rhs` (or one side), each ({(i, j, k): coefficient}, [sympy terms with parameters])."""
    sides: list[tuple[dict, list]] = []
    coefficients: dict = {}
    symbolic: list = []
    # the current term: its sign, coefficient, exponents, parameter factors
    sign, value, exponents, others = 1, 1, [0, 0, 0], []
    state = _TERM
    divide = False  # the next number divides
    unary = False  # a sign was just read where an operand starts
    for number, name, power, op, _ in _TOKEN.findall(body):
        if name:
            if divide:
                raise _Refused  # a division by a name is no polynomial
            n = 1
            if power:
                if len(power) >= 100:
                    raise _Refused
                n = int(power)
            axis = _AXES.get(name)
            if axis is not None:
                exponents[axis] += n
            elif name in env.parameters and name not in _KEYWORDS:
                others.append(sympy.Pow(parameter(name), n) if power else parameter(name))
            else:
                raise _Refused  # an unknown name, a named expression, a constant, a call: the grammar's
            state, unary = _OPERAND, False
        elif number:
            if state == _OPERAND:
                raise _Refused  # x 2: a number only comes first (the grammar says so)
            found = _value(number)
            if found is None or (divide and found == 0):
                raise _Refused
            value = Fraction(value, found) if divide else value * found
            state, divide, unary = _OPERAND, False, False
        elif op:
            if state != _OPERAND:  # where an operand starts: one sign, no other operator
                if op not in "+-" or unary:
                    raise _Refused
                sign, unary = -sign if op == "-" else sign, True
            elif op in "*/":
                state, divide = _FACTOR, op == "/"
            else:
                _end_term(coefficients, symbolic, sign, value, exponents, others)
                sign, value, exponents, others = -1 if op == "-" else 1, 1, [0, 0, 0], []
                if op == "=":
                    sides.append((coefficients, symbolic))
                    coefficients, symbolic = {}, []
                state = _TERM
        else:
            raise _Refused  # a bracket, a lone ^, a power the scanner does not read, any other character
    if state != _OPERAND:
        raise _Refused  # x +, x *: the grammar's
    _end_term(coefficients, symbolic, sign, value, exponents, others)
    sides.append((coefficients, symbolic))
    return sides


def _end_term(coefficients: dict, symbolic: list, sign: int, value, exponents: list, others: list) -> None:
    if others:
        factors = [canonical.number(sign * value.numerator, value.denominator), *others]
        factors += [c if n == 1 else sympy.Pow(c, n) for c, n in zip(COORDINATES, exponents, strict=True) if n]
        symbolic.append(sympy.Mul(*factors))
        return
    shape = tuple(exponents)
    coefficients[shape] = coefficients.get(shape, 0) + sign * value


def _symbolic(sides: list[tuple[dict, list]]) -> sympy.Expr:
    """A polynomial whose coefficients hold parameters: sympy's Add over every term (the grammar does the same)."""
    terms = []
    for sign, (coefficients, symbolic) in zip((1, -1), sides, strict=False):
        for shape, value in coefficients.items():
            terms.append(canonical.term(canonical.number(sign * value.numerator, value.denominator), shape))
        terms += [-t for t in symbolic] if sign < 0 else symbolic
    return sympy.Add(*terms)
