"""fourier(...) as written → the sympy functions that stand for the term in F (its FourierSpec: fsurf.fourier.options).

`Fourier(tag, u, v, w)` is a sympy function whose derivatives are
`FourierGradient`, so a fourier term combines with any expression and sympy's
chain rule differentiates it. The tag is an integer naming an interned
FourierSpec (the file and its options), so expressions stay hashable and
printable. `extract` hands the kernel generators each distinct term as one
evaluator call.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

import sympy

from fsurf.fourier.options import DAMPINGS, EVALS, OPTIONS, SELECTS, Box, FourierSpec  # noqa: F401 (theirs too)
from fsurf.symbols import COORDINATES

# Specs are interned: a sympy expression names one by an integer tag.
_specs: list[FourierSpec] = []
_tags: dict[FourierSpec, int] = {}
_specs_lock = threading.Lock()


def _tag(spec: FourierSpec) -> sympy.Integer:
    with _specs_lock:
        if spec not in _tags:
            _tags[spec] = len(_specs)
            _specs.append(spec)
        return sympy.Integer(_tags[spec])


# ---- the sympy functions -------------------------------------------------------------


class Fourier(sympy.Function):
    """A fourier term at (u, v, w); args (tag, u, v, w), the tag naming its FourierSpec.

    Its derivative along argument u, v or w is `FourierGradient`, so sympy's
    chain rule differentiates any expression that contains it.
    """

    nargs = 4
    is_real = True

    @property
    def spec(self) -> FourierSpec:
        return _specs[int(self.args[0])]

    def fdiff(self, argindex=1):
        if argindex == 1:
            raise sympy.core.function.ArgumentIndexError(self, argindex)  # the tag is a constant
        return FourierGradient(sympy.Integer(argindex - 2), *self.args)

    def _sympystr(self, printer):
        return self.spec.text() + _call_args(self.args[1:], printer)


class FourierGradient(sympy.Function):
    """∂/∂u, ∂/∂v or ∂/∂w of a fourier term; args (axis 0–2, tag, u, v, w)."""

    nargs = 5
    is_real = True

    @property
    def spec(self) -> FourierSpec:
        return _specs[int(self.args[1])]

    def _sympystr(self, printer):
        axis = "xyz"[int(self.args[0])]
        return f"d{axis}({self.spec.text()}{_call_args(self.args[2:], printer)})"


def _call_args(args, printer) -> str:
    if tuple(args) == COORDINATES:
        return ""
    return "(" + ", ".join(printer._print(a) for a in args) + ")"


def term(spec: FourierSpec) -> Fourier:
    """The sympy expression for `spec` at the coordinates: Fourier(tag, x, y, z)."""
    return Fourier(_tag(spec), *COORDINATES)


def resolve_boxes(expr: sympy.Expr, bounds: Box | None) -> sympy.Expr:
    """`expr` with the scene's bounds as the default box of every fourier term in it."""
    if not expr.has(Fourier):
        return expr
    bounds = None if bounds is None else tuple((float(lo), float(hi)) for lo, hi in bounds)

    def rebuild(tag, u, v, w):
        spec = _specs[int(tag)]
        if spec.box is None and spec.default_box != bounds:
            spec = replace(spec, default_box=bounds)
        return Fourier(_tag(spec), u, v, w)

    return expr.replace(Fourier, rebuild)


# ---- what the kernel generator needs ------------------------------------------------------


@dataclass(frozen=True)
class Call:
    """One distinct fourier term in a kernel: `q, qx, qy, qz = fourier_eval(p, ..., u, v, w)`."""

    spec: FourierSpec
    args: tuple  # (u, v, w), inner fourier terms already replaced by their symbols
    names: tuple[str, str, str, str]
    symbols: tuple


def extract(exprs: list, reserved=()) -> tuple[list, list[Call]]:
    """Each distinct fourier term and its derivatives in `exprs` → symbols, and the calls that set them.

    Calls come inner first (a term inside another's arguments is computed
    before it), then by their text, so the same equation gives the same code.
    """
    nodes = set()
    for e in exprs:
        nodes |= e.atoms(Fourier, FourierGradient)
    if not nodes:
        return list(exprs), []
    distinct = {Fourier(*(n.args if isinstance(n, Fourier) else n.args[1:])) for n in nodes}
    ordered = sorted(distinct, key=lambda n: (sum(len(a.atoms(Fourier)) for a in n.args[1:]), sympy.sstr(n)))
    prefix = "q"
    while any(str(name).startswith(prefix) for name in reserved):
        prefix += "_"
    mapping, calls = {}, []
    for j, node in enumerate(ordered):
        names = (f"{prefix}{j}", f"{prefix}{j}x", f"{prefix}{j}y", f"{prefix}{j}z")
        symbols = tuple(sympy.Dummy(n, real=True) for n in names)
        args = tuple(a.xreplace(mapping) for a in node.args[1:])
        calls.append(Call(node.spec, args, names, symbols))
        mapping[node] = symbols[0]
        for axis in range(3):
            mapping[FourierGradient(sympy.Integer(axis), *node.args)] = symbols[1 + axis]
    return [e.xreplace(mapping) for e in exprs], calls


def gradient_bound(expr: sympy.Expr, terms: dict) -> float | None:
    """A bound on |∇F| when F is a constant plus numbers times fourier terms at (x, y, z), else None.

    `terms` maps each FourierSpec to its prepared fsurf.fourier.series.FourierTerm.
    """
    specs = list(terms)
    parts = gradient_terms(expr, specs)
    return None if parts is None else sum(c * terms[specs[i]].gradient_bound for i, c in parts)


def gradient_terms(expr: sympy.Expr, specs: list) -> list[tuple[int, float]] | None:
    """F's gradient bound as [(index into `specs`, |coefficient|)], summed over F's terms times their bounds,
    when F is a constant plus numbers times fourier terms at (x, y, z); else None."""
    _, rest = expr.as_independent(*COORDINATES, as_Add=True)
    parts = []
    for part in sympy.Add.make_args(rest):
        coeff, node = part.as_coeff_Mul()
        if not (isinstance(node, Fourier) and tuple(node.args[1:]) == COORDINATES and node.spec in specs):
            return None
        parts.append((specs.index(node.spec), abs(float(coeff))))
    return parts
