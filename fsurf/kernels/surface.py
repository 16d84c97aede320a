"""sympy F → generated Python source → numba surface kernel f(x, y, z, p) → (F, Fx, Fy, Fz).

F is first rewritten where a cheap, value-preserving form is much shorter
(`rewritten`: Horner's form of an expanded polynomial, common factors pulled
out), sympy differentiates it, `sympy.cse` shares the work between F and its
gradient, and a small printer with one explicit table turns the result into
readable Python (`--show-code` prints it, with its operation count). The source is written to the cache
directory under a name made from its hash and imported from there, so numba's
own on-disk cache works (numba cannot cache functions made with `exec`): the
same equation in a new process loads in milliseconds instead of compiling.

Every kernel has the same numba signature, `SURFACE_SIGNATURE`, so the
marchers take it as a first-class function and are compiled once for all
equations. Parameters (`a := 0.3`) are read from the array `p`, which makes
them runtime arguments: a new value never recompiles anything. Fourier terms
(`fourier("a.npy")`) are data in `p` too: after the parameters come one offset
per term, then each term's block; the source calls `fsurf.fourier.evaluate.fourier_eval`
once per distinct term and point, so new data never recompiles a kernel.
"""

from __future__ import annotations

import functools
import keyword
import re
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import sympy

from fsurf.errors import FsurfError
from fsurf.fourier import spec as fourier_spec
from fsurf.kernels.cache import digest, load_generated
from fsurf.kernels.signatures import SURFACE_SIGNATURE, runtime_array
from fsurf.symbols import COORDINATES, Cbrt

KERNEL_FORMAT = 1
MAX_OPERATIONS = 20_000  # beyond this, differentiation has exploded: refuse clearly
SIMPLIFY_MAX_OPERATIONS = 150  # larger F are compiled as written: rewriting them costs more time than it saves
SIMPLIFY_MAX_DEGREE = 8  # polynomials of higher degree are not expanded (their expansion grows too fast)
SIMPLIFY_GAIN = 0.8  # a rewriting is compiled only when F takes at most this share of its operations as written

_loaded: dict[str, Kernel] = {}
_lock = threading.Lock()
compile_count = 0  # kernels compiled (not loaded from any cache) in this process


@dataclass(frozen=True)
class Kernel:
    """A compiled surface: the numba function, its source, and how it was made."""

    surface: object  # numba dispatcher with SURFACE_SIGNATURE
    source: str
    expr: sympy.Expr
    parameters: tuple[str, ...]
    path: Path
    compile_s: float  # seconds spent compiling or loading in this process
    cached: bool  # True when numba loaded it from the on-disk cache
    operations: int  # operation count of the generated code
    fourier: tuple = ()  # a fsurf.fourier.series.FourierTerm per fourier_eval call, in the order of their offsets in p
    gradient_bound: float | None = None  # a bound on |∇F| when F is numbers times fourier terms plus a constant
    tables: tuple = ()  # a long polynomial's monomials (fsurf.kernels.monomials), after the fourier blocks in p

    def parameter_array(self, values: dict[str, float]) -> np.ndarray:
        """The `p` argument: parameter values in the kernel's order, then each fourier term's offset and data."""
        return runtime_array(self.parameters, values, [term.block for term in self.fourier] + list(self.tables))


# --- the printer -------------------------------------------------------------

# One table from sympy functions to the code they become. Anything not here
# (and not handled by a case in `Printer.expr`) is refused with a clear error.
FUNCTIONS = {
    sympy.sin: "math.sin",
    sympy.cos: "math.cos",
    sympy.tan: "math.tan",
    sympy.asin: "math.asin",
    sympy.acos: "math.acos",
    sympy.atan: "math.atan",
    sympy.atan2: "math.atan2",
    sympy.sinh: "math.sinh",
    sympy.cosh: "math.cosh",
    sympy.tanh: "math.tanh",
    sympy.asinh: "math.asinh",
    sympy.acosh: "math.acosh",
    sympy.atanh: "math.atanh",
    sympy.exp: "math.exp",
    sympy.log: "math.log",
    sympy.Abs: "abs",
    sympy.sign: "sign",
    sympy.Heaviside: "heaviside",
    sympy.Min: "min",
    sympy.Max: "max",
    Cbrt: "cbrt",
    sympy.re: "",  # all values are real: re(u) = u
}

# Small helpers the table refers to, emitted only when used.
HELPERS = {
    "sign": "def sign(u):\n    return 1.0 if u > 0.0 else (-1.0 if u < 0.0 else u)\n",
    "heaviside": ("def heaviside(u):\n    return 1.0 if u > 0.0 else (0.0 if u < 0.0 else (0.5 if u == 0.0 else u))\n"),
    "cbrt": "def cbrt(u):\n    return math.copysign(abs(u) ** (1.0 / 3.0), u)\n",
}


class Printer:
    """sympy expressions → Python/numba source text, one explicit case each."""

    def __init__(self, names: dict[sympy.Symbol, str]):
        self.names = names
        self.helpers: set[str] = set()

    def expr(self, e) -> str:
        if e in self.names:
            return self.names[e]
        if isinstance(e, sympy.Symbol):
            raise FsurfError(f"'{e}' has no value")
        if e.is_Number:
            return self.number(e)
        if e is sympy.pi or e is sympy.E:
            return repr(float(e))
        if isinstance(e, sympy.Add):
            return self.add(e)
        if isinstance(e, sympy.Mul):
            return self.mul(e)
        if isinstance(e, sympy.Pow):
            return self.pow(e)
        if isinstance(e, sympy.Piecewise):
            return self.piecewise(e)
        if isinstance(e, sympy.DiracDelta):
            return "0.0"  # zero almost everywhere: the derivative of sign and heaviside
        if isinstance(e, sympy.im):
            return "0.0"
        if isinstance(e, sympy.logic.boolalg.BooleanTrue):
            return "True"
        if isinstance(e, sympy.logic.boolalg.BooleanFalse):
            return "False"
        if isinstance(e, sympy.core.relational.Relational):
            return f"({self.expr(e.lhs)} {e.rel_op} {self.expr(e.rhs)})"
        if getattr(e, "func", None) in FUNCTIONS:
            return self.call(e)
        if e.has(sympy.I):
            raise FsurfError("this equation (or its gradient) is not real: fsurf computes with real numbers only")
        raise FsurfError(f"fsurf cannot compile '{e}': {type(e).__name__} is not supported")

    def number(self, e) -> str:
        value = float(e)
        if value != value or value in (float("inf"), float("-inf")):
            return f"float('{value}')"
        return repr(value)

    def call(self, e) -> str:
        name = FUNCTIONS[e.func]
        args = [self.expr(a) for a in e.args]
        if name == "":
            return f"({args[0]})"
        if name in HELPERS:
            self.helpers.add(name)
        if e.func is sympy.Heaviside:
            args = args[:1]  # sympy's optional H(0) argument: we use 1/2
        return f"{name}({', '.join(args)})"

    def add(self, e) -> str:
        terms = sorted(e.args, key=sympy.default_sort_key)
        out = self.expr(terms[0])
        for term in terms[1:]:
            coeff, rest = term.as_coeff_Mul()
            if coeff.is_Number and coeff < 0:
                out += f" - {self.factor(-term)}"
            else:
                out += f" + {self.factor(term)}"
        return out

    def factor(self, e) -> str:
        """An operand of `*` or `-`: parenthesised when it is a sum."""
        text = self.expr(e)
        return f"({text})" if isinstance(e, sympy.Add) else text

    def mul(self, e) -> str:
        coeff, rest = e.as_coeff_Mul()
        if coeff == -1:
            return f"-{self.factor(rest)}"
        numer, denom = [], []
        for a in sympy.Mul.make_args(e):
            if isinstance(a, sympy.Pow) and a.exp.is_Number and a.exp < 0:
                denom.append(a.base ** (-a.exp))
            elif a.is_Rational and not a.is_Integer and a.p == 1:
                denom.append(sympy.Integer(a.q))
            else:
                numer.append(a)
        top = " * ".join(self.power_operand(a) for a in numer) or "1.0"
        if not denom:
            return top
        bottom = " * ".join(self.power_operand(a) for a in denom)
        return f"{top} / {bottom if len(denom) == 1 else '(' + bottom + ')'}"

    def power_operand(self, e) -> str:
        """An operand of `*`, `/` or `**`: parenthesised unless it is a single term."""
        text = self.expr(e)
        if " " in text and not (text.endswith(")") and _balanced_call(text)) or text.startswith("-"):
            return f"({text})"
        return text

    def pow(self, e) -> str:
        base, exp = e.base, e.exp
        if exp == sympy.Rational(1, 2):
            return f"math.sqrt({self.expr(base)})"
        if exp == -sympy.Rational(1, 2):
            return f"1.0 / math.sqrt({self.expr(base)})"
        if exp.is_Integer and exp < 0:
            return f"1.0 / {self.power_operand(base ** (-exp))}"
        if exp == 2:
            b = self.power_operand(base)
            return f"{b} * {b}"
        if exp.is_Integer:
            return f"{self.power_operand(base)} ** {int(exp)}"
        return f"{self.power_operand(base)} ** {self.power_operand(exp)}"

    def piecewise(self, e) -> str:
        out = "math.nan"
        for value, cond in reversed(e.args):
            out = f"({self.expr(value)} if {self.expr(cond)} else {out})"
        return out


def _balanced_call(text: str) -> bool:
    """True for `name(...)` whose outer parentheses enclose everything after the name."""
    start = text.find("(")
    if start < 0 or not text[:start].replace(".", "").replace("_", "").isalnum():
        return False
    depth = 0
    for i, ch in enumerate(text[start:], start):
        depth += (ch == "(") - (ch == ")")
        if depth == 0:
            return i == len(text) - 1
    return False


# --- generation ----------------------------------------------------------------


def gradient(expr: sympy.Expr) -> list[sympy.Expr]:
    """∇F by sympy, refusing expressions whose derivatives explode."""
    if is_long_polynomial(expr):  # sympy.diff takes seconds over a long sum: each monomial's derivative, directly
        terms = monomials(expr)
        return [sympy.Add(*(c * e[a] * _monomial(e, a) for e, c in terms if e[a])) for a in range(3)]
    if sympy.count_ops(expr) > MAX_OPERATIONS:
        raise FsurfError(f"the equation is too large to compile (more than {MAX_OPERATIONS} operations)")
    grad = [sympy.diff(expr, c) for c in COORDINATES]
    if any(g.has(sympy.Derivative) for g in grad):
        raise FsurfError("fsurf cannot differentiate this equation symbolically")
    return grad


def _monomial(exponents, lowered: int) -> sympy.Expr:
    """x^i y^j z^k with the exponent of axis `lowered` one less: a monomial's derivative, less its factor."""
    return sympy.Mul(*(c ** (n - (a == lowered)) for a, (c, n) in enumerate(zip(COORDINATES, exponents, strict=True))))


def rewritings(expr: sympy.Expr) -> list[sympy.Expr]:
    """Shorter ways to write F: the same value wherever F as written is finite, and no finite value elsewhere.

    Only rewritings that are identities wherever F is defined, and define it
    nowhere new, are tried: pulling common factors out of sums
    (`factor_terms`) and, for expanded polynomials in x, y, z of low degree,
    Horner's form (polynomials are defined everywhere). Nothing that
    cancels a denominator or combines radicals, which would fill holes in F's
    domain, and nothing for large F, where sympy's time grows quickly.
    """
    size = sympy.count_ops(expr)
    if size > SIMPLIFY_MAX_OPERATIONS:
        return []
    candidates = [sympy.factor_terms(expr)]
    degree = degree_bound(expr) if _is_expanded_polynomial(expr) else None
    if degree is not None and degree <= SIMPLIFY_MAX_DEGREE:
        candidates.append(sympy.horner(expr, *COORDINATES))  # a factored F only grows when expanded: left alone
    return [c for c in dict.fromkeys(candidates) if c != expr and sympy.count_ops(c) < size]


def _is_expanded_polynomial(expr) -> bool:
    """True for a sum of monomials in x, y, z (coefficients may hold parameters): the form Horner's rule shortens."""
    coordinates = set(COORDINATES)
    for term in sympy.Add.make_args(expr):
        for factor in sympy.Mul.make_args(term):
            base = factor.base if isinstance(factor, sympy.Pow) and factor.exp.is_Integer and factor.exp > 0 else factor
            if base.free_symbols & coordinates and base not in coordinates:
                return False
    return isinstance(expr, sympy.Add)


def rewritten(expr: sympy.Expr) -> sympy.Expr:
    """F as the kernel compiles it: the shortest of `rewritings` when it saves a fifth of F's operations, else F.

    Judged on F alone, so that sympy differentiates and runs cse once, not once
    per candidate (that would add up to half a second to every new process).
    """
    size = sympy.count_ops(expr)
    best = min(rewritings(expr), key=sympy.count_ops, default=expr)
    return best if sympy.count_ops(best) <= SIMPLIFY_GAIN * size else expr


def degree_bound(expr) -> int | None:
    """An upper bound on F's total degree in x, y, z without expanding it; None when F is no polynomial."""
    if not expr.has(*COORDINATES):
        return 0
    if expr in COORDINATES:
        return 1
    if isinstance(expr, sympy.Add):
        parts = [degree_bound(a) for a in expr.args]
        return None if None in parts else max(parts)
    if isinstance(expr, sympy.Mul):
        parts = [degree_bound(a) for a in expr.args]
        return None if None in parts else sum(parts)
    if isinstance(expr, sympy.Pow) and expr.exp.is_Integer and expr.exp >= 0:
        base = degree_bound(expr.base)
        return None if base is None else base * int(expr.exp)
    return None


def _evaluator_hash() -> str:
    """The fourier evaluator's source hash: kernels that inline it are named by it too."""
    from fsurf.fourier.evaluate import SOURCE_HASH

    return SOURCE_HASH


# --- user text and names in generated source ------------------------------------------


def comment(label: str, text: str) -> list[str]:
    """`text` as comment lines `# label: text`, every line of it commented, nothing in it able to run.

    User text (the equation as typed, a data file's name) reaches generated
    source only through here: it is split at every line break Python or
    anyone else knows (a lone carriage return ends a line for Python), each
    piece is commented, and characters that are not printable are written as
    their escapes, so no line of it can ever be code.
    """
    lines = str(text).splitlines() or [""]
    head = f"# {label + ':':<12}"
    pad = "#" + " " * (len(head) - 1)
    return [(head if i == 0 else pad) + _printable(line) for i, line in enumerate(lines)]


def _printable(line: str) -> str:
    return "".join(ch if ch.isprintable() else ascii(ch)[1:-1] for ch in line).rstrip()


# Names the generated code uses itself; a parameter called one of these gets another name in the source.
GENERATED_NAMES = frozenset(
    {"x", "y", "z", "p", "c", "f", "fx", "fy", "fz", "math", "njit", "surface", "interval", "along_ray", "fourier_eval"}
    | set(HELPERS)
)
_GENERATED_PATTERN = re.compile(r"[tc]\d+|[xyz]\d+|q_*\d+[xyz]?|p_\d+|_.*")  # temporaries, powers, fourier values


def source_names(parameters: tuple[str, ...]) -> dict[str, str]:
    """Each parameter's name in generated source: itself when that is a plain, free identifier, else p_<i>.

    The language's names are identifiers, but they may be Python keywords
    (`lambda := 0.3`), builtins the code calls (`float`, `abs`) or names the
    generated code uses itself (`p`, `math`, `t0`): those are renamed, so a
    parameter's name can never change what the code does.
    """
    import builtins

    from fsurf.kernels import inclusion

    taken = GENERATED_NAMES | set(dir(builtins)) | set(vars(inclusion))
    out = {}
    for i, name in enumerate(parameters):
        plain = name.isidentifier() and name.isascii() and not (keyword.iskeyword(name) or keyword.issoftkeyword(name))
        if plain and name not in taken and not _GENERATED_PATTERN.fullmatch(name):
            out[name] = name
        else:
            out[name] = f"p_{i}"
    return out


def parameter_comment(parameters: tuple[str, ...], names: dict[str, str] | None = None) -> list[str]:
    """The header's `# parameters:` line: which slot of p holds each parameter, and its name in the code."""
    names = names or {}
    described = [
        f"{n} = p[{i}]" + (f" (as {names[n]})" if names.get(n, n) != n else "") for i, n in enumerate(parameters)
    ]
    return comment("parameters", ", ".join(described) or "none")


def count_operations(temps, results) -> int:
    """Arithmetic and function operations in code: the cse temporaries and the results."""
    return int(sum(sympy.count_ops(v) for _, v in temps) + sum(sympy.count_ops(v) for v in results))


def generate_source(expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "") -> tuple[str, int]:
    """The kernel's Python source for F = `expr`, and its operation count."""
    source, operations, _, _ = _generate(expr, parameters, equation)
    return source, operations


def common_parts(expr: sympy.Expr, grad, parameters: tuple[str, ...]):
    """What every generated kernel starts from: the distinct fourier calls (in `p`'s order),
    sympy's cse over F and ∇F, and the source name of every symbol.

    Returns (calls, temps, (f, fx, fy, fz), names); the point and interval printers both use it.
    """
    exprs, calls = fourier_spec.extract([expr, *grad], parameters)
    temps, results = sympy.cse(exprs, symbols=sympy.numbered_symbols("t"), order="none")
    names = {c: c.name for c in COORDINATES}
    in_source = source_names(parameters)
    names.update({sympy.Symbol(n, real=True): in_source[n] for n in parameters})
    for call in calls:
        names.update(zip(call.symbols, call.names, strict=True))
    return calls, temps, results, names


def _generate(expr: sympy.Expr, parameters: tuple[str, ...], equation: str):
    """(source, operation count, fourier calls, tables): each distinct fourier term is evaluated once."""
    in_source = source_names(parameters)
    terms = numeric_terms(expr) if is_long_polynomial(expr) else None
    if terms is not None:
        return _table_source(expr, terms, equation)
    if is_long_polynomial(expr):
        compiled, calls, slots = expr, [], range(0)
        printer = Printer({sympy.Symbol(n, real=True): in_source[n] for n in parameters})
        body, described = _polynomial_body(expr, printer)
        operations = sum(line.count(" * ") + line.count(" + ") + line.count(" - ") for line in body)
        evaluations = []
    else:
        compiled = rewritten(expr)
        grad = gradient(compiled)
        calls, temps, results, names = common_parts(compiled, grad, parameters)
        operations = count_operations(temps, results)
        plain = fourier_spec.extract([compiled, *grad], parameters)[0]  # fourier terms as symbols, as in the code
        described = f"after cse; {int(sum(sympy.count_ops(v) for v in plain))} without cse"
        if compiled != expr:
            described += f"; F alone {sympy.count_ops(compiled)}, {sympy.count_ops(expr)} as written"
        printer = Printer(names)
        slots = range(len(parameters), len(parameters) + len(calls))
        evaluations = []
        for slot, call in zip(slots, calls, strict=True):
            args = ", ".join(printer.expr(a) for a in call.args)
            evaluations.append(f"    {', '.join(call.names)} = fourier_eval(p, int(p[{slot}]), {args})")
        body = []
        for symbol, value in temps:
            body.append(f"    {symbol} = {printer.expr(value)}")
            names[symbol] = str(symbol)
        body += [f"    {name} = {printer.expr(v)}" for name, v in zip(("f", "fx", "fy", "fz"), results, strict=True)]
    code = "\n".join(evaluations + body) + "".join(HELPERS[name] for name in printer.helpers)

    header = [
        "# fsurf surface kernel: generated, do not edit.",
        *comment("equation", equation or sympy.sstr(expr)),
        *comment("F(x, y, z)", sympy.sstr(expr)),
        *(comment("compiled", sympy.sstr(compiled)) if compiled != expr else []),
        *parameter_comment(parameters, in_source),
        *[
            line
            for slot, call in zip(slots, calls, strict=True)
            for line in comment("fourier", f"{call.names[0]} = {call.spec.text()}, its data at p[int(p[{slot}])]")
        ],
        *([f"# evaluator:  fsurf.fourier.evaluate {_evaluator_hash()}"] if calls else []),
        f"# operations: {operations} (F and gradient, {described})",
        f"# kernel format {KERNEL_FORMAT}",
        *(["import math", ""] if "math." in code else []),
        "from numba import njit",
        *(["", "from fsurf.fourier.evaluate import fourier_eval"] if calls else []),
        "",
        "",
    ]
    helpers = []
    for name in sorted(printer.helpers):
        helpers += ['@njit(inline="always", error_model="numpy")', HELPERS[name], ""]
    args = [f"    {in_source[n]} = p[{i}]" for i, n in enumerate(parameters)]
    function = [
        f'@njit("{SURFACE_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def surface(x, y, z, p):",
        '    """F and its gradient (dF/dx, dF/dy, dF/dz) at one point."""',
        *args,
        *evaluations,
        *body,
        "    return f, fx, fy, fz",
        "",
    ]
    return "\n".join(header + helpers + function), operations, calls, ()


def _table_source(expr: sympy.Expr, terms, equation: str):
    """A long polynomial with numeric coefficients: its monomials as a table in p, the same code for all of them."""
    from fsurf.kernels import monomials

    block = monomials.table(terms)
    operations = 8 * len(terms)  # a Horner step of F and of each derivative per monomial
    lines = [
        "# fsurf surface kernel: generated, do not edit.",
        *comment("equation", equation or sympy.sstr(expr)),
        *comment("F(x, y, z)", f"a polynomial of {len(terms)} monomials, read from p[int(p[0])] as a table"),
        "# parameters: none",
        f"# evaluator:  fsurf.kernels.monomials {monomials.SOURCE_HASH}",
        f"# operations: {operations} (F and gradient: Horner's rule over the table; this code serves every such F)",
        f"# kernel format {KERNEL_FORMAT}",
        "from numba import njit",
        "",
        "from fsurf.kernels.monomials import polynomial_eval",
        "",
        "",
        f'@njit("{SURFACE_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def surface(x, y, z, p):",
        '    """F and its gradient (dF/dx, dF/dy, dF/dz) at one point, from the table of monomials in p."""',
        "    return polynomial_eval(p, int(p[0]), x, y, z)",
        "",
    ]
    return "\n".join(lines), operations, [], (block,)


def numeric_terms(expr: sympy.Expr):
    """A long polynomial's monomials when every coefficient is a number (its kernel is then a table), else None."""
    from fsurf.kernels.monomials import numeric_terms as terms_of

    return terms_of(expr)


# --- long polynomials ----------------------------------------------------------------------

LONG_POLYNOMIAL_TERMS = 24  # an expanded polynomial with more terms is compiled term by term (no sympy.diff, no cse)
SUM_CHUNK = 48  # terms a line: long sums are accumulated line by line (Python's compiler recurses on a long sum)


def is_long_polynomial(expr: sympy.Expr) -> bool:
    """True for an expanded polynomial in x, y, z of more than LONG_POLYNOMIAL_TERMS monomials (no fourier terms).

    sympy's diff and cse take seconds over such a sum and give nothing back:
    its gradient is a polynomial too, and its terms share only powers.
    """
    return (
        isinstance(expr, sympy.Add)
        and len(expr.args) > LONG_POLYNOMIAL_TERMS
        and not expr.has(fourier_spec.Fourier)
        and _is_expanded_polynomial(expr)
    )


def monomials(expr: sympy.Expr) -> list[tuple[tuple[int, int, int], sympy.Expr]]:
    """F's monomials ((i, j, k), coefficient), sorted; coefficients may hold parameters."""
    from fsurf.kernels.monomials import terms_of

    terms = terms_of(expr)
    return list(terms) if terms is not None else sorted(sympy.Poly(expr, *COORDINATES).terms())


def _polynomial_body(expr: sympy.Expr, printer: Printer) -> tuple[list[str], str]:
    """The kernel body of a long polynomial F: shared powers, then F and its gradient summed term by term.

    Code size and compile time stay linear in the number of terms: the
    powers x2 = x * x, x3 = x2 * x, ... are computed once, each term is its
    coefficient times at most three of them, and each sum is accumulated
    SUM_CHUNK terms a line. Coefficients that hold parameters are computed
    once from `p` (sympy's cse over them alone).
    """
    terms = monomials(expr)
    symbolic = [(e, c) for e, c in terms if not c.is_Number]
    temps, values = sympy.cse([c for _, c in symbolic], symbols=sympy.numbered_symbols("t"), order="none")
    body = []
    for symbol, value in temps:
        body.append(f"    {symbol} = {printer.expr(value)}")
        printer.names[symbol] = str(symbol)
    named = {}  # the exponents of a term whose coefficient holds parameters → its name in the code
    for m, ((e, _), value) in enumerate(zip(symbolic, values, strict=True)):
        body.append(f"    c{m} = {printer.expr(value)}")
        named[e] = f"c{m}"
    for axis, var in enumerate("xyz"):
        for n in range(2, max((e[axis] for e, _ in terms), default=0) + 1):
            body.append(f"    {var}{n} = {_power(var, n - 1)} * {var}")
    for name, axis in (("f", None), ("fx", 0), ("fy", 1), ("fz", 2)):
        parts = []
        for e, c in terms:
            if axis is None:
                parts.append(_term(c, 1, e, named.get(e)))
            elif e[axis]:
                lowered = tuple(n - (a == axis) for a, n in enumerate(e))
                parts.append(_term(c, e[axis], lowered, named.get(e)))
        parts = parts or ["0.0"]
        for start in range(0, len(parts), SUM_CHUNK):
            chunk = " + ".join(parts[start : start + SUM_CHUNK]).replace("+ -", "- ")
            body.append(f"    {name} {'=' if start == 0 else '+='} {chunk}")
    return body, f"a sum of {len(terms)} monomials over shared powers"


def _power(var: str, n: int) -> str:
    return var if n == 1 else f"{var}{n}"


def _term(coefficient, scale: int, exponents, name: str | None) -> str:
    """coefficient · scale · x^i y^j z^k as code: a number, or the coefficient's name when it holds parameters."""
    factors = [_power(var, n) for var, n in zip("xyz", exponents, strict=True) if n]
    if name is None:
        text = repr(float(coefficient * scale))
    else:
        text = name if scale == 1 else f"{float(scale)!r} * {name}"
    return " * ".join([text, *factors])


# --- compiling and caching ---------------------------------------------------------


def compile_surface(expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "") -> Kernel:
    """The compiled kernel for F = `expr`: from memory, from the disk cache, or compiled now."""
    global compile_count
    parameters = tuple(parameters)
    source, operations, calls, tables = _generated(expr, parameters, equation)
    terms = ()
    if calls:  # bad data files fail before compiling; the series' module loads only for them
        from fsurf.fourier.series import prepare

        terms = tuple(prepare(call.spec) for call in calls)
    key = digest(source)
    with _lock:
        if key not in _loaded:
            import numba  # noqa: F401  (imported before the clock starts: it is not compile time)

            start = time.perf_counter()
            module = load_generated(source, "k")
            cached = sum(module.surface.stats.cache_hits.values()) > 0
            if not cached:
                compile_count += 1
            _loaded[key] = Kernel(
                surface=module.surface,
                source=source,
                expr=expr,
                parameters=parameters,
                path=Path(module.__file__),
                compile_s=time.perf_counter() - start,
                cached=cached,
                operations=operations,
            )
        kernel = _loaded[key]
    if (kernel.expr, kernel.parameters, kernel.source) != (expr, parameters, source):
        # the same code for another equation (other parameter names, another way to write it): its own description
        kernel = replace(kernel, expr=expr, parameters=parameters, source=source, operations=operations)
    if tables:
        kernel = replace(kernel, tables=tables)
    return _with_data(kernel, expr, terms)


@functools.lru_cache(maxsize=256)
def _generated(expr: sympy.Expr, parameters: tuple[str, ...], equation: str):
    """`_generate`, remembered: a re-render (a new parameter value, a new camera) skips sympy."""
    return _generate(expr, parameters, equation)


def _with_data(kernel: Kernel, expr: sympy.Expr, terms: tuple) -> Kernel:
    """The kernel with this expression's fourier data (a cached kernel may serve other data)."""
    if not terms:
        return kernel
    bound = fourier_spec.gradient_bound(expr, {term.spec: term for term in terms})
    return replace(kernel, expr=expr, fourier=terms, gradient_bound=bound)
