"""The plain-polynomial scanner (fsurf.lang.plain) gives exactly what the grammar gives, or leaves the text to it.

`parse` tries the scanner first; here every text is also parsed with the
scanner switched off, and the two answers must be equal: the same
statements (expression argument for argument, text, line, column) or the
same error (message, line, column).
"""

from contextlib import contextmanager
from unittest import mock

import pytest
import sympy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fsurf.errors import FsurfError
from fsurf.lang import parse as parsing
from fsurf.lang import plain
from fsurf.lang.parse import parse
from fsurf.lang.statements import Env

ENV = Env().with_parameter("a", 0.3).with_parameter("b2", -1.5)  # two parameters the texts may use
FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@contextmanager
def grammar_only():
    with mock.patch.object(parsing, "_plain_equation", lambda text, env: None):
        yield


def answer(text: str, env: Env = ENV):
    """What parse says: (statements, env) or the error's (message, line, column)."""
    try:
        statements, new_env = parse(text, env)
    except FsurfError as err:
        return "error", err.message, err.line, err.column
    return [(s, getattr(s, "expr", None) and s.expr.args) for s in statements], new_env


def both(text: str, env: Env = ENV):
    fast = answer(text, env)
    with grammar_only():
        slow = answer(text, env)
    assert fast == slow, text
    return fast


# ---- texts in the scanner's language ---------------------------------------------------------

numbers = st.one_of(
    st.integers(0, 10**6).map(str),
    st.sampled_from(["0.5", ".25", "2.", "1e3", "2.5E-2", "0", "007", "1e-400", "3" * 120]),
)
names = st.sampled_from(["x", "y", "z", "a", "b2"])
spaces = st.sampled_from(["", " ", "  ", "\t"])


@st.composite
def factors(draw, first: bool):
    if first and draw(st.booleans()):
        return draw(numbers)
    name = draw(names)
    if draw(st.integers(0, 2)) == 0:
        return name + draw(spaces) + draw(st.sampled_from(["^", "**"])) + draw(spaces) + str(draw(st.integers(0, 14)))
    return name


@st.composite
def terms(draw):
    parts = [draw(factors(first=True))]
    for _ in range(draw(st.integers(0, 3))):
        joint = draw(st.sampled_from(["*", " * ", " ", "", "/"]))
        if joint == "/":
            parts.append("/" + draw(st.sampled_from(["", "-"])) + draw(numbers))
            continue
        after = draw(factors(first=joint.strip() == "*"))
        if joint == "" and (parts[-1][-1:].isalnum() or parts[-1][-1:] == "_") and after[:1].isalnum():
            joint = " "  # x y, not the name xy
        parts.append(joint + (draw(st.sampled_from(["", "-"])) if joint.strip() == "*" else "") + after)
    return "".join(parts)


@st.composite
def sides(draw):
    out = draw(st.sampled_from(["", "-", "+"])) + draw(terms())
    for _ in range(draw(st.integers(0, 6))):
        out += draw(spaces) + draw(st.sampled_from(["+", "-", "- -", "+ -"])) + draw(spaces) + draw(terms())
    return out


@st.composite
def equations(draw):
    text = draw(sides())
    if draw(st.booleans()):
        text += draw(spaces) + "=" + draw(spaces) + draw(sides())
    return draw(st.sampled_from(["", " ", "\n", "\n\n  ", "\t"])) + text + draw(st.sampled_from(["", " ", "\n"]))


@FAST
@given(equations())
def test_plain_polynomials_parse_as_the_grammar_parses_them(text):
    both(text)


def test_the_generated_texts_are_mostly_read_by_the_scanner():
    """The property above tests the scanner only where it accepts: most of those texts must be its."""
    read = 0

    @settings(max_examples=100, deadline=None, database=None)
    @given(equations())
    def count(text):
        nonlocal read
        read += plain.equation(text, ENV) is not None

    count()
    assert read > 40


# ---- any text: the same answer, error or not ----------------------------------------------------

alphabet = st.sampled_from(list("xyzab2 0.5e^*/+-=()\n\t") + ["**", "sin(", "pi", "# c", ";", "²", "−", "\\\n", ":="])


@FAST
@given(st.lists(alphabet, max_size=14).map("".join))
def test_any_text_gets_the_grammars_answer(text):
    both(text)


# ---- what the scanner must leave to the grammar ----------------------------------------------


@pytest.mark.parametrize(
    "text",
    [
        "sin(x) = y",  # a call
        "a := 0.3",  # a definition
        "r := x^2 + y^2",
        "x^2 + = 1",  # syntax errors
        "x 2 = 1",
        "x y2 = 1",
        "x^2 + y^2 = 1 = z",
        "x^-2 = 1",  # powers it does not read
        "x^2^3 = 1",
        "2^3 x = 1",
        "x^0.5 = 1",
        "x/0 = 1",
        "x/y = 1",
        "(x + 1)^2 = y",  # a bracket
        "2 pi x = 1",  # a constant
        "x² = 1",  # pasted text
        "x = 1 # a comment",
        "x = 1; y = 2",
        "x = 1\ny = 2",
        "size 512",
        "3 = 1",  # no x, y or z
        "a = b2",
    ],
)
def test_what_the_scanner_leaves_to_the_grammar(text):
    assert plain.equation(text, ENV) is None
    both(text)


def test_the_grammars_errors_and_positions_stay():
    kind, message, line, column = answer("\n  x^2 + * y = 1")
    assert (kind, message, line, column) == ("error", "missing operand after '+'", 2, 9)
    assert answer("x^2 + y^2 = 1 = z")[1] == "unexpected '=' — an equation has only one '='"
    assert answer("x y2 = 1")[1].startswith("unknown name 'y2'")


def test_a_plain_equation_is_the_grammars_statement():
    (fast,), env = parse("\n   -2x^2 y + 0.5*z**3/4 - a x = -1", ENV)
    assert env is ENV and (fast.line, fast.column, fast.text) == (2, 4, "-2x^2 y + 0.5*z**3/4 - a x = -1")
    x, y, z, a = sympy.symbols("x y z a", real=True)
    assert fast.expr == -2 * x**2 * y + z**3 / 8 - a * x + 1


def test_a_sum_too_large_for_the_builder_is_the_grammars_error(monkeypatch):
    monkeypatch.setattr(parsing, "MAX_SIZE", 30)
    text = " + ".join(f"{k} x^{k} y" for k in range(2, 9)) + " = 1"
    assert plain.equation(text, ENV) is not None
    kind, message, *_ = both(text)
    assert kind == "error" and "more than 30 operations" in message


def test_a_power_is_read_as_the_grammar_reads_its_number():
    """x^2E3 is x^2000 even where a parameter is named E3 (the grammar's NUMBER takes the exponent)."""
    env = ENV.with_parameter("E3", 2.0)
    [(statement, _)], _ = both("x^2E3 = 1", env)
    assert statement.expr == sympy.Symbol("x", real=True) ** 2000 - 1
