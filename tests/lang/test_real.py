"""Real-valued maths, said plainly: what is not a real number is one sentence with a caret, where it is written.

F is real. A constant that sympy proves complex (sqrt(-1), log(-1),
(-8)^(1/3)) is refused at its own text, with the real root to type where
there is one; a negative base to a variable power is refused; and x^(1/3) at
negative x is NaN, so nothing is drawn there, while cbrt is the real cube root.
"""

import numpy as np
import pytest
import sympy

import fsurf
from fsurf.errors import FsurfError
from fsurf.lang.parse import parse

CASES = {
    "(-8)^(1/3) = x": ("(-8)^(1/3) is not real; use cbrt(-8)", 1),
    "(-8)^(2/3) = x": ("(-8)^(2/3) is not real; use cbrt(-8)^2", 1),
    "(-32)^(3/5) = x": ("(-32)^(3/5) is not real; use -32^(3/5)", 1),
    "(-4)^(1/2) = x": ("no real root of even order", 1),
    "sqrt(-1) x = y": ("sqrt(-1) is not real (sqrt takes numbers ≥ 0)", 1),
    "x + log(-1) = 0": ("log(-1) is not real (log takes numbers > 0)", 5),
    "(-1)^x = y": ("(-1)^x is not real for most values", 1),
    "y = 2 asin(2)": ("asin(2) is not real (asin takes -1 to 1)", 7),
    "sqrt(-x^2 - 1) = y": ("sqrt(-x^2 - 1) is never real", 1),
    "g(u) := sqrt(u); g(-4) = x": ("g(-4) is not real", 18),
    "a := log(-2); x = a": ("log(-2) is not real", 6),
}


@pytest.mark.parametrize("text", CASES)
def test_a_complex_value_is_one_sentence_at_its_text(text):
    message, column = CASES[text]
    with pytest.raises(FsurfError) as err:
        parse(text)
    assert message in err.value.message
    assert err.value.column == column
    assert str(err.value).count("\n") == 2  # the sentence, the line, the caret


@pytest.mark.parametrize("text", ["cbrt(-8) = x", "(-2)^2 = x", "(-8)^(-1) = x", "abs(-8)^(1/3) = x", "x^(1/3) = y"])
def test_real_values_of_negative_numbers_are_fine(text):
    (equation,), _ = parse(text)
    assert not equation.expr.has(sympy.I)


def test_each_value_must_be_real_even_when_their_product_is():
    with pytest.raises(FsurfError, match="sqrt"):
        parse("sqrt(-2) sqrt(-2) = x")


def test_cbrt_is_the_real_cube_root_and_a_third_power_is_nan_for_negatives():
    """The rule: x^(1/3) is NaN for x < 0 (nothing drawn there); cbrt(x) is real everywhere."""
    options = dict(width=48, height=48, bounds=(-2, 2), eye=(0, 0, 6), look_at=(0, 0, 0), up=(0, 1, 0))
    power = fsurf.render("x^(1/3) = y", **options)
    root = fsurf.render("cbrt(x) = y", **options)
    x_power = power.position[power.hit][:, 0]
    x_root = root.position[root.hit][:, 0]
    assert (x_power >= -1e-6).all() and (x_power > 0.5).any()
    assert (x_root < -0.5).any() and (x_root > 0.5).any()
    f = root.kernel.surface(-8.0, -2.0, 0.0, np.zeros(1))[0]
    assert f == pytest.approx(0.0)
    assert np.isnan(power.kernel.surface(-8.0, -2.0, 0.0, np.zeros(1))[0])
