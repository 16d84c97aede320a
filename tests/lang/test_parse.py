"""fsurf.parse: every construct of the language, every error class, and the rules."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st

from fsurf.errors import FsurfError
from fsurf.lang.parse import parse
from fsurf.lang.statements import Animate, Definition, Env, Equation, Mesh, Save, Setting
from fsurf.lang.words import (
    ANIMATE_WORDS,
    BUILTIN_FUNCTIONS,
    CONSTANTS,
    KEYWORDS,
    MARCH_KEYS,
    MESH_WORDS,
    METHODS,
    RANGE_WORD,
    SETTINGS_KEYS,
)
from fsurf.symbols import Cbrt, X, Y, Z, parameter

ROOT = Path(__file__).resolve().parents[2]
A, B = parameter("a"), parameter("b")


def expr(text: str, env: Env | None = None) -> sympy.Expr:
    """The F of the last statement (an equation)."""
    statements, _ = parse(text, env)
    assert isinstance(statements[-1], Equation)
    return statements[-1].expr


def same(a, b) -> bool:
    return sympy.simplify(a - b) == 0


def setting(text: str, env: Env | None = None):
    (statement,), _ = parse(text, env)
    assert isinstance(statement, Setting)
    return statement.name, statement.value


def error(text: str, env: Env | None = None) -> FsurfError:
    with pytest.raises(FsurfError) as info:
        parse(text, env)
    return info.value


def where(text: str, env: Env | None = None) -> tuple[str, int, int]:
    err = error(text, env)
    return err.message, err.line, err.column


# ---- expressions -------------------------------------------------------------


@pytest.mark.parametrize(
    "text, value",
    [
        ("x - 2", X - 2),
        ("x - 0.5", X - sympy.Rational(1, 2)),
        ("x - .5", X - sympy.Rational(1, 2)),
        ("x - 1e-3", X - sympy.Rational(1, 1000)),
        ("x - 2.5E+4", X - 25000),
        ("x - 2.", X - 2),
    ],
)
def test_numbers_are_exact(text, value):
    assert expr(text) == value


def test_coordinates_and_constants():
    assert expr("x + y + z") == X + Y + Z
    assert expr("x - pi") == X - sympy.pi
    assert expr("x - e") == X - sympy.E
    assert expr("x - tau") == X - 2 * sympy.pi
    assert X.is_real and expr("x").free_symbols == {X}


@pytest.mark.parametrize(
    "text, value",
    [
        ("x + y * z", X + Y * Z),
        ("x - y - z", X - Y - Z),
        ("x / y / z", X / Y / Z),
        ("x / y", sympy.Mul(X, sympy.Pow(Y, -1))),
        ("x^2", X**2),
        ("x**2", X**2),
        ("-x^2", -(X**2)),
        ("x * 2^-1", X / 2),
        ("x * 2^3^2", 512 * X),
        ("x^y^z", X ** (Y**Z)),
        ("-x", -X),
        ("+x", X),
        ("x * -y", -X * Y),
        ("- -x", X),
        ("(x + 1) * 2", 2 * X + 2),
        ("x^-y", X ** (-Y)),
        ("x^2^-1", X ** sympy.Rational(1, 2)),
    ],
)
def test_operators_and_precedence(text, value):
    assert expr(text) == value


@pytest.mark.parametrize(
    "text, value",
    [
        ("2x", 2 * X),
        ("3 sin(x)", 3 * sympy.sin(X)),
        ("(x+1)(x-1)", (X + 1) * (X - 1)),
        ("x y", X * Y),
        ("x y z", X * Y * Z),
        ("2x^2", 2 * X**2),
        ("2 pi x", 2 * sympy.pi * X),
        ("x -y", X - Y),
        ("x - y", X - Y),
        ("1/2x", X / 2),
        ("sin(x)cos(y)", sympy.sin(X) * sympy.cos(Y)),
        ("x^2 y", X**2 * Y),
        ("2(x + 1)", 2 * X + 2),
        ("x(y + 1)", X * (Y + 1)),
        ("x (y + 1)", X * (Y + 1)),
        ("pi(x)", sympy.pi * X),
    ],
)
def test_implicit_multiplication(text, value):
    assert expr(text) == value


def test_exponent_letter_e():
    assert expr("x - 2e") == X - 2 * sympy.E
    assert expr("x - 2e3") == X - 2000
    assert expr("x - 2e-3") == X - sympy.Rational(2, 1000)
    assert expr("e^x") == sympy.exp(X)
    assert expr("x e") == sympy.E * X


@pytest.mark.parametrize(
    "text, value",
    [
        ("sin(x)", sympy.sin(X)),
        ("cos(x)", sympy.cos(X)),
        ("tan(x)", sympy.tan(X)),
        ("asin(x)", sympy.asin(X)),
        ("acos(x)", sympy.acos(X)),
        ("atan(x)", sympy.atan(X)),
        ("atan2(y, x)", sympy.atan2(Y, X)),
        ("sinh(x)", sympy.sinh(X)),
        ("cosh(x)", sympy.cosh(X)),
        ("tanh(x)", sympy.tanh(X)),
        ("exp(x)", sympy.exp(X)),
        ("log(x)", sympy.log(X)),
        ("sqrt(x)", sympy.sqrt(X)),
        ("cbrt(x)", Cbrt(X)),
        ("abs(x)", sympy.Abs(X)),
        ("sign(x)", sympy.sign(X)),
        ("min(x)", X),
        ("min(x, y, z)", sympy.Min(X, Y, Z)),
        ("max(x, y)", sympy.Max(X, Y)),
        ("hypot(x, y)", sympy.sqrt(X**2 + Y**2)),
        ("sin (x)", sympy.sin(X)),
    ],
)
def test_builtin_functions(text, value):
    assert expr(text) == value


def test_builtin_table():
    assert BUILTIN_FUNCTIONS["atan2"] == (2, 2)
    assert BUILTIN_FUNCTIONS["min"] == (1, None)
    assert BUILTIN_FUNCTIONS["sin"] == (1, 1)
    assert CONSTANTS == ("pi", "e", "tau")
    assert METHODS == ("certified", "robust", "newton", "monotone")


def test_cbrt_is_real():
    assert expr("x - cbrt(-8)") == X + 2


# ---- equations -----------------------------------------------------------------


def test_equation_is_lhs_minus_rhs():
    (eq,), env = parse("sin(x) sin(y) sin(z) = -0.1")
    assert eq == Equation(
        sympy.sin(X) * sympy.sin(Y) * sympy.sin(Z) + sympy.Rational(1, 10),
        "sin(x) sin(y) sin(z) = -0.1",
        1,
        1,
    )
    assert env == Env()


def test_bare_expression_means_zero():
    assert expr("x^2+y^2+z^2-1") == X**2 + Y**2 + Z**2 - 1


def test_equation_text_is_stripped_statement():
    statements, _ = parse("  x = 1 ;  y = (1 +\n 2)  # note\n")
    assert [s.text for s in statements] == ["x = 1", "y = (1 +\n 2)"]
    assert [(s.line, s.column) for s in statements] == [(1, 3), (1, 12)]


def test_equation_without_coordinates():
    assert where("a := 1\n2 = a") == (
        "the equation has no x, y or z, so it defines no surface",
        2,
        1,
    )
    assert where("x - x + 1")[0].startswith("the equation has no x, y or z")


def test_two_equals_is_a_syntax_error():
    assert where("x = y = z") == ("unexpected '=' — an equation has only one '='", 1, 7)
    assert where("(x = y)")[1:] == (1, 4)


def test_division_by_zero():
    assert where("x = 1/0")[0] == "this is infinite or undefined (a division by zero?)"


# ---- definitions ---------------------------------------------------------------


def test_parameter_stays_a_symbol():
    statements, env = parse("a := 0.3\nx^2 + y^2 + z^2 = a")
    assert statements[0] == Definition("a", "parameter", 0.3, 1, 1)
    assert statements[1].expr == X**2 + Y**2 + Z**2 - A
    assert env.parameters == {"a": 0.3}


def test_constant_parameter_is_a_float():
    (d,), env = parse("a := pi/4")
    assert d.kind == "parameter" and d.value == pytest.approx(math.pi / 4)
    assert isinstance(d.value, float)


def test_expression_definition_is_substituted():
    statements, env = parse("a := 0.3; b := 2a; r := sqrt(x^2+y^2)\nr = b")
    assert statements[1] == Definition("b", "expression", 2 * A, 1, 11)
    assert statements[2].kind == "expression"
    assert statements[3].expr == sympy.sqrt(X**2 + Y**2) - 2 * A
    assert env.expressions == {"b": 2 * A, "r": sympy.sqrt(X**2 + Y**2)}


def test_function_definition_and_call():
    statements, env = parse("g(u, v) := u^2 + v^2\ng(x, y + 1) = 1")
    u, v = sympy.Symbol("u", real=True), sympy.Symbol("v", real=True)
    assert statements[0].kind == "function"
    assert statements[0].value == (("u", "v"), u**2 + v**2)
    assert statements[1].expr == X**2 + (Y + 1) ** 2 - 1
    assert env.functions == {"g": (("u", "v"), u**2 + v**2)}


def test_function_arguments_shadow_everything():
    _, env = parse("a := 2; g(x, a) := x - a")
    assert expr("g(y, z)", env) == Y - Z
    assert expr("g(a, x)", env) == A - X  # substituted at once, not in turn


def test_function_body_may_use_coordinates_and_parameters():
    _, env = parse("a := 2; g(u) := u + a x")
    assert expr("g(y)", env) == Y + A * X


def test_definitions_see_only_earlier_ones():
    assert where("f(u) := f(u)") == ("unknown function 'f'", 1, 9)
    assert where("b := 2c; c := 1")[0] == "unknown name 'c'"


def test_name_before_paren_multiplies_when_not_a_function():
    _, env = parse("a := 0.5; r := x^2")
    assert expr("a(x + 1)", env) == A * (X + 1)
    assert expr("r(y)", env) == X**2 * Y
    assert where("a(x, y)", env) == ("'a' is not a function", 1, 1)


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("x := 1", "'x' is a coordinate and cannot be redefined", 1),
        ("pi := 3", "'pi' is a constant and cannot be redefined", 1),
        ("e := 3", "'e' is a constant and cannot be redefined", 1),
        ("sin := 3", "'sin' is a built-in function and cannot be redefined", 1),
        ("sin(u) := u", "'sin' is a built-in function and cannot be redefined", 1),
        ("none := 3", "'none' is a keyword and cannot be redefined", 1),
        ("g(u, u) := u", "argument 'u' appears twice", 6),
        ("g(sin) := 1", "'sin' is built in and cannot be an argument name", 3),
        ("2a := 1", "the left of ':=' must be a name (a := 0.3) or a function "
         "(g(u, v) := u^2 + v^2)", 1),
        ("g(u + 1) := 1", "the left of ':=' must be a name (a := 0.3) or a function "
         "(g(u, v) := u^2 + v^2)", 1),
    ],
)  # fmt: skip
def test_bad_definitions(text, message, column):
    assert where(text) == (message, 1, column)


def test_redefinition_replaces():
    _, env = parse("a := 1; a := x")
    assert env.parameters == {} and env.expressions == {"a": X}
    _, env = parse("a := x; a := 2")
    assert env.parameters == {"a": 2.0} and env.expressions == {}


def test_parameter_in_use_must_stay_constant():
    message, line, column = where("a := 3; b := 2a; a := x")
    assert message == "'a' is a parameter used by 'b', so it must stay a constant"
    assert (line, column) == (1, 18)


def test_parameter_value_must_be_real():
    assert where("a := sqrt(-1)")[0].startswith("sqrt(-1) is not real")
    assert where("a := 1e400")[0] == "this number is too large for a double (about 1.8e308 at most)"
    assert parse("a := 7.23588701629865e+303", Env())[0][0].value == 7.23588701629865e303  # near the top too


# ---- Env -----------------------------------------------------------------------


def test_env_is_never_mutated():
    env = Env()
    _, env1 = parse("a := 1; r := x^2; g(u) := u", env)
    assert env == Env() and env.parameters == {} and env.functions == {}
    _, env2 = parse("a := 2; c := 3", env1)
    assert env1.parameters == {"a": 1.0}
    assert env2.parameters == {"a": 2.0, "c": 3.0}
    with pytest.raises(FsurfError):
        parse("d := 4; oops(", env2)
    assert "d" not in env2.names()


def test_env_with_parameter_and_names():
    _, env = parse("a := 1; r := x^2; g(u) := u")
    env2 = env.with_parameter("a", 0.25)
    assert env2.parameters == {"a": 0.25} and env.parameters == {"a": 1.0}
    assert env.with_parameter("b", 2).parameters == {"a": 1.0, "b": 2.0}
    assert env.names() == ["a", "g", "r"]
    with pytest.raises(FsurfError, match="coordinate"):
        env.with_parameter("x", 1)


def test_parse_without_env():
    statements, env = parse("x = 1")
    assert env == Env() and len(statements) == 1


# ---- settings ------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, value",
    [
        ("size 512x512", (512, 512)),
        ("size 640x480", (640, 480)),
        ("size 640 x 480", (640, 480)),
        ("size 640X480", (640, 480)),
        ("size 512", (512, 512)),
        ("size 1x32768", (1, 32768)),
        ("size 5e2x5e2", (500, 500)),
    ],
)
def test_size(text, value):
    assert setting(text) == ("size", value)
    assert all(isinstance(n, int) for n in setting(text)[1])


@pytest.mark.parametrize("value", ["-5x5", "0x5", "1e9x1e9", "512.5x512", "40000", "5e5000x1"])
def test_bad_size(value):
    message = f"image size must be whole numbers from 1 to 32768, got {value}"
    assert where(f"size {value}") == (message, 1, 6)


def test_bounds():
    assert setting("bounds -5:5") == ("bounds", ((-5.0, 5.0),) * 3)
    assert setting("bounds -5:5, -5:5, -2:2") == (
        "bounds",
        ((-5.0, 5.0), (-5.0, 5.0), (-2.0, 2.0)),
    )
    assert setting("bounds -pi:pi")[1][0] == pytest.approx((-math.pi, math.pi))
    assert setting("bounds none") == ("bounds", None)


def test_bad_bounds():
    assert where("bounds 5:5") == ("bounds need min < max, got 5:5", 1, 8)
    assert where("bounds -1:1, 3:2, 0:1") == ("bounds need min < max, got 3:2", 1, 14)
    assert where("bounds -1:1, -1:1")[0] == "bounds takes one range or three (x, y, z), got 2"
    message = where("bounds 5 -5")[0]
    assert message.startswith("unexpected end of input") and "bounds -5:5" in message


def test_vectors():
    assert setting("eye 12, 9, 15") == ("eye", (12.0, 9.0, 15.0))
    assert setting("look_at 0,0,0") == ("look_at", (0.0, 0.0, 0.0))
    assert setting("lookat 1, 2, 3") == ("look_at", (1.0, 2.0, 3.0))
    assert setting("up 0,1,0") == ("up", (0.0, 1.0, 0.0))
    name, value = setting("eye pi/2, pi/2, pi/2 - 2pi/180")
    assert value == pytest.approx((math.pi / 2, math.pi / 2, math.pi / 2 - math.pi / 90))
    assert setting("eye -3, 2, 8") == ("eye", (-3.0, 2.0, 8.0))


def test_bad_vectors():
    assert where("eye 1, 2") == ("eye takes three numbers x, y, z, got 2", 1, 1)
    assert where("up 0, 0, 0") == ("up must not be 0, 0, 0", 1, 4)
    assert where("eye 1, x, 2") == ("a setting value cannot use x, y or z", 1, 8)


def test_fov():
    assert setting("fov 40") == ("fov", 40.0)
    assert where("fov 180") == ("fov must be between 0 and 180 degrees, got 180", 1, 5)
    assert where("fov -1")[0] == "fov must be between 0 and 180 degrees, got -1"


def test_orbit():
    assert setting("orbit theta=30, phi=20, distance=20") == (
        "orbit",
        {"theta": 30.0, "phi": 20.0, "distance": 20.0},
    )
    assert setting("orbit phi = -10") == ("orbit", {"phi": -10.0})
    assert where("orbit thta=3") == ("unknown orbit key 'thta' — did you mean 'theta'?", 1, 7)
    assert where("orbit theta=1, theta=2") == ("'theta' is given twice", 1, 16)
    assert where("orbit distance=0")[0] == "distance must be greater than 0, got 0"
    assert where("orbit theta=1 phi=2") == (
        "unexpected '=' (write orbit as: orbit theta=30, phi=20, distance=20)",
        1,
        18,
    )


def test_method():
    for method in METHODS:
        assert setting(f"method {method}") == ("method", method)
    assert where("method newtn") == ("unknown method 'newtn' — did you mean 'newton'?", 1, 8)
    assert where("method fast")[0] == "unknown method 'fast' (choose certified, robust, newton, monotone)"


@pytest.mark.parametrize(
    "text, rgb",
    [
        ('front "#ffcc00"', (1.0, 0.8, 0.0)),
        ('front "#fc0"', (1.0, 0.8, 0.0)),
        ('front "#FFCC00"', (1.0, 0.8, 0.0)),
        ("front white", (1.0, 1.0, 1.0)),
        ('front "black"', (0.0, 0.0, 0.0)),
        ("front Red", (1.0, 0.0, 0.0)),
        ("front 1, 0.5, 0", (1.0, 0.5, 0.0)),
        ("front grey", (128 / 255,) * 3),
        ("front gray", (128 / 255,) * 3),
    ],
)
def test_colours(text, rgb):
    name, value = setting(text)
    assert name == "front" and value == pytest.approx(rgb)


def test_colour_settings():
    assert setting("back gold")[0] == "back"
    assert setting("background 0.1, 0.1, 0.2") == ("background", (0.1, 0.1, 0.2))
    for colour in ("white", "black", "grey", "red", "green", "blue", "gold", "orange", "purple",
                   "teal"):  # fmt: skip
        assert setting(f"back {colour}")[0] == "back"


def test_bad_colours():
    assert where("front golld") == ("unknown colour 'golld' — did you mean 'gold'?", 1, 7)
    assert where('front "#ffcc0"') == ('a hex colour is "#rgb" or "#rrggbb", got "#ffcc0"', 1, 7)
    assert where("front 255, 0, 0") == (
        'colour parts go from 0 to 1, got 255 (for 0-255 use "#rrggbb")',
        1,
        7,
    )
    assert where("front 0.5")[0] == 'a colour is a name, a "#rrggbb" string or r, g, b'
    assert where("front #fc0") == (
        "'#' starts a comment, so a hex colour needs quotes: front \"#fc0\"",
        1,
        6,
    )


def test_aa():
    assert setting("aa 2") == ("aa", 2)
    assert where("aa 9") == ("aa must be a whole number from 1 to 8, got 9", 1, 4)
    assert where("aa 1.5")[0] == "aa must be a whole number from 1 to 8, got 1.5"


def test_set():
    assert setting("set max_steps=500, tol=1e-9") == ("set", {"max_steps": 500.0, "tol": 1e-09})
    assert SETTINGS_KEYS == (
        "max_steps",
        "min_step",
        "max_step",
        "tol",
        "max_distance",
        "polynomial",
        "adaptive_aa",
        "skip_empty",
    )
    for key in MARCH_KEYS:
        assert setting(f"set {key} = 2") == ("set", {key: 2.0})
    assert where("set tool=1") == ("unknown setting 'tool' — did you mean 'tol'?", 1, 5)
    assert where("set tol=0") == ("tol must be greater than 0, got 0", 1, 5)


def test_setting_values_use_parameters():
    _, env = parse("a := 2; b := 3a")
    assert setting("eye a, b, 2b + 1", env) == ("eye", (2.0, 6.0, 13.0))
    assert setting("fov 10 a", env) == ("fov", 20.0)


def test_save():
    assert parse('save "out.png"')[0] == [Save("out.png", 1, 1)]
    assert parse("save out.png")[0] == [Save("out.png", 1, 1)]
    assert parse("save renders/my-surface_2.exr")[0][0].path == "renders/my-surface_2.exr"
    assert parse("save ~/a.png; x = 1")[0][0].path == "~/a.png"
    assert parse("save 'two words.png'")[0][0].path == "two words.png"
    assert where('save ""') == ("save needs a file name", 1, 6)
    assert where('save "out.png') == ("unclosed string", 1, 6)


def test_mesh():
    assert parse('mesh "out.stl"')[0] == [Mesh("out.stl", None, 1, 1)]
    assert parse("mesh part.ply resolution 256")[0] == [Mesh("part.ply", 256, 1, 1)]
    assert parse("n := 32; mesh a.obj resolution 2 n")[0][1].resolution == 64
    assert where('mesh ""') == ("mesh needs a file name", 1, 6)
    assert where("mesh a.stl resolution 2.5")[0] == "the resolution is a whole number of cells, got 2.5"
    assert where("mesh a.stl resolution 0")[1:] == (1, 23)
    assert parse("resolution := 3; x = resolution")[1].parameters == {"resolution": 3.0}  # a keyword only in mesh
    assert "'mesh' at the start of a statement begins a setting" in where("mesh := 1")[0]


# ---- keywords and the contextual lexer -----------------------------------------


def test_keywords_are_names_inside_expressions():
    _, env = parse("upper := 2; sizes := 3; eyes := 4")
    upper, sizes, eyes = (parameter(n) for n in ("upper", "sizes", "eyes"))
    assert expr("x = upper sizes eyes e", env) == X - upper * sizes * eyes * sympy.E
    assert expr("x = e") == X - sympy.E
    assert where("x = size") == ("unknown name 'size'", 1, 5)
    _, env = parse("size_x := 2")
    assert env.parameters == {"size_x": 2.0}


def test_keyword_at_statement_start():
    assert where("size*2") == (
        "'size' at the start of a statement begins a setting, written like: size 512x512",
        1,
        5,
    )
    assert where("up := 3")[0].startswith("'up' at the start of a statement begins a setting")
    assert where("x = 1\neye") == ("'eye' needs a value, written like: eye 12, 9, 15", 2, 4)
    assert where("save")[0] == "'save' needs a value, written like: save \"out.png\""


def test_keywords_match_the_grammar():
    grammar = (ROOT / "grammar" / "fsurf.lark").read_text()
    found = set()
    for word in re.findall(r"^[A-Z_]+\.2: /([a-z_?]+)\\b/", grammar, re.M):
        found |= {word.replace("_?", "_"), word.replace("_?", "")}
    # animate's and mesh's words are keywords only inside them; in only after a definition's value
    assert found == set(KEYWORDS) | set(ANIMATE_WORDS) | set(MESH_WORDS) | {RANGE_WORD}


def test_every_alias_has_one_method():
    from fsurf.lang.parse import _Builder

    grammar = (ROOT / "grammar" / "fsurf.lark").read_text()
    rules = "\n".join(line.split("//")[0] for line in grammar.splitlines())
    aliases = set(re.findall(r"->\s*(\w+)", rules))
    assert {"equation", "definition", "size", "call", "sum", "product", "pow"} <= aliases
    for alias in aliases:
        assert callable(getattr(_Builder, alias, None)), alias
        assert alias in _Builder.__dict__, alias


# ---- scripts ---------------------------------------------------------------------


def test_script_with_comments_and_separators():
    script = """
# a torus
size 256x256   # small
a := 0.3; R := 2

torus := (sqrt(x^2 + y^2) - R)^2 + z^2   # named
torus = a^2
eye 12, 9, 15; fov 40
save "torus.png"
"""
    statements, env = parse(script, source="torus.fsurf")
    kinds = [type(s).__name__ for s in statements]
    assert kinds == [
        "Setting", "Definition", "Definition", "Definition", "Equation", "Setting", "Setting",
        "Save",
    ]  # fmt: skip
    eq = statements[4]
    assert eq.expr == (sympy.sqrt(X**2 + Y**2) - parameter("R")) ** 2 + Z**2 - A**2
    assert (eq.line, eq.column) == (7, 1)
    assert statements[6] == Setting("fov", 40.0, 8, 16)
    assert env.names() == ["R", "a", "torus"]


def test_newline_inside_parentheses_continues():
    statements, _ = parse("x = (1 +\n2\n)\ny = sin(\n  x\n)")
    assert [s.expr for s in statements] == [X - 3, Y - sympy.sin(X)]
    assert expr("atan2(\n  y,\n  x\n) = 0") == sympy.atan2(Y, X)


def test_backslash_continues_a_line():
    statements, _ = parse("x = 1 + \\\n 2\ny = 1")
    assert [s.expr for s in statements] == [X - 3, Y - 1]
    assert statements[0].text == "x = 1 + \\\n 2"


def test_blank_and_comment_only_scripts():
    assert parse("") == ([], Env())
    assert parse("\n\n# nothing\n;;\n") == ([], Env())


def test_crlf_line_endings():
    statements, _ = parse("a := 1\r\nx = a\r\n")
    assert statements[1].expr == X - A and statements[1].line == 2


# ---- errors ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, message, line, column",
    [
        ("x +", "missing operand after '+'", 1, 4),
        ("x = 2 *", "missing operand after '*'", 1, 8),
        ("x ^ ", "missing operand after '^'", 1, 4),
        ("x y ^", "missing operand after '^'", 1, 6),
        ("2x **", "missing operand after '**'", 1, 6),
        ("x ** )", "missing operand after '**'", 1, 6),
        ("x = -", "missing operand after '-'", 1, 6),
        ("x + )", "missing operand after '+'", 1, 5),
        ("sin(x +)", "missing operand after '+'", 1, 8),
        ("(((x /)))", "missing operand after '/'", 1, 7),
        ("x =", "missing operand after '='", 1, 4),
        ("x =\ny", "missing operand after '='", 1, 4),
        ("a :=", "missing operand after ':='", 1, 5),
        ("atan2(y,)", "missing operand after ','", 1, 9),
        ("eye 1, 2,", "missing operand after ',' (write eye as: eye 12, 9, 15)", 1, 10),
        ("x)", "unexpected ')'", 1, 2),
        ("sin(x))", "unexpected ')'", 1, 7),
        ("x $ 2", "unexpected character '$'", 1, 3),
        ("x = 2 < y", "unexpected character '<': fsurf draws surfaces F = 0: there are no inequalities", 1, 7),
        ("x 2", "missing operator before '2'", 1, 3),
        ("sin(x) 2.5", "missing operator before '2.5'", 1, 8),
        ("(x + 1) 3", "missing operator before '3'", 1, 9),
        ("x^2 3", "missing operator before '3'", 1, 5),
        ("x = y == z", "unexpected '=' — an equation has only one '='", 1, 7),
        ("sin(x, y,", "missing operand after ','", 1, 10),
        ("orbit phi=2,", "missing operand after ',' (write orbit as: orbit theta=30, phi=20, distance=20)", 1, 13),
        ("x := 1 = 2", "unexpected '='", 1, 8),
        ("y = 1;\nx ; )", "unexpected ')'", 2, 5),
        ("size 512 512", "unexpected '512' (write size as: size 512x512)", 1, 10),
        (
            "method 2",
            "'method' at the start of a statement begins a setting, written like: "
            "method certified | robust | newton | monotone",
            1,
            8,
        ),
    ],
)
def test_syntax_errors(text, message, line, column):
    assert where(text) == (message, line, column)


def test_missing_close_paren():
    message, line, column = where("sin(x")
    assert message == ("unexpected end of input — is a ')' missing? (the '(' at line 1, column 4 is open)")
    assert (line, column) == (1, 6)
    message, line, column = where("x = (1 +\n 2\n\n")
    assert message.startswith("unexpected end of input — is a ')' missing?")
    assert "line 1, column 5" in message and (line, column) == (2, 3)
    message, line, column = where("z = sin(x\ny = 1")
    assert message == "unexpected '=' — is a ')' missing on line 1?" and (line, column) == (2, 3)


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("sinn(x)", "unknown function 'sinn' — did you mean 'sin'?", 1),
        ("x + foo(x)", "unknown function 'foo'", 5),
        ("atan2(x)", "atan2 takes 2 arguments, got 1", 1),
        ("x = sin(x, y)", "sin takes 1 argument, got 2", 5),
        ("min()", "min takes at least 1 argument, got 0", 1),
        ("hypot(x)", "hypot takes 2 arguments, got 1", 1),
        ("xy + z", "unknown name 'xy' — write x*y or x y", 1),
        ("x = xyz", "unknown name 'xyz' — write x*y*z or x y z", 5),
        ("pix", "unknown name 'pix' — write pi*x or pi x", 1),
        ("foo + x", "unknown name 'foo'", 1),
        ("tua + x", "unknown name 'tua' — did you mean 'tau'?", 1),
        ("sin + x", "'sin' is a function — write sin(...)", 1),
        ("x = 1 + xy(z)", "unknown name 'xy' — write x*y or x y", 9),
        ("a = x", "unknown name 'a' (to define it, write a := ...)", 1),
        ("x - 2^99999", "this power is too large to compute exactly", 5),
        ("x - 1e99999", "the number 1e99999 is out of range", 5),
    ],
)
def test_name_errors(text, message, column):
    assert where(text) == (message, 1, column)


def test_name_errors_use_user_names():
    _, env = parse("a := 1; g(u) := u; alpha := 3")
    assert where("ax", env)[0] == "unknown name 'ax' — write a*x or a x"
    assert where("x = gg(x)", env)[0] == "unknown function 'gg' — did you mean 'g'?"
    assert where("x = g(x, y)", env)[0] == "g takes 1 argument, got 2"
    assert where("x = g", env)[0] == "'g' is a function — write g(u)"
    assert where("x = alpah", env)[0] == "unknown name 'alpah' — did you mean 'alpha'?"


def test_error_shows_caret_and_source():
    with pytest.raises(FsurfError) as info:
        parse("a := 1\nx = sinn(y)", source="scene.fsurf")
    err = info.value
    assert err.text == "a := 1\nx = sinn(y)"
    assert err.source == "scene.fsurf"
    assert str(err) == (
        "error: scene.fsurf: line 2, column 5: unknown function 'sinn' — did you mean 'sin'?\n  x = sinn(y)\n      ^"
    )
    assert str(error("x +")).endswith("\n  x +\n     ^")


def test_errors_carry_no_lark_cause():
    err = error("x +")
    assert err.__cause__ is None and err.__suppress_context__


# ---- safety --------------------------------------------------------------------------


def test_parse_never_evaluates_user_text():
    for path in (ROOT / "fsurf" / "lang").glob("*.py"):
        source = path.read_text()
        for banned in ("eval(", "exec(", "sympify", "parse_expr"):
            assert banned not in source, (path.name, banned)


def test_hostile_input_is_an_error_not_code():
    for text in ("__import__('os')", "x.__class__", "x = [1]", "lambda: 0"):
        with pytest.raises(FsurfError):
            parse(text)


_PIECES = [
    "x", "y", "a", "g", "(", ")", ",", "+", "-", "*", "/", "^", "**", "=", ":=", ":", ";", "\n",
    "2", "0.5", "1e3", "e", "pi", "sin", "atan2", "size", "bounds", "eye", "orbit", "theta",
    "method", "front", '"#fc0"', "red", "aa", "set", "tol", "save", "out.png", "none", "# c",
    "\\\n", "512x512", "$", '"', "1/0", "-1", "animate", "from", "to", "ease", "frames", "in-out",
]  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(_PIECES), max_size=10))
def test_any_input_gives_statements_or_a_located_error(pieces):
    text = " ".join(pieces)
    env = parse("a := 1; g(u) := u^2")[1]
    try:
        parse(text, env)
    except FsurfError as err:
        assert err.message and err.text == text
        assert 1 <= err.line <= max(1, len(text.splitlines())) and err.column >= 1
        assert "^" in str(err).splitlines()[-1]


def test_switches_take_zero_or_one():
    from fsurf.scene import scene_from_text

    scene = scene_from_text("x^2+y^2+z^2=1; set polynomial=0, tol=1e-8")
    assert not scene.switch("polynomial") and scene.switch("adaptive_aa") and scene.switch("skip_empty")
    with pytest.raises(FsurfError, match="polynomial is a switch: 1 \\(on\\) or 0 \\(off\\), got 2"):
        parse("set polynomial=2", Env())


# ---- animate ------------------------------------------------------------------------


def test_animate_statement():
    statements, _ = parse("a := 1\nanimate a from 0 to 2pi ease in, theta from 0 to 360, frames 12, fps 30")
    animate = statements[-1]
    assert isinstance(animate, Animate) and (animate.frames, animate.fps, animate.line) == (12, 30.0, 2)
    a, theta = animate.sweeps
    assert (a.name, a.start, a.end, a.ease) == ("a", 0.0, 2 * math.pi, "in")
    assert (theta.name, theta.end, theta.ease, theta.column) == ("theta", 360.0, "linear", 34)
    assert parse("animate fov from 40 to 20 ease")[0][0].sweeps[0].ease == "in-out"
    assert parse("animate phi from 0 to 10")[0][0].frames == 60  # the default
    # its words are keywords only inside it
    assert expr("from := 1; to := 2; ease := 3; frames := 4; x + from + to + ease + frames") is not None


@pytest.mark.parametrize(
    "text, message, column",
    [
        ("animate b from 0 to 1", "unknown name 'b': animate sweeps parameters and theta, phi, distance, fov"
         " (define it first: b := 0.5)", 9),
        ("animate aa from 0 to 1", "unknown name 'aa' — did you mean 'a'?", 9),
        ("animate thetta from 0 to 1", "unknown name 'thetta' — did you mean 'theta'?", 9),
        ("animate y from 0 to 1", "'y' is a coordinate of the surface, not a value: animate a parameter instead", 9),
        ("animate a from 0 to 1, a from 1 to 2", "'a' is swept twice (one sweep a name)", 24),
        ("animate a from 0 to 1, frames 0", "frames must be a whole number from 1 to 100000, got 0", 31),
        ("animate a from 0 to 1, frames 1.5", "frames must be a whole number from 1 to 100000, got 1.5", 31),
        ("animate a from 0 to 1 ease sideways", "unknown ease 'sideways' (choose ease, ease in-out, ease in,"
         " ease out)", 28),
        ("animate distance from 10 to 0", "distance must be greater than 0, got 10 to 0", 9),
        ("animate frames 10", "animate needs something to sweep, as in: animate a from 0 to 1, frames 60", 1),
        ("animate a from 0 to x", "a setting value cannot use x, y or z", 21),
        ("animate", "'animate' needs a value, written like: animate a from 0 to 1, theta from 0 to 360 ease,"
         " frames 120", 8),
    ],
)  # fmt: skip
def test_animate_errors(text, message, column):
    assert where(text, parse("a := 1")[1]) == (message, 1, column)


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_numbers_keep_every_bit_of_a_double(value):
    """What animate appends to a frame's text, repr(float), parses back to the same double."""
    (definition,), _ = parse(f"a := {value!r}")
    (orbit,), _ = parse(f"orbit theta={value!r}")
    assert definition.value == value and orbit.value["theta"] == value
