"""`a := 0.3 in 0:1`: a parameter with a range (for views with a slider); `in` is a keyword only there."""

import pytest

from fsurf.errors import FsurfError
from fsurf.lang.parse import parse
from fsurf.lang.statements import Env
from fsurf.scene import scene_from_text
from fsurf.ui.highlight import FsurfLexer


def test_a_parameter_with_a_range():
    statements, env = parse("a := 0.3 in 0:1; b := 2 in -pi:2pi; x = a b")
    assert env.parameters == {"a": 0.3, "b": 2.0}
    assert env.ranges == {"a": (0.0, 1.0), "b": (pytest.approx(-3.141592653589793), pytest.approx(6.283185307179586))}
    assert statements[0].range == (0.0, 1.0) and statements[0].value == 0.3
    assert scene_from_text("a := 0.3 in 0:1; x = a").env.ranges == {"a": (0.0, 1.0)}  # the scene's Env too


def test_a_definition_without_in_has_no_range():
    statements, env = parse("a := 0.3; x = a")
    assert env.ranges == {} and statements[0].range is None
    _, env = parse("a := 0.5", parse("a := 0.3 in 0:1")[1])  # redefined without one: none
    assert env.ranges == {}
    assert Env().with_parameter("a", 0.2, (0, 1)).ranges == {"a": (0.0, 1.0)}


@pytest.mark.parametrize(
    "text, message",
    [
        ("a := 2 in 0:1", "a := 2 is outside its range 0:1"),
        ("a := 0.5 in 1:0", "a range needs min < max, got 1:0"),
        ("r := x in 0:1", "only a parameter (a constant, as in a := 0.3 in 0:1) has a range; 'r' is not"),
        ("g(u) := u in 0:1", "only a parameter"),
        ("a := 0.5 in x:1", "a setting value cannot use x, y or z"),
        ("a := 0.5 in 0", "a parameter's range is written lo:hi, as in a := 0.3 in 0:1"),
        ("a := 0.5 in", "a parameter's range is written lo:hi"),
    ],
)
def test_bad_ranges(text, message):
    with pytest.raises(FsurfError) as err:
        parse(text)
    assert message in str(err.value)


def test_in_is_a_keyword_only_after_a_definition_value():
    _, env = parse("in := 2; inner := in * 3; a := 0.5 in 0:in")  # a name elsewhere, even in the range
    assert str(env.expressions["inner"]) == "3*in" and env.ranges == {"a": (0.0, 2.0)}
    statements, _ = parse("a := 1; x = a; animate a from 0 to 1 ease in, frames 2")
    assert statements[-1].sweeps[0].ease == "in"
    (equation,), _ = parse("x in = 1", parse("in := 2")[1])
    assert str(equation.expr) == "in*x - 1"


def test_the_highlighter_colours_in_only_after_a_definition():
    def kinds(text):
        return {v: str(k) for k, v in FsurfLexer().get_tokens(text) if v.strip()}

    assert kinds("a := 0.3 in 0:1")["in"] == "Token.Keyword"
    assert kinds("x in y")["in"] == "Token.Name"
    assert kinds("a := 1; animate a from 0 to 1 ease in")["in"] == "Token.Keyword"  # the ease
