"""Text → statements: equations as sympy expressions, definitions, settings, saves, meshes.

The syntax lives in one place, `grammar/fsurf.lark`; this module walks lark's
tree and builds sympy objects directly, so user text never reaches Python's or
sympy's string evaluators. Every mistake becomes one `FsurfError` sentence
with the line and column of the fault, so the CLI and the REPL can show it
with a caret.

Plain polynomial text (numbers, x, y, z, parameters, + - * / ^ and
juxtaposition: what a pasted 10,000-term polynomial is made of) is read by
fsurf.lang.plain's scanner instead, which builds the same Equation several
times faster and leaves everything else, every error included, to the
grammar.

Definitions are kept in an immutable `Env`: `parse` returns a new one, and a
REPL that hits an error simply keeps the old.
"""

from __future__ import annotations

import difflib
import os
import re

import sympy
from lark import Token, Tree, UnexpectedCharacters, UnexpectedInput, UnexpectedToken
from lark.visitors import Interpreter

from fsurf.camera import fov_problem
from fsurf.errors import FsurfError
from fsurf.lang import plain
from fsurf.lang.canonical import AXIS, monomial, polynomial_sum
from fsurf.lang.grammar import _parser
from fsurf.lang.plain import fraction
from fsurf.lang.statements import Animate, Definition, Env, Equation, Mesh, Save, Setting, Sweep
from fsurf.lang.words import (
    CAMERA_SWEEPS,
    COLOURS,
    CONSTANTS,
    DEFAULT_FPS,
    DEFAULT_FRAMES,
    EASES,
    FOURIER,
    FUNCTIONS,
    MAX_FRAMES,
    METHODS,
    ORBIT_KEYS,
    SETTINGS_KEYS,
    SWITCH_KEYS,
    VIEWS,
    reserved,
)
from fsurf.symbols import COORDINATES, Cbrt, parameter

# how each built-in function is built (fsurf.lang.words.FUNCTIONS has their argument counts)
_BUILDERS = {
    "sin": sympy.sin,
    "cos": sympy.cos,
    "tan": sympy.tan,
    "asin": sympy.asin,
    "acos": sympy.acos,
    "atan": sympy.atan,
    "atan2": sympy.atan2,
    "sinh": sympy.sinh,
    "cosh": sympy.cosh,
    "tanh": sympy.tanh,
    "exp": sympy.exp,
    "log": sympy.log,
    "sqrt": sympy.sqrt,
    "cbrt": Cbrt,
    "abs": sympy.Abs,
    "sign": sympy.sign,
    "min": sympy.Min,
    "max": sympy.Max,
    "hypot": lambda a, b: sympy.sqrt(a**2 + b**2),
}
_SUPERSCRIPTS = str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789")
_DOMAINS = {"sqrt": "numbers ≥ 0", "log": "numbers > 0", "asin": "-1 to 1", "acos": "-1 to 1"}  # where each is real
_FOURIER_USAGE = 'fourier("a.npy")  or  fourier(a.npy, box=-1:1, periodic=true)'
# option → (the FourierSpec field, the words it takes); terms and upsample take whole numbers
_FOURIER_WORDS = {
    "periodic": ("periodic", {"true": True, "false": False}),
    "select": ("select", {"largest": "largest", "lowest": "lowest"}),
    "eval": ("eval_mode", {"spline": "spline", "direct": "direct"}),
    "damping": ("damping", {"none": "none", "lanczos": "lanczos"}),
}
_FOURIER_COUNTS = {"terms": (1, 10**8), "upsample": (1, 16)}
_CONSTANT_VALUES = {"pi": sympy.pi, "e": sympy.E, "tau": 2 * sympy.pi}
_COORDINATES = {str(s): s for s in COORDINATES}
_USAGE = {
    "size": "size 512x512",
    "bounds": "bounds -5:5  or  bounds -5:5, -5:5, -2:2  or  bounds none",
    "eye": "eye 12, 9, 15",
    "look_at": "look_at 0, 0, 0",
    "lookat": "lookat 0, 0, 0",
    "up": "up 0, 1, 0",
    "fov": "fov 40",
    "orbit": "orbit theta=30, phi=20, distance=20",
    "method": "method " + " | ".join(METHODS),
    "view": "view " + " | ".join(VIEWS),
    "front": 'front gold  or  front "#ffcc00"  or  front 1, 0.8, 0',
    "back": 'back gold  or  back "#ffcc00"  or  back 1, 0.8, 0',
    "background": 'background white  or  background "#202020"',
    "aa": "aa 2",
    "set": "set max_steps=500, tol=1e-9",
    "save": 'save "out.png"',
    "mesh": 'mesh "out.stl"  or  mesh "out.ply" resolution 256',
    "animate": "animate a from 0 to 1, theta from 0 to 360 ease, frames 120",
}
_KEYWORD_TYPES = {k.upper() for k in _USAGE} - {"LOOKAT"}  # the grammar's terminal names
_MAX_POWER = 4096  # largest exact number ** number


def parse(
    text: str, env: Env | None = None, source: str = "<input>", tree: Tree | None = None, folder: str | None = None
):
    """Parse a script: returns (statements, new Env); raises FsurfError.

    `env` holds earlier definitions and is not changed; the returned Env adds
    the definitions made in `text`, each seeing only those before it. `tree`:
    lark's tree of `text` when the caller has it already (fsurf.lang.meaning).
    `folder`: where relative data file names lead (the current folder when None).
    """
    env = Env() if env is None else env
    fast = _plain_equation(text, env)
    if fast is not None:
        return [fast], env
    try:
        tree = _parser().parse(text) if tree is None else tree
    except UnexpectedInput as err:
        raise _syntax_error(err, text, source) from None
    _check_nesting(tree, text, source)
    builder = _Builder(text, env, source, os.getcwd() if folder is None else folder)
    statements = [builder.visit(statement) for statement in tree.children]
    return statements, builder.env


def _plain_equation(text: str, env: Env) -> Equation | None:
    """The Equation of plain polynomial text, read without the grammar (fsurf.lang.plain); None for anything else.

    What the builder would refuse as too large is left to the grammar too, so
    that its message and position are the grammar's.
    """
    found = plain.equation(text, env)
    if found is None:
        return None
    equation, size = found
    if size is None:
        size, depth = _measure(equation.expr, {})
        if depth > MAX_DEPTH:
            return None
    return equation if size <= MAX_SIZE else None


# ---- the parser ------------------------------------------------------------

MAX_NESTING = 100  # calls, powers, signs and brackets inside one another: deeper is refused, in one sentence
MAX_DEPTH = MAX_NESTING + 10  # sympy levels, which definitions can stack up: sympy.diff recurses about 7 frames a level
MAX_SIZE = 200_000  # sympy nodes, written out as a tree: what definitions that reuse an argument can grow to
_NESTING = frozenset({"sum", "product", "neg", "plus", "pow", "call", "fourier", "group"})  # the tree nodes that nest


def _measure(expr: sympy.Basic, known: dict) -> tuple[int, int]:
    """(the number of nodes of `expr` written out as a tree, its depth); `known` remembers shared parts."""
    stack = [expr]
    while stack:
        node = stack[-1]
        if node in known:
            stack.pop()
            continue
        pending = [a for a in node.args if a not in known]
        if pending:
            stack.extend(pending)
            continue
        stack.pop()
        parts = [known[a] for a in node.args]
        known[node] = (1 + sum(p[0] for p in parts), 1 + max((p[1] for p in parts), default=0))
    return known[expr]


def _check_nesting(tree: Tree, text: str, source: str) -> None:
    """Refuse expressions nested deeper than MAX_NESTING, before anything recursive walks them.

    The walk keeps its own stack, so ten thousand `sin(` are refused as
    quickly as three; sums and products are flat, so their length never counts.
    """
    stack = [(child, 0) for child in tree.children if isinstance(child, Tree)]
    while stack:
        node, depth = stack.pop()
        depth += node.data in _NESTING
        if depth > MAX_NESTING:
            message = (
                f"this nests deeper than {MAX_NESTING} levels (calls, powers, signs and brackets inside one "
                f"another), the most fsurf takes"
            )
            line, column = _position(node)
            raise FsurfError(message, text=text, line=line, column=column, source=source)
        stack.extend((child, depth) for child in node.children if isinstance(child, Tree))


# ---- syntax errors -----------------------------------------------------------

# Error classes that the parser's state decides, each defined by inputs that
# end in it (UnexpectedInput.match_examples). Errors that depend on the token
# rather than the state are the rules in _syntax_message.
_SYNTAX_EXAMPLES = {
    "operand": [
        "x +", "x -", "x *", "x /", "x ^", "x y ^", "-", "+", "(", "sin(", "sin(x,",
        "sin(x, y,", "x =", "a :=", "bounds 1:", "bounds 1:2,", "bounds 1:2, 3:4,", "eye 1,",
        "eye 1, 2,", "orbit theta=", "orbit theta=1,", "orbit theta=1, phi=2,",
        "fourier(a, box=", "fourier(a, box=1:", "fourier(a, box=(", "fourier(a, box=(1:2,",
        "animate a from", "animate a from 1 to", "animate frames", "animate fps", "animate a from 0 to 1,",
    ],
    "keyword": list(_USAGE),  # a keyword with nothing usable after it
    "fourier_file": ["fourier("],
    "fourier_next": ["fourier(a", "fourier('a'"],
    "fourier_option": ["fourier(a,"],
    "range": ["a := 1 in"],
}  # fmt: skip
_LEADING_NUMBER = re.compile(r"(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?")


class _ByState:
    """A parser state compared by its LALR state alone.

    lark's ParserState also compares stack depth, so an error inside
    parentheses would never match the top-level examples above.
    """

    def __init__(self, state):
        self.position = state.position

    def __eq__(self, other):
        return getattr(other, "position", None) == self.position

    __hash__ = None


def _syntax_error(err: UnexpectedInput, text: str, source: str) -> FsurfError:
    """The FsurfError for what lark found wrong, at the offending token."""
    if isinstance(err, UnexpectedCharacters):
        char = text[err.pos_in_stream]
        message = "unclosed string" if char in "\"'" else _unexpected_character(char)
        return FsurfError(message, text=text, line=err.line, column=err.column, source=source)
    token = getattr(err, "token", None)
    if not isinstance(err, UnexpectedToken) or token.type == "$END":
        # lark's end-of-input token borrows the position of the last real token
        has_end = token is not None and (token.end_line or 0) > 0
        line, column = (token.end_line, token.end_column) if has_end else _end_of(text)
        token = Token("$END", "")
    else:
        line, column = token.line, token.column
    message = _syntax_message(err, token, text, line)
    return FsurfError(message, text=text, line=line, column=column, source=source)


# Characters people paste that the language does not read as typed (grammar/fsurf.lark lists those it does):
# what to type instead.
_PASTED = {
    "√": "√ is written sqrt(...), as in sqrt(1 - x^2)",
    "∛": "∛ is written cbrt(...)",
    "–": "a dash: type - for minus",
    "—": "a dash: type - for minus",
    "‐": "a hyphen: type - for minus",
    "∗": "type * to multiply",
    "“": 'curly quotes: type plain quotes "..."',
    "”": 'curly quotes: type plain quotes "..."',
    "‘": "curly quotes: type plain quotes '...'",
    "’": "curly quotes: type plain quotes '...'",
    "≤": "fsurf draws surfaces F = 0: there are no inequalities",
    "≥": "fsurf draws surfaces F = 0: there are no inequalities",
    "≠": "fsurf draws surfaces F = 0: there are no inequalities",
    "<": "fsurf draws surfaces F = 0: there are no inequalities",
    ">": "fsurf draws surfaces F = 0: there are no inequalities",
    "∞": "there is no infinity in the language: type a large number",
    "½": "type 1/2",
    "¼": "type 1/4",
    "¾": "type 3/4",
    "τ": "type tau",
    "°": "angles in expressions are radians: type pi/180 for a degree",
}


def _unexpected_character(char: str) -> str:
    """The message for a character the grammar does not take, saying what to type where a person would wonder."""
    import unicodedata

    shown = char if char.isprintable() else f"U+{ord(char):04X}"
    if char in _PASTED:
        return f"unexpected character '{shown}': {_PASTED[char]}"
    name = unicodedata.name(char, "")
    if not char.isprintable() or unicodedata.category(char) in ("Zs", "Zl", "Zp", "Cf"):
        return f"unexpected invisible character {shown}" + (f" ({name.lower()})" if name else "") + ": delete it"
    if name.startswith("GREEK") and "LETTER" in name:
        word = name.split("LETTER ", 1)[1].lower()
        return f"unexpected character '{char}': names are ASCII letters, digits and _ (write {word})"
    if name.startswith("SUBSCRIPT"):
        return f"unexpected character '{char}' ({name.lower()}): names are ASCII letters, digits and _"
    if name.startswith("VULGAR FRACTION"):
        return f"unexpected character '{char}' ({name.lower()}): type it as a fraction, a/b"
    return f"unexpected character '{shown}'"


def _syntax_message(err: UnexpectedInput, token: Token, text: str, line: int) -> str:
    parser = getattr(err, "interactive_parser", None)
    stack = list(parser.parser_state.value_stack) if parser else []
    tokens = [t for t in stack if isinstance(t, Token)]  # of the unfinished statement
    prev = stack[-1] if stack else None
    keyword = next((t for t in tokens if t.type in _KEYWORD_TYPES), None)
    opens = [t for t in tokens if t.type == "LPAR"]
    label = None
    if getattr(err, "state", None) is not None:
        err.state = _ByState(err.state)
        label = err.match_examples(_parser().parse, _SYNTAX_EXAMPLES, use_accepts=False)

    if label == "operand" and isinstance(prev, Token):
        return f"missing operand after '{prev}'" + _usage_hint(keyword)
    if label == "fourier_file":
        return f"fourier takes a file first, written like: {_FOURIER_USAGE}"
    if label == "fourier_next":
        return (
            f"unexpected {_describe(token)} in fourier(...): options follow the file after a comma, "
            "as in fourier(a.npy, box=-1:1) (quote a file name that has spaces)"
        )
    if label == "fourier_option":
        return f"unexpected {_describe(token)}: fourier options are key=value, as in fourier(a.npy, box=-1:1)"
    if label == "range" or (label != "operand" and any(t.type == "IN" for t in tokens)):
        return "a parameter's range is written lo:hi, as in a := 0.3 in 0:1"
    if label == "keyword" and keyword is not None:
        usage = _USAGE[str(keyword)]
        after = text[keyword.end_pos :].split("\n", 1)[0].split()
        if str(keyword) in ("front", "back", "background") and after and after[0].startswith("#"):
            return f"'#' starts a comment, so a hex colour needs quotes: {keyword} \"{after[0]}\""
        if token.type in ("$END", "_NL", "SEMICOLON"):
            return f"'{keyword}' needs a value, written like: {usage}"
        return f"'{keyword}' at the start of a statement begins a setting, written like: {usage}"
    if token.type == "$END" and opens:
        where = f"line {opens[-1].line}, column {opens[-1].column}"
        return f"unexpected end of input — is a ')' missing? (the '(' at {where} is open)"
    if opens and opens[-1].line < line:
        return f"unexpected {_describe(token)} — is a ')' missing on line {opens[-1].line}?"
    number = _LEADING_NUMBER.match(token)  # (lark re-lexes a stray token, so its type varies)
    if number and (isinstance(prev, Tree) or (isinstance(prev, Token) and prev.type in _OPERAND_ENDS)):
        return f"missing operator before '{number[0]}'" + _usage_hint(keyword)
    if token.type == "EQUAL" and keyword is None and any(t.type == "EQUAL" for t in tokens):
        return "unexpected '=' — an equation has only one '='"
    return f"unexpected {_describe(token)}" + _usage_hint(keyword)


_OPERAND_ENDS = ("NAME", "NUMBER", "RPAR")


def _usage_hint(keyword: Token | None) -> str:
    return f" (write {keyword} as: {_USAGE[str(keyword)]})" if keyword is not None else ""


def _describe(token: Token) -> str:
    if token.type == "$END":
        return "end of input"
    if token.type == "_NL":
        return "end of line"
    return f"'{token}'"


def _end_of(text: str) -> tuple[int, int]:
    lines = text.rstrip().splitlines() or [""]
    return len(lines), len(lines[-1]) + 1


# ---- names -----------------------------------------------------------------


def _split(word: str, known) -> list[str] | None:
    """The fewest known names that concatenate to `word` (two or more), or None."""
    best: list[list[str] | None] = [[]] + [None] * len(word)
    for end in range(1, len(word) + 1):
        for start in range(end):
            part = word[start:end]
            if best[start] is not None and part in known:
                candidate = best[start] + [part]
                if best[end] is None or len(candidate) < len(best[end]):
                    best[end] = candidate
    parts = best[-1]
    return parts if parts and len(parts) > 1 else None


def _did_you_mean(word: str, candidates) -> str:
    close = difflib.get_close_matches(word, sorted(candidates), n=1)
    return f" — did you mean '{close[0]}'?" if close else ""


def _hex_colour(text: str) -> tuple[float, float, float] | None:
    digits = text[1:] if text.startswith("#") else ""
    if len(digits) == 3:
        digits = "".join(c * 2 for c in digits)
    if len(digits) != 6 or not all(c in "0123456789abcdefABCDEF" for c in digits):
        return None
    return tuple(int(digits[i : i + 2], 16) / 255 for i in (0, 2, 4))


def _position(at) -> tuple[int, int]:
    """(line, column) where a token or a tree starts: its first token's (the tree keeps the tokens at its edges)."""
    token = _edge_token(at, 0)
    return token.line, token.column


def _extent(tree: Tree) -> tuple[int, int]:
    """The offsets in the text where a tree starts and ends."""
    return _edge_token(tree, 0).start_pos, _edge_token(tree, -1).end_pos


def _edge_token(at, end: int) -> Token:
    """The first (end 0) or last (end -1) token of a tree, found without recursion."""
    while not isinstance(at, Token):
        at = at.children[end]
    return at


_BRACKETS = frozenset({"LPAR", "RPAR"})


def _inner(tree: Tree) -> list:
    """A tree's children less the brackets it keeps for its positions."""
    return [c for c in tree.children if not (isinstance(c, Token) and c.type in _BRACKETS)]


def _plural(n: int) -> str:
    return f"{n} argument" + ("" if n == 1 else "s")


# ---- the tree walker -----------------------------------------------------------


class _Builder(Interpreter):
    """Turns statement trees into statements; one method per grammar alias."""

    def __init__(self, text: str, env: Env, source: str, folder: str):
        self.text, self.env, self.source = text, env, source
        self.folder = folder  # where a relative fourier() file name leads
        self.scope: dict[str, sympy.Symbol] = {}  # function arguments in a body
        self._sizes: dict = {}  # sympy expression → (tree size, depth), for _check_size
        self._powers: dict = {}  # (base, exponent) → base^exponent: a long polynomial repeats a few

    def fail(self, message: str, at) -> FsurfError:
        line, column = _position(at)
        return FsurfError(message, text=self.text, line=line, column=column, source=self.source)

    # statements

    def equation(self, tree):
        lhs = tree.children[0]
        if len(tree.children) == 2 and lhs.data == "name":
            name = str(lhs.children[0])
            if not (self._is_value(name) or name in self.env.functions or name in FUNCTIONS):
                hint = f"{self._unknown_name(name)} (to define it, write {name} := ...)"
                raise self.fail(hint, lhs)
        sides = self.visit_children(tree)
        if len(sides) == 1:
            expr = sides[0]
        else:  # lhs - rhs, term by term: a long polynomial stays on polynomial_sum's fast path
            expr = polynomial_sum([*sympy.Add.make_args(sides[0]), *(-t for t in sympy.Add.make_args(sides[1]))])
        self._check_finite(expr, tree)
        if not expr.free_symbols & set(COORDINATES):
            raise self.fail("the equation has no x, y or z, so it defines no surface", tree)
        start, end = _extent(tree)
        text = self.text[start:end].strip()
        return Equation(expr, text, *_position(tree))

    def definition(self, tree):
        lhs, rhs, *in_range = tree.children
        if lhs.data == "name":
            name = self._definable(lhs.children[0])
            value = self.visit(rhs)
            self._check_finite(value, rhs)
            kind = "expression" if value.free_symbols else "parameter"
            if kind == "parameter":
                value = self._real(value, rhs)
        elif lhs.data == "call" and all(a.data == "name" for a in _inner(lhs)[1:]):
            name = self._definable(lhs.children[0])
            args = [a.children[0] for a in _inner(lhs)[1:]]
            for i, arg in enumerate(args):
                if str(arg) in FUNCTIONS or str(arg) in CONSTANTS:
                    raise self.fail(f"'{arg}' is built in and cannot be an argument name", arg)
                if str(arg) in args[:i]:
                    raise self.fail(f"argument '{arg}' appears twice", arg)
            self.scope = {str(a): sympy.Symbol(str(a), real=True) for a in args}
            try:
                body = self.visit(rhs)
            finally:
                self.scope = {}
            self._check_finite(body, rhs)
            kind, value = "function", (tuple(str(a) for a in args), body)
        elif lhs.data == "fourier":
            raise self.fail(reserved(FOURIER), lhs)
        else:
            raise self.fail(
                "the left of ':=' must be a name (a := 0.3) or a function (g(u, v) := u^2 + v^2)",
                lhs,
            )
        self._check_still_constant(name, kind, lhs)
        span = self._parameter_range(name, kind, value, in_range[1]) if in_range else None
        self.env = self.env._define(name, kind, value, span)
        return Definition(name, kind, value, *_position(tree), range=span)

    def _parameter_range(self, name: str, kind: str, value, tree) -> tuple[float, float]:
        """`a := 0.3 in 0:1`: the range of a parameter, which must hold its value."""
        if kind != "parameter":
            raise self.fail(f"only a parameter (a constant, as in a := 0.3 in 0:1) has a range; '{name}' is not", tree)
        lo, hi = (self._constant(c) for c in tree.children)
        if not lo < hi:
            raise self.fail(f"a range needs min < max, got {lo:g}:{hi:g}", tree)
        if not lo <= value <= hi:
            raise self.fail(f"{name} := {value:g} is outside its range {lo:g}:{hi:g}", tree)
        return (lo, hi)

    def size(self, tree):
        value = tree.children[1]
        parts = [fraction(p) for p in re.split(r"[ \t]*[xX][ \t]*", str(value))]
        if not all(p is not None and p.denominator == 1 and 1 <= p <= 32768 for p in parts):
            raise self.fail(f"image size must be whole numbers from 1 to 32768, got {value}", value)
        width, height = (parts * 2)[:2] if len(parts) == 1 else parts
        return self._setting(tree, (int(width), int(height)))

    def bounds(self, tree):
        items = tree.children[1:]
        if isinstance(items[0], Token):  # none
            return self._setting(tree, None)
        if len(items) not in (1, 3):
            raise self.fail(f"bounds takes one range or three (x, y, z), got {len(items)}", tree)
        pairs = tuple(self.visit(item) for item in items)
        return self._setting(tree, pairs * 3 if len(pairs) == 1 else pairs)

    def range(self, tree):
        lo, hi = (self._constant(c) for c in tree.children)
        if not lo < hi:
            raise self.fail(f"bounds need min < max, got {lo:g}:{hi:g}", tree)
        return (lo, hi)

    def eye(self, tree):
        return self._setting(tree, self._vector(tree))

    def look_at(self, tree):
        return self._setting(tree, self._vector(tree))

    def up(self, tree):
        vector = self._vector(tree)
        if not any(vector):
            raise self.fail("up must not be 0, 0, 0", tree.children[1])
        return self._setting(tree, vector)

    def fov(self, tree):
        value = self._constant(tree.children[1])
        problem = fov_problem(value, "fov")
        if problem:
            raise self.fail(problem, tree.children[1])
        return self._setting(tree, value)

    def orbit(self, tree):
        values = self._assignments(tree, ORBIT_KEYS, "orbit key")
        if values.get("distance", 1) <= 0:
            raise self.fail(f"distance must be greater than 0, got {values['distance']:g}", tree)
        return self._setting(tree, values)

    def set(self, tree):
        values = self._assignments(tree, SETTINGS_KEYS, "setting")
        for assignment in tree.children[1:]:
            key = str(assignment.children[0])
            if key in SWITCH_KEYS:
                if values[key] not in (0, 1):
                    raise self.fail(f"{key} is a switch: 1 (on) or 0 (off), got {values[key]:g}", assignment)
            elif values[key] <= 0:
                raise self.fail(f"{key} must be greater than 0, got {values[key]:g}", assignment)
        return self._setting(tree, values)

    def method(self, tree):
        name = tree.children[1]
        if str(name) not in METHODS:
            hint = _did_you_mean(str(name), METHODS) or f" (choose {', '.join(METHODS)})"
            raise self.fail(f"unknown method '{name}'{hint}", name)
        return self._setting(tree, str(name))

    def view(self, tree):
        name = tree.children[1]
        if str(name) not in VIEWS:
            hint = _did_you_mean(str(name), VIEWS) or f" (choose {', '.join(VIEWS)})"
            raise self.fail(f"unknown view '{name}'{hint}", name)
        return self._setting(tree, str(name))

    def front(self, tree):
        return self._setting(tree, self.visit(tree.children[1]))

    def back(self, tree):
        return self._setting(tree, self.visit(tree.children[1]))

    def background(self, tree):
        return self._setting(tree, self.visit(tree.children[1]))

    def colour(self, tree):
        items = tree.children
        if len(items) == 1 and isinstance(items[0], Token):  # "#ffcc00" or "gold"
            text = str(items[0])[1:-1]
            rgb = _hex_colour(text) or self._named_colour(text, items[0])
        elif len(items) == 1 and items[0].data == "name":  # gold
            rgb = self._named_colour(str(items[0].children[0]), items[0])
        elif len(items) == 3:  # 1, 0.8, 0
            rgb = tuple(self._constant(item) for item in items)
            for item, value in zip(items, rgb, strict=True):
                if not 0 <= value <= 1:
                    raise self.fail(
                        f'colour parts go from 0 to 1, got {value:g} (for 0-255 use "#rrggbb")',
                        item,
                    )
        else:
            raise self.fail('a colour is a name, a "#rrggbb" string or r, g, b', tree)
        return rgb

    def aa(self, tree):
        value = self._constant(tree.children[1])
        if not (value.is_integer() and 1 <= value <= 8):
            raise self.fail(f"aa must be a whole number from 1 to 8, got {value:g}", tree.children[1])
        return self._setting(tree, int(value))

    def save(self, tree):
        path = tree.children[1]
        text = str(path)[1:-1] if path.type == "STRING" else str(path)
        if not text.strip():
            raise self.fail("save needs a file name", path)
        return Save(text, *_position(tree))

    def mesh(self, tree):
        path = tree.children[1]
        text = str(path)[1:-1] if path.type == "STRING" else str(path)
        if not text.strip():
            raise self.fail("mesh needs a file name", path)
        resolution = None
        if len(tree.children) > 2:
            value = self._constant(tree.children[3])
            if not (value.is_integer() and value >= 1):
                raise self.fail(f"the resolution is a whole number of cells, got {value:g}", tree.children[3])
            resolution = int(value)
        return Mesh(text, resolution, *_position(tree))

    def animate(self, tree):
        sweeps: dict[str, Sweep] = {}
        given: dict[str, float] = {}
        for item in tree.children[1:]:
            if item.data != "animate_sweep":
                word, value = self.visit(item)
                if word in given:
                    raise self.fail(f"'{word}' is given twice", item)
                given[word] = value
                continue
            sweep = self.visit(item)
            if sweep.name in sweeps:
                raise self.fail(f"'{sweep.name}' is swept twice (one sweep a name)", item)
            sweeps[sweep.name] = sweep
        if not sweeps:
            raise self.fail("animate needs something to sweep, as in: animate a from 0 to 1, frames 60", tree)
        frames = int(given.get("frames", DEFAULT_FRAMES))
        fps = given.get("fps", DEFAULT_FPS)
        return Animate(tuple(sweeps.values()), frames, fps, *_position(tree), _extent(tree)[1])

    def animate_sweep(self, tree):
        name, _, start, _, end, *ease = tree.children
        word = str(name)
        if word in _COORDINATES:
            raise self.fail(f"'{word}' is a coordinate of the surface, not a value: animate a parameter instead", name)
        if word not in self.env.parameters and word not in CAMERA_SWEEPS:
            what = f"parameters and {', '.join(CAMERA_SWEEPS)}"
            hint = _did_you_mean(word, [*self.env.parameters, *CAMERA_SWEEPS])
            if word in self.env.expressions or word in self.env.functions:
                kind = "a named expression" if word in self.env.expressions else "a function"
                message = f"'{word}' is {kind}, not a parameter: animate sweeps {what}"
            elif hint:
                message = f"unknown name '{word}'{hint}"
            else:
                message = f"unknown name '{word}': animate sweeps {what} (define it first: {word} := 0.5)"
            raise self.fail(message, name)
        lo, hi = self._constant(start), self._constant(end)
        if word == "distance" and not (lo > 0 and hi > 0):
            raise self.fail(f"distance must be greater than 0, got {lo:g} to {hi:g}", tree)
        if word == "fov":
            swept = f"{lo:g} to {hi:g}"
            problem = fov_problem(lo, "fov", swept) or fov_problem(hi, "fov", swept)
            if problem:
                raise self.fail(problem, tree)
        return Sweep(word, lo, hi, self.visit(ease[0]) if ease else "linear", *_position(tree))

    def ease(self, tree):
        words = [w for w in tree.children[1:] if w.type == "NAME"]
        if not words:
            return "in-out"
        kind = "-".join(str(w) for w in words)
        if kind not in EASES:
            hint = _did_you_mean(kind, EASES) or f" (choose ease, {', '.join('ease ' + e for e in EASES)})"
            raise self.fail(f"unknown ease '{kind}'{hint}", words[0])
        return kind

    def animate_frames(self, tree):
        value = self._constant(tree.children[1])
        if not (value.is_integer() and 1 <= value <= MAX_FRAMES):
            raise self.fail(f"frames must be a whole number from 1 to {MAX_FRAMES}, got {value:g}", tree.children[1])
        return "frames", int(value)

    def animate_fps(self, tree):
        value = self._constant(tree.children[1])
        if not 0 < value <= 100:
            raise self.fail(f"fps must be greater than 0 and at most 100, got {value:g}", tree.children[1])
        return "fps", value

    # expressions

    def number(self, tree):
        token = tree.children[0]
        text = str(token)
        if text.isdigit() and len(text) < 100:  # the common case, fast: a long polynomial is mostly these
            return sympy.Integer(int(text))
        value = fraction(text)
        if value is None:
            raise self.fail(f"the number {token} is out of range", token)
        return sympy.Rational(value.numerator, value.denominator)

    def name(self, tree):
        return self._value_of(tree.children[0])

    def sum(self, tree):
        """a + b - c + ...: one sympy.Add of all the terms (pairwise Adds would cost time quadratic in their number)."""
        terms, sign = [], 1
        for child in tree.children:
            if isinstance(child, Token):
                sign = -1 if child.type == "MINUS" else 1
            else:
                term = self.visit(child)
                terms.append(-term if sign < 0 else term)
        return polynomial_sum(terms)

    def product(self, tree):
        """a * b / c d ...: one sympy.Mul of all the factors, a divisor as its power -1."""
        factors, divide = [], False
        for child in tree.children:
            if isinstance(child, Token):
                divide = child.type == "SLASH"
            else:
                factor = self.visit(child)
                factors.append(sympy.Pow(factor, -1) if divide else factor)
                divide = False
        return monomial(factors) or sympy.Mul(*factors)

    def neg(self, tree):
        return -self.visit(tree.children[-1])

    def plus(self, tree):
        return self.visit(tree.children[-1])

    def group(self, tree):
        return self.visit(tree.children[1])

    def pow(self, tree):
        base, exponent = self.visit_children(tree)
        if isinstance(exponent, Token):  # x²: superscript digits
            exponent = sympy.Integer(int(str(exponent).translate(_SUPERSCRIPTS)))
        known = self._powers.get((base, exponent))
        if known is not None:
            return known
        if base.is_Number and exponent.is_Number and abs(exponent) > _MAX_POWER:
            raise self.fail("this power is too large to compute exactly", tree)
        if base.is_number and base.is_extended_negative and not exponent.is_number:
            raise self.fail(
                f"{self._snippet(tree)} is not real for most values: fsurf computes with real numbers, "
                "so a negative base needs a whole-number exponent",
                tree,
            )
        value = sympy.Pow(base, exponent)
        if not (base in AXIS and exponent.is_Integer):  # x^2, the common case, is real
            self._check_real(value, tree, base, exponent)
        self._powers[base, exponent] = value
        return value

    def call(self, tree):
        token, *arg_trees = _inner(tree)
        name = str(token)
        if self._is_value(name):  # a(x+1): implicit multiplication
            if len(arg_trees) != 1:
                raise self.fail(f"'{name}' is not a function", token)
            return sympy.Mul(self._value_of(token), self.visit(arg_trees[0]))
        if name in self.env.functions:
            params, body = self.env.functions[name]
            self._check_count(name, len(params), len(params), len(arg_trees), tree)
            args = [self.visit(a) for a in arg_trees]
            value = body.xreplace({sympy.Symbol(p, real=True): a for p, a in zip(params, args, strict=True)})
            self._check_size(value, tree)
            self._check_real(value, tree)
            return value
        if name in FUNCTIONS:
            (lo, hi), build = FUNCTIONS[name], _BUILDERS[name]
            self._check_count(name, lo, hi, len(arg_trees), tree)
            value = build(*(self.visit(a) for a in arg_trees))
            self._check_real(value, tree)
            return value
        hint = _did_you_mean(name, [*FUNCTIONS, *self.env.functions])
        if not hint and _split(name, self._value_names()):
            raise self.fail(self._unknown_name(name), token)
        raise self.fail(f"unknown function '{name}'{hint}", token)

    def fourier(self, tree):
        from fsurf.fourier import files, spec  # numpy loads only when a fourier term appears

        _, file_token, *items = _inner(tree)
        path = str(file_token)[1:-1] if file_token.type == "STRING" else str(file_token)
        if not path.strip():
            raise self.fail(f"fourier needs a file name, written like: {_FOURIER_USAGE}", file_token)
        options = self._fourier_options(items)
        asked = spec.FourierSpec(path, os.path.abspath(os.path.join(self.folder, os.path.expanduser(path))), **options)
        try:
            files.load(asked.file, path)  # a bad file is reported here, at its name
        except FsurfError as err:
            raise self.fail(err.message, file_token) from None
        return spec.term(asked)

    def _fourier_options(self, items) -> dict:
        """fourier's key=value options → FourierSpec fields; a bare range continues box=."""
        from fsurf.fourier.spec import OPTIONS

        given: dict[str, tuple[Token, list]] = {}
        for item in items:
            if item.data == "range":
                if list(given)[-1:] != ["box"]:
                    raise self.fail("a range here must follow box=, as in box=-1:1, -1:1, 0:2", item)
                given["box"][1].append(item)
                continue
            key, *value = _inner(item)
            if str(key) not in OPTIONS:
                hint = _did_you_mean(str(key), OPTIONS) or f" (choose {', '.join(OPTIONS)})"
                raise self.fail(f"unknown fourier option '{key}'{hint}", key)
            if str(key) in given:
                raise self.fail(f"'{key}' is given twice", key)
            given[str(key)] = (key, value)
        fields = {}
        for name, (key, value) in given.items():
            if name == "box":
                fields["box"] = self._fourier_box(key, value)
                continue
            if len(value) != 1 or value[0].data == "range":
                raise self.fail(f"{name} takes one value, not a range", value[0])
            if name in _FOURIER_WORDS:
                field_name, words = _FOURIER_WORDS[name]
                word = str(value[0].children[0]) if value[0].data == "name" else None
                if word not in words:
                    hint = _did_you_mean(word, words) if word else ""
                    raise self.fail(f"{name} is {' or '.join(words)}{hint}", value[0])
                fields[field_name] = words[word]
            else:
                lo, hi = _FOURIER_COUNTS[name]
                count = self._constant(value[0])
                if not (count.is_integer() and lo <= count <= hi):
                    raise self.fail(f"{name} must be a whole number from {lo} to {hi}, got {count:g}", value[0])
                fields[name] = int(count)
        if "select" in given and "terms" not in given:
            raise self.fail("select chooses which terms to keep: give terms=K too", given["select"][0])
        if "upsample" in given and fields.get("eval_mode") == "direct":
            raise self.fail("upsample is for eval=spline (eval=direct sums the series itself)", given["upsample"][0])
        return fields

    def _fourier_box(self, key, ranges):
        if not all(r.data == "range" for r in ranges):
            raise self.fail("box takes ranges lo:hi, one for all axes or three (x, y, z)", key)
        if len(ranges) not in (1, 3):
            raise self.fail(f"box takes one range or three (x, y, z), got {len(ranges)}", key)
        pairs = []
        for r in ranges:
            lo, hi = (self._constant(c) for c in r.children)
            if not lo < hi:
                raise self.fail(f"box needs min < max, got {lo:g}:{hi:g}", r)
            pairs.append((lo, hi))
        return tuple(pairs * 3 if len(pairs) == 1 else pairs)

    # helpers

    def _setting(self, tree, value) -> Setting:
        return Setting(tree.data, value, *_position(tree))

    def _is_value(self, name: str) -> bool:
        return name in self._value_names()

    def _value_names(self) -> set[str]:
        env = self.env
        return {*self.scope, *_COORDINATES, *CONSTANTS, *env.expressions, *env.parameters}

    def _value_of(self, token: Token) -> sympy.Expr:
        name = "pi" if token.type == "PI" else str(token)
        if name in self.scope:
            return self.scope[name]
        if name in _COORDINATES:
            return _COORDINATES[name]
        if name in _CONSTANT_VALUES:
            return _CONSTANT_VALUES[name]
        if name in self.env.expressions:
            return self.env.expressions[name]
        if name in self.env.parameters:
            return parameter(name)
        if name in self.env.functions:
            args = ", ".join(self.env.functions[name][0])
            raise self.fail(f"'{name}' is a function — write {name}({args})", token)
        if name in FUNCTIONS:
            raise self.fail(f"'{name}' is a function — write {name}(...)", token)
        if name == FOURIER:
            raise self.fail(f"'{name}' is a function — write {_FOURIER_USAGE}", token)
        raise self.fail(self._unknown_name(name), token)

    def _unknown_name(self, name: str) -> str:
        known = self._value_names()
        parts = _split(name, known)
        if parts:
            return f"unknown name '{name}' — write {'*'.join(parts)} or {' '.join(parts)}"
        return f"unknown name '{name}'" + _did_you_mean(name, known | set(self.env.functions))

    def _definable(self, token: Token) -> str:
        reason = reserved(str(token))
        if reason:
            raise self.fail(reason, token)
        return str(token)

    def _check_still_constant(self, name: str, kind: str, at):
        """A parameter that others use as a symbol may not become something else."""
        if name not in self.env.parameters or kind == "parameter":
            return
        symbol = parameter(name)
        users = [n for n, e in self.env.expressions.items() if symbol in e.free_symbols]
        users += [
            n for n, (args, body) in self.env.functions.items() if name not in args and symbol in body.free_symbols
        ]
        if users:
            raise self.fail(f"'{name}' is a parameter used by '{users[0]}', so it must stay a constant", at)

    def _check_size(self, expr: sympy.Expr, at) -> None:
        """Refuse what definitions expand into too large or too deep a tree for sympy (and the compiler) to walk.

        A function that uses its argument twice, applied to itself, doubles
        the expression each time: sympy shares the parts, but everything after
        it walks them as a tree. Sizes are counted over shared parts once
        (remembered across the statement), without recursion.
        """
        size, depth = _measure(expr, self._sizes)
        if depth > MAX_DEPTH:
            raise self.fail(
                f"through its definitions this nests deeper than {MAX_DEPTH} levels, the most fsurf compiles", at
            )
        if size > MAX_SIZE:
            raise self.fail(
                f"through its definitions this expands to more than {MAX_SIZE:,} operations, more than fsurf compiles",
                at,
            )

    def _check_count(self, name: str, lo: int, hi: int | None, got: int, at):
        if lo <= got and (hi is None or got <= hi):
            return
        if hi is None:
            wanted = f"at least {_plural(lo)}"
        elif lo == hi:
            wanted = _plural(lo)
        else:
            wanted = f"{lo} to {hi} arguments"
        raise self.fail(f"{name} takes {wanted}, got {got}", at)

    def _check_finite(self, expr: sympy.Expr, at):
        self._check_size(expr, at)
        if expr.has(sympy.zoo, sympy.oo, -sympy.oo, sympy.nan):
            raise self.fail("this is infinite or undefined (a division by zero?)", at)

    def _snippet(self, tree) -> str:
        """The text a tree was parsed from, on one line."""
        start, end = _extent(tree)
        return " ".join(self.text[start:end].split())

    def _check_real(self, value: sympy.Expr, tree, base=None, exponent=None) -> None:
        """Refuse what sympy proves is not a real number (sqrt(-1), log(-1), (-8)^(1/3)), in one sentence.

        F is real-valued: a negative number to a fractional power has no real
        value, so a constant one is an error here (with the real root to type
        instead) and x^(1/3) at negative x is NaN where it is rendered.
        """
        if value.is_finite is False or not (value.is_extended_real is False or value.has(sympy.I)):
            return
        what = self._snippet(tree)
        if base is not None and base.is_Rational and base < 0 and exponent.is_Rational:
            p, q, b = int(exponent.p), int(exponent.q), -base
            if q % 2 == 0:
                raise self.fail(f"{what} is not real: a negative number has no real root of even order", tree)
            if q == 3:
                root = f"cbrt({base})" + ("" if p == 1 else f"^{p}")
            else:
                root = ("-" if p % 2 else "") + f"{b}^({exponent})"
            raise self.fail(f"{what} is not real; use {root}", tree)
        name = str(tree.children[0]) if tree.data == "call" else None
        domain = f" ({name} takes {_DOMAINS[name]})" if name in _DOMAINS else ""
        if value.free_symbols:
            raise self.fail(f"{what} is never real{domain}: fsurf computes with real numbers", tree)
        raise self.fail(f"{what} is not real{domain}: fsurf computes with real numbers", tree)

    def _real(self, expr: sympy.Expr, at) -> float:
        if expr.is_Rational:  # rounded once, exactly (int / int is): repr(float) reads back as itself
            try:
                return int(expr.p) / int(expr.q)
            except OverflowError:
                raise self.fail("this number is too large for a double (about 1.8e308 at most)", at) from None
        value = expr.evalf()
        if not (value.is_real and value.is_finite):
            raise self.fail(f"this is not a finite real number: {value}", at)
        return float(value)

    def _constant(self, tree) -> float:
        """The value of a setting's expression; parameters take their current value."""
        expr = self.visit(tree)
        if expr.free_symbols & set(COORDINATES):
            raise self.fail("a setting value cannot use x, y or z", tree)
        values = {parameter(n): sympy.Float(v) for n, v in self.env.parameters.items()}
        return self._real(expr.xreplace(values), tree)

    def _vector(self, tree) -> tuple[float, float, float]:
        keyword, *items = tree.children
        if len(items) != 3:
            raise self.fail(f"{keyword} takes three numbers x, y, z, got {len(items)}", tree)
        return tuple(self._constant(item) for item in items)

    def _assignments(self, tree, keys, what: str) -> dict[str, float]:
        values: dict[str, float] = {}
        for assignment in tree.children[1:]:
            key, expr = assignment.children
            if str(key) not in keys:
                hint = _did_you_mean(str(key), keys) or f" (choose {', '.join(keys)})"
                raise self.fail(f"unknown {what} '{key}'{hint}", key)
            if str(key) in values:
                raise self.fail(f"'{key}' is given twice", key)
            values[str(key)] = self._constant(expr)
        return values

    def _named_colour(self, name: str, at) -> tuple[float, float, float]:
        if name.lower() in COLOURS:
            return _hex_colour(COLOURS[name.lower()])
        hint = _did_you_mean(name.lower(), COLOURS)
        if name.startswith("#"):
            raise self.fail(f'a hex colour is "#rgb" or "#rrggbb", got "{name}"', at)
        raise self.fail(f"unknown colour '{name}'{hint}", at)
