"""sympy F → generated interval kernel: bounds of F and ∇F over a box, for certified marching and skipping.

Every function of the language has an inclusion function in
fsurf.kernels.inclusion; the printer here turns F (and its gradient) into
nested calls of them, one statement per cse temporary, like the point
kernel's source. It is cached the same way, so the certified marcher costs
no more compile time than one more small kernel.
"""

from __future__ import annotations

import math

import numpy as np
import sympy

from fsurf.errors import FsurfError
from fsurf.kernels import inclusion
from fsurf.kernels.signatures import INTERVAL_SIGNATURE
from fsurf.symbols import Cbrt

# --- the printer ------------------------------------------------------------------------

# One table from sympy functions to inclusion functions; n-ary min/max fold pairwise.
FUNCTIONS = {
    sympy.sin: "isin",
    sympy.cos: "icos",
    sympy.tan: "itan",
    sympy.asin: "iasin",
    sympy.acos: "iacos",
    sympy.atan: "iatan",
    sympy.atan2: "iatan2",
    sympy.sinh: "isinh",
    sympy.cosh: "icosh",
    sympy.tanh: "itanh",
    sympy.asinh: "iasinh",
    sympy.acosh: "iacosh",
    sympy.atanh: "iatanh",
    sympy.exp: "iexp",
    sympy.log: "ilog",
    sympy.Abs: "iabs",
    sympy.sign: "isign",
    sympy.Heaviside: "iheaviside",
    sympy.Min: "imin",
    sympy.Max: "imax",
    Cbrt: "icbrt",
}


class IntervalPrinter:
    """sympy expressions → nested calls of the inclusion functions above."""

    def __init__(self, names: dict[sympy.Symbol, str]):
        self.names = names
        self.used: set[str] = set()
        self.jumps: list[str] = []  # tests of where F jumps: there ∇F bounds nothing

    def call(self, name: str, *args: str) -> str:
        self.used.add(name)
        return f"{name}({', '.join(args)})"

    def expr(self, e) -> str:
        if e in self.names:
            return self.names[e]
        if isinstance(e, sympy.Symbol):
            raise FsurfError(f"'{e}' has no value")
        if e.is_Number or e is sympy.pi or e is sympy.E:
            return self.number(e)
        if isinstance(e, sympy.Add):
            terms = [self.expr(a) for a in sorted(e.args, key=sympy.default_sort_key)]
            out = terms[0]
            for t in terms[1:]:
                out = self.call("iadd", out, t)
            return out
        if isinstance(e, sympy.Mul):
            return self.mul(e)
        if isinstance(e, sympy.Pow):
            return self.pow(e)
        if isinstance(e, sympy.Piecewise):
            out = self.expr(e.args[0][0])
            for value, _ in e.args[1:]:
                out = self.call("iunion", out, self.expr(value))
            return out
        if isinstance(e, (sympy.DiracDelta, sympy.im)):
            return "(0.0, 0.0)"
        if isinstance(e, sympy.re):
            return self.expr(e.args[0])
        func = getattr(e, "func", None)
        if func in FUNCTIONS:
            args = [self.expr(a) for a in e.args]
            if func is sympy.Heaviside:
                args = args[:1]
            if func in (sympy.sign, sympy.Heaviside):
                self.jumps.append(self.call("straddles_zero", args[0]))
            if func is sympy.atan2:
                self.jumps.append(self.call("straddles_cut", args[0], args[1]))
            if func in (sympy.Min, sympy.Max) and len(args) > 2:
                out = args[0]
                for a in args[1:]:
                    out = self.call(FUNCTIONS[func], out, a)
                return out
            return self.call(FUNCTIONS[func], *args)
        raise FsurfError(f"fsurf has no interval bound for '{e}' ({type(e).__name__})")

    def number(self, e) -> str:
        value = float(e)
        exact = (e.is_Rational and (e.q & (e.q - 1)) == 0 and abs(e.p) < 2**53) or (e.is_Float and float(e) == e)
        if exact and math.isfinite(value):
            return f"({value!r}, {value!r})"
        return f"({float(np.nextafter(value, -np.inf))!r}, {float(np.nextafter(value, np.inf))!r})"

    def mul(self, e) -> str:
        factors = sorted(e.args, key=sympy.default_sort_key)
        out = None
        for a in factors:
            if isinstance(a, sympy.Pow) and a.exp.is_Number and a.exp < 0:
                base = self.expr(a.base ** (-a.exp))
                out = self.call("idiv", out or "(1.0, 1.0)", base)
                continue
            text = self.expr(a)
            out = text if out is None else self.call("imul", out, text)
        return out

    def pow(self, e) -> str:
        base, exp = e.base, e.exp
        if exp == sympy.Rational(1, 2):
            return self.call("isqrt", self.expr(base))
        if exp.is_Integer:
            return self.call("ipow_int", self.expr(base), str(int(exp)))
        if exp.is_Number:
            return self.call("ipow_real", self.expr(base), repr(float(exp)))
        return self.call("ipow", self.expr(base), self.expr(exp))


def compile_interval(expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = ""):
    """The compiled interval kernel for F = `expr` (cached on disk like the point kernel)."""
    from fsurf.kernels import cache, surface

    table = surface.is_long_polynomial(expr) and surface.numeric_terms(expr) is not None  # its gradient is in p
    source = generate_source(expr, None if table else surface.gradient(expr), tuple(parameters), equation)
    return cache.load_generated(source, "interval").interval


def generate_source(expr: sympy.Expr, grad, parameters: tuple[str, ...] = (), equation: str = "") -> str:
    """The interval kernel's source: bounds of F, Fx, Fy, Fz over a box."""
    from fsurf.kernels.surface import comment, common_parts, is_long_polynomial, numeric_terms, source_names

    if is_long_polynomial(expr) and numeric_terms(expr) is not None:
        return _table_source(expr, equation)

    # the same fourier calls, in the same order, as the point kernel: they share `p`
    calls, temps, (f, fx, fy, fz), names = common_parts(expr, grad, parameters)
    printer = IntervalPrinter(names)
    body = []
    for slot, call in enumerate(calls, start=len(parameters)):
        args = ", ".join(printer.expr(a) for a in call.args)
        body.append(f"    {', '.join(call.names)} = {printer.call('ifourier', 'p', f'int(p[{slot}])', args)}")
    for symbol, value in temps:
        body.append(f"    {symbol} = {printer.expr(value)}")
        names[symbol] = str(symbol)
    results = [printer.expr(f)]
    jumps = list(printer.jumps)  # only F's own jumps matter; the gradient's are in the same places
    results += [printer.expr(v) for v in (fx, fy, fz)]
    used = sorted(printer.used | {"point"})
    jump_lines = []
    if jumps:
        jump_lines = [
            f"    if {' or '.join(dict.fromkeys(jumps))}:",
            "        # F jumps inside the box: its gradient bounds nothing there",
            "        return f[0], f[1], -math.inf, math.inf, -math.inf, math.inf, -math.inf, math.inf",
        ]
    lines = [
        "# fsurf interval kernel: generated, do not edit.",
        *comment("equation", equation or sympy.sstr(expr)),
        *comment("F(x, y, z)", sympy.sstr(expr)),
        "# every value is an interval (lo, hi) that contains F (and its gradient) over the box",
        f"# inclusion functions: fsurf/kernels/inclusion.py {inclusion.SOURCE_HASH}",
        "import math",
        "",
        "from numba import njit",
        "",
        f"from fsurf.kernels.inclusion import {', '.join(used)}",
        "",
        "",
        f'@njit("{INTERVAL_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def interval(xlo, xhi, ylo, yhi, zlo, zhi, p):",
        '    """Bounds of F, dF/dx, dF/dy, dF/dz over the box [xlo, xhi] × [ylo, yhi] × [zlo, zhi]."""',
        "    x, y, z = (xlo, xhi), (ylo, yhi), (zlo, zhi)",
        *[f"    {source_names(parameters)[n]} = point(p[{i}])" for i, n in enumerate(parameters)],
        *body,
        f"    f = {results[0]}",
        *jump_lines,
        f"    fx = {results[1]}",
        f"    fy = {results[2]}",
        f"    fz = {results[3]}",
        "    return f[0], f[1], fx[0], fx[1], fy[0], fy[1], fz[0], fz[1]",
        "",
    ]
    return "\n".join(lines)


def _table_source(expr: sympy.Expr, equation: str) -> str:
    """A long polynomial with numeric coefficients: bounds from its table of monomials in p (the point kernel's)."""
    from fsurf.kernels import monomials
    from fsurf.kernels.surface import comment

    return "\n".join(
        [
            "# fsurf interval kernel: generated, do not edit.",
            *comment("equation", equation or sympy.sstr(expr)),
            "# F(x, y, z): a polynomial, read from p[int(p[0])] as a table of monomials",
            "# every value is an interval (lo, hi) that contains F (and its gradient) over the box",
            f"# inclusion functions: fsurf/kernels/inclusion.py {inclusion.SOURCE_HASH}",
            f"# evaluator:  fsurf.kernels.monomials {monomials.SOURCE_HASH}",
            "from numba import njit",
            "",
            "from fsurf.kernels.monomials import ipolynomial_eval",
            "",
            "",
            f'@njit("{INTERVAL_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
            "def interval(xlo, xhi, ylo, yhi, zlo, zhi, p):",
            '    """Bounds of F, dF/dx, dF/dy, dF/dz over the box, by Horner\'s rule in interval arithmetic."""',
            "    f, fx, fy, fz = ipolynomial_eval(p, int(p[0]), (xlo, xhi), (ylo, yhi), (zlo, zhi))",
            "    return f[0], f[1], fx[0], fx[1], fy[0], fy[1], fz[0], fz[1]",
            "",
        ]
    )
