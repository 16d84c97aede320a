"""sympy F → generated interval kernels that learn which branch of each min, max and abs wins, and skip the losers.

The shared-interval marcher (fsurf.frustum) bounds F over boxes that shrink
step by step: a cell of rays × depth, then its sub-cells, then one ray's
pieces. Where a box proves that one operand of `min(a, b)` is the smaller
everywhere in it (a.hi ≤ b.lo), every box inside it has the same winner, so
its kernels need not compute b at all: Keeter's "tape simplification" (MPR,
Fidget). fsurf's kernels are generated source compiled by numba rather than
a tape, so the same effect comes from one kernel per equation that reads a
`choices` array, one entry per min/max/abs node (0 undecided, 1 the first
operand wins — for abs, its argument is ≥ 0 — 2 the second wins, or the
argument is ≤ 0), and writes the choices it proves into a second array for
the boxes inside. The code for an operand, and every common subexpression
only that operand uses, sits in an `if` that its losing choice skips.

Two kernels come from one node list:

- `value(box, p, c, o)` → bounds of F (the cheap test that culls a box);
- `slope(box, dirs, p, c, o)` → bounds of F and of its derivative along the
  rays, ∇F·d for every d in the box `dirs`, by forward-mode interval
  differentiation (only where F's bounds hold 0: elsewhere the box is ruled
  out and the derivative is NaN, so a culled box costs what `value` does).
  Where it excludes 0 and F is bounded, F is monotone along every ray
  through the box: at most one root, found from the ends' signs.
  For min, max and abs left undecided the derivative is the hull of the
  operands' (the functions are Lipschitz: if both operands rise along the
  ray, so does their min). Where F can jump inside the box (sign, the
  Heaviside step, atan2's branch cut, Piecewise) the derivative is the whole
  line, so no jump is ever taken for a root; a fourier() term's derivative
  comes from its Lipschitz bound (fsurf.interval.ifourier).

Every inclusion function is fsurf.interval's (outward rounding), so both
kernels are as rigorous as the interval kernel the old certified marcher used.
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numba import types

from fsurf.errors import FsurfError
from fsurf.jitcache import cached_jit
from fsurf.kernels import inclusion, vecmath
from fsurf.kernels.inclusion import TINY as _TINY
from fsurf.kernels.inclusion import ULP as _ULP
from fsurf.kernels.inclusion import fdown, fup, iabs, imax, imin, imul, ineg

if TYPE_CHECKING:
    import sympy

# sympy is imported by the functions that generate kernels: the marchers import this module for its compiled
# helpers, and a render whose kernels come from the cache (fsurf.render's plan) never loads sympy

VALUE_SIGNATURE = "UniTuple(float64, 2)(" + ", ".join(["float64"] * 6) + ", float64[::1], int8[::1], int8[::1])"
SLOPE_SIGNATURE = "UniTuple(float64, 4)(" + ", ".join(["float64"] * 12) + ", float64[::1], int8[::1], int8[::1])"
value_type = types.FunctionType(
    types.UniTuple(types.float64, 2)(*([types.float64] * 6), types.float64[::1], types.int8[::1], types.int8[::1])
)
slope_type = types.FunctionType(
    types.UniTuple(types.float64, 4)(*([types.float64] * 12), types.float64[::1], types.int8[::1], types.int8[::1])
)
UNDECIDED, FIRST, SECOND = 0, 1, 2
_SOURCE_HASH = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]
_VECMATH_HASH = hashlib.sha256(Path(vecmath.__file__).read_bytes()).hexdigest()[:12]
_inline = cached_jit(nogil=True, error_model="numpy")  # LLVM inlines them into each kernel


# --- what the generated kernels call beside fsurf.interval -----------------------------------


@_inline
def fadd(a, b):
    """a + b, rounded outward by `fdown`/`fup`."""
    return (fdown(a[0] + b[0]), fup(a[1] + b[1]))


@_inline
def fsub(a, b):
    """a − b, rounded outward by `fdown`/`fup`."""
    return (fdown(a[0] - b[1]), fup(a[1] - b[0]))


@_inline
def ihull(a, b):
    """The smallest interval holding both (NaN bounds, "undefined", lose to defined ones)."""
    lo = a[0] if not b[0] < a[0] else b[0]
    hi = a[1] if not b[1] > a[1] else b[1]
    return (lo, hi)


@_inline
def fmul(a, b):
    """a × b: inclusion's imul, with a shorter path when every bound is finite (no 0 × inf to mind)."""
    p1, p2, p3, p4 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
    lo = min(min(p1, p2), min(p3, p4))
    hi = max(max(p1, p2), max(p3, p4))
    if lo - lo == 0.0 and hi - hi == 0.0:
        return (fdown(lo), fup(hi))
    return imul(a, b)


@_inline
def isquare(a):
    """a², folded at 0: one rounding per end."""
    lo, hi = a
    if lo >= 0.0:
        return (fdown(lo * lo), fup(hi * hi))
    if hi <= 0.0:
        return (fdown(hi * hi), fup(lo * lo))
    if lo != lo or hi != hi:
        return (math.nan, math.nan)
    return (0.0, fup(max(lo * lo, hi * hi)))


@_inline
def iscale(a, c):
    """a times the exact nonzero number c: one rounding per end (no 0 × inf: c is never 0)."""
    if c > 0.0:
        return (fdown(a[0] * c), fup(a[1] * c))
    return (fdown(a[1] * c), fup(a[0] * c))


# --- sin and cos of one argument together --------------------------------------------------------

SINCOS_ERROR = 1e-15  # |computed − true| for vecmath.sincos (1 ulp, below 2.3e-16) and libm, with a wide margin
TAYLOR = 0.25  # intervals narrower than twice this are bounded from their middle (`isincos`)
_INV_PI = 0.3183098861837907
_TAU = 2.0 * math.pi


@_inline
def _sincos(x):
    """(sin x, cos x) within SINCOS_ERROR: fsurf.kernels.vecmath's one shared reduction, libm beyond its range."""
    if vecmath.trig_in_range(x):
        return vecmath.sincos(x)
    return math.sin(x), math.cos(x)


@_inline
def _extremes(lo, hi, offset):
    """Whether lo ≤ offset + πj ≤ hi for an even j, and for an odd j (the peaks and troughs of sin or cos)."""
    first = math.ceil((lo - offset) * _INV_PI)
    last = math.floor((hi - offset) * _INV_PI)
    even = first <= last and (first % 2 == 0 or first + 1 <= last)
    odd = first <= last and (first % 2 != 0 or first + 1 <= last)
    return even, odd


@_inline
def isincos(a):
    """(sin a, cos a) over the interval a, from one reduction per point.

    A narrow interval (half-width r below TAYLOR) is bounded from its middle m
    alone: sin x = sin m + cos m·δ + R with |δ| ≤ r and |R| ≤ r²/2 (|sin''| ≤ 1),
    likewise cos: one `sincos` for both, only r² wider than the exact range.
    A wider one by its ends' values and the peaks between them (a peak that
    rounding places just outside costs at most its distance squared, far
    below SINCOS_ERROR).
    """
    lo, hi = a
    if not (hi - lo < _TAU):  # a whole period (or NaN: undefined stays undefined)
        if lo != lo or hi != hi:
            return (math.nan, math.nan), (math.nan, math.nan)
        return (-1.0, 1.0), (-1.0, 1.0)
    if hi - lo < 2.0 * TAYLOR:
        m = 0.5 * (lo + hi)
        r = max(hi - m, m - lo) * (1.0 + 4.0 * _ULP) + _TINY  # rounded up
        s, c = _sincos(m)
        curve = 0.5 * r * r * (1.0 + 4.0 * _ULP)
        es = (abs(c) * r + curve) * (1.0 + 4.0 * _ULP) + SINCOS_ERROR * (1.0 + r)
        ec = (abs(s) * r + curve) * (1.0 + 4.0 * _ULP) + SINCOS_ERROR * (1.0 + r)
        return (max(s - es, -1.0), min(s + es, 1.0)), (max(c - ec, -1.0), min(c + ec, 1.0))
    s0, c0 = _sincos(lo)
    s1, c1 = _sincos(hi)
    slo, shi = min(s0, s1) - SINCOS_ERROR, max(s0, s1) + SINCOS_ERROR
    clo, chi = min(c0, c1) - SINCOS_ERROR, max(c0, c1) + SINCOS_ERROR
    # sin peaks at π/2 + 2πk and has troughs at π/2 + π(2k+1); cos at 0 + πj likewise
    top, bottom = _extremes(lo, hi, 0.5 * math.pi)
    if top:
        shi = 1.0
    if bottom:
        slo = -1.0
    top, bottom = _extremes(lo, hi, 0.0)
    if top:
        chi = 1.0
    if bottom:
        clo = -1.0
    return (max(slo, -1.0), min(shi, 1.0)), (max(clo, -1.0), min(chi, 1.0))


@_inline
def whole_if(jump, s):
    """The derivative `s`, or the whole line where F may jump inside the box."""
    return (-math.inf, math.inf) if jump else s


@_inline
def imin_pick(ck, a, b):
    """min(a, b) under the known choice `ck`, and the choice this box proves."""
    if ck == FIRST:
        return a, FIRST
    if ck == SECOND:
        return b, SECOND
    if a[1] <= b[0]:
        return a, FIRST
    if b[1] <= a[0]:
        return b, SECOND
    return imin(a, b), UNDECIDED


@_inline
def imax_pick(ck, a, b):
    if ck == FIRST:
        return a, FIRST
    if ck == SECOND:
        return b, SECOND
    if a[0] >= b[1]:
        return a, FIRST
    if b[0] >= a[1]:
        return b, SECOND
    return imax(a, b), UNDECIDED


@_inline
def iabs_pick(ck, a):
    if ck == FIRST or (ck == UNDECIDED and a[0] >= 0.0):
        return a, FIRST
    if ck == SECOND or (ck == UNDECIDED and a[1] <= 0.0):
        return ineg(a), SECOND
    return iabs(a), UNDECIDED


@_inline
def spick(k, sa, sb):
    """The derivative of a min or max whose choice is k: the winner's, or the hull of both where neither wins."""
    if k == FIRST:
        return sa
    if k == SECOND:
        return sb
    return ihull(sa, sb)


@_inline
def spick_abs(k, sa):
    """The derivative of abs(u) whose choice is k: du, −du, or their hull where u may be either sign."""
    if k == FIRST:
        return sa
    if k == SECOND:
        return ineg(sa)
    return ihull(sa, ineg(sa))


# --- the node list -------------------------------------------------------------------------


@functools.cache
def _unary() -> dict:
    """sympy's one-argument functions with a derivative rule here → their interval functions (interval's table)."""
    from fsurf.kernels.interval import FUNCTIONS

    return {function: name for function, name in FUNCTIONS.items() if name in _DERIVATIVE}


# d f(u) = f'(u) du: f' from u's interval `a` and f's value `v` (both names in the generated code)
_DERIVATIVE = {
    "itan": "iadd((1.0, 1.0), ipow_int({v}, 2))",
    "iasin": "idiv((1.0, 1.0), isqrt(isub((1.0, 1.0), ipow_int(_clip11({a}), 2))))",
    "iacos": "ineg(idiv((1.0, 1.0), isqrt(isub((1.0, 1.0), ipow_int(_clip11({a}), 2)))))",
    "iatan": "idiv((1.0, 1.0), iadd((1.0, 1.0), ipow_int({a}, 2)))",
    "isinh": "icosh({a})",
    "icosh": "isinh({a})",
    "itanh": "isub((1.0, 1.0), ipow_int({v}, 2))",
    "iasinh": "idiv((1.0, 1.0), isqrt(iadd(ipow_int({a}, 2), (1.0, 1.0))))",
    "iacosh": "idiv((1.0, 1.0), isqrt(isub(ipow_int({a}, 2), (1.0, 1.0))))",
    "iatanh": "idiv((1.0, 1.0), isub((1.0, 1.0), ipow_int({a}, 2)))",
    "iexp": "{v}",
    "ilog": "idiv((1.0, 1.0), {a})",
    "icbrt": "idiv((1.0, 1.0), imul((3.0, 3.0), ipow_int({v}, 2)))",
}


@functools.cache
def _choices() -> dict:
    import sympy

    return {sympy.Min: "min", sympy.Max: "max", sympy.Abs: "abs"}


@dataclass
class Node:
    """One value of the kernel: `v{n}` (its interval) and, in the slope kernel, `s{n}` (its derivative)."""

    n: int
    op: str  # "x", "param", "number", "add", "mul", "div", "call", "min", ...
    args: tuple = ()  # operand node numbers
    data: object = None  # the op's own constant: a function name, an exponent, a number's text
    constant: bool = True  # no dependence on x, y, z: its derivative is 0
    choice: int = -1  # its index in the choices arrays, for min, max and abs
    uses: list = field(default_factory=list)  # the regions its users sit in
    region: tuple = ()  # where its code goes: () at the top, ((k, side), ...) inside choice blocks


class NodeList:
    """sympy F (fourier terms already replaced by symbols) → nodes in an order where operands come first."""

    def __init__(self, parameters: tuple[str, ...], calls):
        import sympy

        from fsurf.symbols import COORDINATES

        self.nodes: list[Node] = []
        self.memo: dict = {}
        self._numbers: dict = {}  # number nodes' sympy values
        self.choices = 0
        for axis, symbol in enumerate(COORDINATES):
            self.memo[symbol] = self._add("xyz"[axis], (), None, False)
        for i, name in enumerate(parameters):
            self.memo[sympy.Symbol(name, real=True)] = self._add("param", (), i, True)
        self.calls = []
        for slot, call in enumerate(calls, start=len(parameters)):
            args = tuple(self.node(a) for a in call.args)
            node = self._add("fourier", args, slot, False)
            self.memo[call.symbols[0]] = node
            self.calls.append(node)

    def _add(self, op, args, data, constant, choice=False) -> int:
        index = -1
        if choice:
            index, self.choices = self.choices, self.choices + 1
        self.nodes.append(Node(len(self.nodes), op, tuple(args), data, constant, index))
        return len(self.nodes) - 1

    def _constant(self, args) -> bool:
        return all(self.nodes[a].constant for a in args)

    def node(self, e) -> int:
        """The node computing `e`, made once for each distinct subexpression."""
        if e in self.memo:
            return self.memo[e]
        made = self._make(e)
        self.memo[e] = made
        return made

    def _make(self, e) -> int:
        import sympy

        if isinstance(e, sympy.Symbol):
            raise FsurfError(f"'{e}' has no value")
        if e.is_Number or e is sympy.pi or e is sympy.E:
            made = self._add("number", (), _number(e), True)
            self._numbers[made] = e
            return made
        if isinstance(e, sympy.Add):
            return self._fold("add", sorted(e.args, key=sympy.default_sort_key))
        if isinstance(e, sympy.Mul):
            return self._mul(e)
        if isinstance(e, sympy.Pow):
            return self._pow(e)
        func = getattr(e, "func", None)
        if func in (sympy.sin, sympy.cos):
            # sin u and cos u come from one `isincos` of u, which also gives each one's derivative
            u = self.node(e.args[0])
            key = ("sincos", u)
            if key not in self.memo:
                self.memo[key] = self._add("sincos", (u,), None, self._constant((u,)))
            return self._add("sin" if func is sympy.sin else "cos", (self.memo[key], u), None, self._constant((u,)))
        if func in _unary():
            a = self.node(e.args[0])
            return self._add("call", (a,), _unary()[func], self._constant((a,)))
        if func is sympy.atan2:
            y, x = self.node(e.args[0]), self.node(e.args[1])
            return self._add("atan2", (y, x), None, self._constant((y, x)))
        if func in (sympy.sign, sympy.Heaviside):
            a = self.node(e.args[0])
            return self._add("step", (a,), "isign" if func is sympy.sign else "iheaviside", self._constant((a,)))
        if func in (sympy.Min, sympy.Max):
            args = sorted(e.args, key=sympy.default_sort_key)
            out = self.node(args[0])
            for a in args[1:]:
                b = self.node(a)
                out = self._add(_choices()[func], (out, b), None, self._constant((out, b)), choice=True)
            return out
        if func is sympy.Abs:
            a = self.node(e.args[0])
            return self._add("abs", (a,), None, self._constant((a,)), choice=True)
        if isinstance(e, sympy.Piecewise):
            values = [self.node(value) for value, _ in e.args]
            return self._add("union", tuple(values), None, self._constant(values))
        if isinstance(e, sympy.re):
            return self.node(e.args[0])
        if isinstance(e, (sympy.im, sympy.DiracDelta)):
            return self._add("number", (), "(0.0, 0.0)", True)
        raise FsurfError(f"fsurf has no interval bound for '{e}' ({type(e).__name__})")

    def _fold(self, op, terms) -> int:
        out = self.node(terms[0])
        for t in terms[1:]:
            b = self.node(t)
            out = self._add(op, (out, b), None, self._constant((out, b)))
        return out

    def _mul(self, e) -> int:
        import sympy

        out, negate = None, False
        for a in sorted(e.args, key=sympy.default_sort_key):
            if isinstance(a, sympy.Pow) and a.exp.is_Number and a.exp < 0:
                base = self.node(a.base ** (-a.exp))
                top = out if out is not None else self.node(sympy.S.One)
                out = self._add("div", (top, base), None, self._constant((top, base)))
                continue
            if a == -1 and out is None:
                negate = True
                continue
            if a.is_Number and out is not None and _exact(a):
                out = self._add("scale", (out,), float(a), self._constant((out,)))  # by an exact number
                continue
            b = self.node(a)
            if out is not None and self.nodes[out].op == "number" and _exact(self._numbers[out]):
                out = self._add("scale", (b,), float(self._numbers[out]), self._constant((b,)))
                continue
            out = b if out is None else self._add("mul", (out, b), None, self._constant((out, b)))
        return self._add("neg", (out,), None, self._constant((out,))) if negate else out

    def _pow(self, e) -> int:
        import sympy

        base, exp = e.base, e.exp
        a = self.node(base)
        if exp == sympy.Rational(1, 2):
            return self._add("sqrt", (a,), None, self._constant((a,)))
        if exp.is_Integer:
            return self._add("pow_int", (a,), int(exp), self._constant((a,)))
        if exp.is_Number:
            return self._add("pow_real", (a,), float(exp), self._constant((a,)))
        b = self.node(exp)
        return self._add("pow", (a, b), None, self._constant((a, b)))


def _exact(e) -> bool:
    """Whether the number is a double exactly (and not zero): a product with it rounds once."""
    value = float(e)
    exact = (e.is_Rational and (e.q & (e.q - 1)) == 0 and abs(e.p) < 2**53) or (e.is_Float and float(e) == e)
    return bool(exact) and math.isfinite(value) and value != 0.0


def _number(e) -> str:
    """A number as an interval literal: exact where the double is exact, else the doubles either side."""
    value = float(e)
    exact = (e.is_Rational and (e.q & (e.q - 1)) == 0 and abs(e.p) < 2**53) or (e.is_Float and float(e) == e)
    if exact and math.isfinite(value):
        return f"({value!r}, {value!r})"
    return f"({float(np.nextafter(value, -np.inf))!r}, {float(np.nextafter(value, np.inf))!r})"


# --- where each node's code goes -------------------------------------------------------------


def _common_prefix(a: tuple, b: tuple) -> tuple:
    n = 0
    while n < len(a) and n < len(b) and a[n] == b[n]:
        n += 1
    return a[:n]


def place(nodes: list[Node], root: int) -> list[Node]:
    """Give every node needed for `root` its region: the innermost choice block holding all its uses.

    A min/max's operands are used inside its two blocks (skipped when the
    other operand is known to win); anything else's operands where it is. A
    node used only inside one block is computed only there. Returns the
    needed nodes, operands before users.
    """
    needed = set()
    stack = [root]
    while stack:
        n = stack.pop()
        if n not in needed:
            needed.add(n)
            stack.extend(nodes[n].args)
    nodes[root].uses.append(())
    for node in reversed(nodes):  # users come after their operands
        if node.n not in needed:
            continue
        node.region = node.uses[0]
        for r in node.uses[1:]:
            node.region = _common_prefix(node.region, r)
        for side, a in enumerate(node.args):
            if node.op in ("min", "max"):
                nodes[a].uses.append(node.region + ((node.choice, side),))
            else:
                nodes[a].uses.append(node.region)
    return [node for node in nodes if node.n in needed]


# --- the printer ---------------------------------------------------------------------------


class Printer:
    """Nodes → the lines that compute their bounds (`mode` "value": v{n}) or their derivatives ("slope": s{n}).

    The value lines read the known choices `c` and write the ones they prove
    to `o`; the slope lines come after them and skip by `o`, which knows as
    much as `c` or more, so a derivative is computed only where its value was.
    """

    def __init__(self, nodes: list[Node], mode: str):
        self.nodes = nodes
        self.by_number = {node.n: node for node in nodes}
        self.mode = mode
        self.choices = "c" if mode == "value" else "o"

    def preset(self) -> list[str]:
        """Every variable set inside a choice block, set first to "undefined" so that it is always defined."""
        nan, out = "(math.nan, math.nan)", []
        for node in self.nodes:
            if node.region == ():
                continue
            if self.mode == "slope":
                if node.op != "sincos":
                    out.append(f"    s{node.n} = {nan}")
            elif node.op == "sincos":
                out.append(f"    v{node.n} = ({nan}, {nan})")
            elif node.op == "fourier":
                out.append(f"    v{node.n} = gx{node.n} = gy{node.n} = gz{node.n} = {nan}")
            else:
                out.append(f"    v{node.n} = {nan}")
        return out

    def lines(self, region: tuple, indent: str) -> list[str]:
        out = []
        for node in self.nodes:
            if node.region != region:
                continue
            if node.op in ("min", "max"):
                out += self.choice_blocks(node, indent)
            made = self.value_lines(node) if self.mode == "value" else self.slope_lines(node)
            out += [indent + line for line in made]
        return out

    def choice_blocks(self, node: Node, indent: str) -> list[str]:
        """The code of each operand that only this min/max uses, inside the `if` its losing choice skips."""
        out = []
        for side in range(2):
            block = self.lines(node.region + ((node.choice, side),), indent + "    ")
            if block:
                skip, which = (SECOND, "first") if side == 0 else (FIRST, "second")
                out.append(f"{indent}if {self.choices}[{node.choice}] != {skip}:  # the {which} operand")
                out += block
        return out

    def value_lines(self, node: Node) -> list[str]:
        n, op, a = node.n, node.op, node.args
        v = [f"v{i}" for i in a]
        if op in ("x", "y", "z"):
            value = op
        elif op == "param":
            value = f"point(p[{node.data}])"
        elif op == "number":
            value = node.data
        elif op == "fourier":
            return [f"v{n}, gx{n}, gy{n}, gz{n} = ifourier(p, int(p[{node.data}]), {', '.join(v)})"]
        elif op == "neg":
            value = f"ineg({v[0]})"
        elif op == "scale":
            value = f"iscale({v[0]}, {node.data!r})"
        elif op == "add":
            value = f"fadd({v[0]}, {v[1]})"
        elif op == "mul":
            value = f"fmul({v[0]}, {v[1]})"
        elif op == "div":
            value = f"idiv({v[0]}, {v[1]})"
        elif op == "sqrt":
            value = f"isqrt({v[0]})"
        elif op == "pow_int":
            value = f"isquare({v[0]})" if node.data == 2 else f"ipow_int({v[0]}, {node.data})"
        elif op == "pow_real":
            value = f"ipow_real({v[0]}, {node.data!r})"
        elif op == "pow":
            value = f"ipow({v[0]}, {v[1]})"
        elif op == "sincos":
            value = f"isincos({v[0]})"
        elif op == "sin":
            value = f"{v[0]}[0]"
        elif op == "cos":
            value = f"{v[0]}[1]"
        elif op in ("call", "step"):
            value = f"{node.data}({v[0]})"
        elif op == "atan2":
            value = f"iatan2({v[0]}, {v[1]})"
        elif op == "union":
            value = v[0]
            for other in v[1:]:
                value = f"iunion({value}, {other})"
        elif op in ("min", "max", "abs"):
            pick = {"min": "imin_pick", "max": "imax_pick", "abs": "iabs_pick"}[op]
            return [f"v{n}, o[{node.choice}] = {pick}(c[{node.choice}], {', '.join(v)})"]
        else:
            raise FsurfError(f"fsurf has no interval bound for the operation '{op}'")
        return [f"v{n} = {value}"]

    def slope_lines(self, node: Node) -> list[str]:
        n, op, a = node.n, node.op, node.args
        v = [f"v{i}" for i in a]
        s = [f"s{i}" for i in a]
        zero = "(0.0, 0.0)"
        if op == "sincos":
            return []  # sin and cos each take their derivative from it
        if node.constant:
            return [f"s{n} = {zero}"]
        if op in ("x", "y", "z"):
            deriv = f"d{op}"
        elif op == "fourier":
            terms = [f"fmul({g}{n}, {si})" for g, si in zip(("gx", "gy", "gz"), s, strict=True)]
            deriv = f"fadd(fadd({terms[0]}, {terms[1]}), {terms[2]})"
        elif op == "neg":
            deriv = f"ineg({s[0]})"
        elif op == "scale":
            deriv = f"iscale({s[0]}, {node.data!r})"
        elif op == "add":
            deriv = self.sum_of([s[i] for i in range(2) if not self.const(a[i])])
        elif op == "mul":
            parts = [f"fmul({s[0]}, {v[1]})"] * (not self.const(a[0]))
            parts += [f"fmul({v[0]}, {s[1]})"] * (not self.const(a[1]))
            deriv = self.sum_of(parts)
        elif op == "div":
            top = s[0] if not self.const(a[0]) else zero
            if not self.const(a[1]):
                top = f"fsub({top}, fmul(v{n}, {s[1]}))"
            deriv = f"idiv({top}, {v[1]})"
        elif op == "sqrt":
            deriv = f"idiv({s[0]}, iscale(v{n}, 2.0))"
        elif op == "pow_int":
            k = node.data
            lower = v[0] if k == 2 else f"ipow_int({v[0]}, {k - 1})"
            deriv = f"fmul(iscale({lower}, {float(k)!r}), {s[0]})"
        elif op == "pow_real":
            r = node.data
            from sympy import Float

            deriv = f"fmul(fmul({_number(Float(r))}, ipow_real({v[0]}, {r - 1.0!r})), {s[0]})"
        elif op == "pow":
            deriv = f"fmul(v{n}, iadd(fmul({s[1]}, ilog({v[0]})), idiv(fmul({v[1]}, {s[0]}), {v[0]})))"
        elif op == "sin":
            deriv = f"fmul({v[0]}[1], {s[1]})"
        elif op == "cos":
            deriv = f"ineg(fmul({v[0]}[0], {s[1]}))"
        elif op == "call":
            deriv = f"fmul({_DERIVATIVE[node.data].format(a=v[0], v=f'v{n}')}, {s[0]})"
        elif op == "atan2":
            top = f"isub(fmul({v[1]}, {s[0]}), fmul({v[0]}, {s[1]}))"
            bottom = f"iadd(ipow_int({v[0]}, 2), ipow_int({v[1]}, 2))"
            deriv = f"whole_if(straddles_cut({v[0]}, {v[1]}), idiv({top}, {bottom}))"
        elif op == "step":
            deriv = f"whole_if(straddles_zero({v[0]}), {zero})"
        elif op == "union":
            deriv = "(-math.inf, math.inf)"  # a Piecewise may jump where its conditions change
        elif op in ("min", "max", "abs"):
            which = "spick_abs" if op == "abs" else "spick"
            return [f"s{n} = {which}(o[{node.choice}], {', '.join(s)})"]
        else:
            raise FsurfError(f"fsurf has no interval bound for the operation '{op}'")
        return [f"s{n} = {deriv}"]

    def const(self, n: int) -> bool:
        return self.by_number[n].constant

    def sum_of(self, parts: list[str]) -> str:
        if not parts:
            return "(0.0, 0.0)"
        out = parts[0]
        for p in parts[1:]:
            out = f"fadd({out}, {p})"
        return out


_INTERVAL_NAMES = {
    "point", "ifourier", "iadd", "isub", "imul", "idiv", "isqrt", "ipow_int", "ipow_real", "ipow", "ilog", "iexp",
    "isin", "icos", "itan", "iasin", "iacos", "iatan", "isinh", "icosh", "itanh", "iasinh", "iacosh", "iatanh",
    "icbrt", "iatan2", "isign", "iheaviside", "iunion", "ineg", "straddles_cut", "straddles_zero", "_clip11",
}  # fmt: skip


_HERE_NAMES = {
    "fmul", "fadd", "fsub", "isquare", "iscale", "ihull", "whole_if", "imin_pick", "imax_pick", "iabs_pick",
    "spick", "spick_abs", "isincos",
}  # fmt: skip


@dataclass(frozen=True)
class Generated:
    """The kernels' source and how many choices (min/max/abs nodes) they read and write."""

    source: str
    choices: int
    nodes: int


def _fourier_hash() -> str:
    from fsurf.fourier.evaluate import SOURCE_HASH

    return SOURCE_HASH


def generate_source(expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "") -> Generated:
    """The value and slope kernels' source for F = `expr`."""
    import sympy

    from fsurf.fourier import spec as fourier_spec
    from fsurf.kernels.surface import comment, is_long_polynomial, numeric_terms

    if is_long_polynomial(expr) and numeric_terms(expr) is not None:
        return _table_source(expr, equation)

    exprs, calls = fourier_spec.extract([expr], parameters)  # the point kernel's calls, in its order
    built = NodeList(tuple(parameters), calls)
    root = built.node(exprs[0])
    nodes = place(built.nodes, root)
    count = max(built.choices, 1)  # numba wants arrays of at least one entry
    values, slopes = Printer(nodes, "value"), Printer(nodes, "slope")
    value_body = values.preset() + values.lines((), "    ")
    slope_body = slopes.preset() + slopes.lines((), "    ")
    called = set(re.findall(r"\b(\w+)\(", "\n".join(value_body + slope_body)))
    from_interval = sorted(called & _INTERVAL_NAMES)
    from_here = sorted(called & _HERE_NAMES)
    init = [f"    for k in range({built.choices}):", "        o[k] = c[k]"] if built.choices else []
    box = "    x, y, z = (xlo, xhi), (ylo, yhi), (zlo, zhi)"
    lines = [
        "# fsurf pruned interval kernels: generated, do not edit.",
        *comment("equation", equation or sympy.sstr(expr)),  # user text: only ever as comment lines
        *comment("F(x, y, z)", sympy.sstr(expr)),
        f"# choices:    {built.choices} (min/max/abs nodes: 0 undecided, 1 first operand / argument >= 0, "
        "2 second / <= 0)",
        f"# inclusion functions: fsurf/kernels/inclusion.py {inclusion.SOURCE_HASH}, fsurf/kernels/pruned.py "
        f"{_SOURCE_HASH}, fsurf/kernels/vecmath.py {_VECMATH_HASH}",
        *([f"# evaluator:  fsurf.fourier {_fourier_hash()}"] if calls else []),
        "import math",
        "",
        "from numba import njit",
        "",
        *([f"from fsurf.kernels.inclusion import {', '.join(from_interval)}"] if from_interval else []),
        *([f"from fsurf.kernels.pruned import {', '.join(from_here)}"] if from_here else []),
        "",
        f"CHOICES = {count}",
        "",
        "",
        f'@njit("{VALUE_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def value(xlo, xhi, ylo, yhi, zlo, zhi, p, c, o):",
        '    """Bounds of F over the box, given the choices `c` known for it; writes the ones it proves to `o`."""',
        *init,
        box,
        *value_body,
        f"    return v{root}[0], v{root}[1]",
        "",
        "",
        f'@njit("{SLOPE_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def slope(xlo, xhi, ylo, yhi, zlo, zhi, dxlo, dxhi, dylo, dyhi, dzlo, dzhi, p, c, o):",
        '    """Bounds of F and of ∇F·d over the box, for every direction d in the box `dx, dy, dz`."""',
        *init,
        box,
        "    dx, dy, dz = (dxlo, dxhi), (dylo, dyhi), (dzlo, dzhi)",
        *value_body,
        f"    if not (v{root}[0] <= 0.0 <= v{root}[1]):",
        "        # no root in the box (or F undefined on all of it): its derivative is not needed",
        f"        return v{root}[0], v{root}[1], math.nan, math.nan",
        *slope_body,
        f"    return v{root}[0], v{root}[1], s{root}[0], s{root}[1]",
        "",
    ]
    return Generated("\n".join(lines), count, len(nodes))


def _table_source(expr: sympy.Expr, equation: str) -> Generated:
    """A long polynomial with numeric coefficients: both kernels read its table of monomials from p (the point
    kernel's), so they are the same source for every such F, compiled once per machine, not once per equation.

    A polynomial has no min, max or abs: no choices to learn. The slope is
    ∇F·d from the table's interval gradient (fsurf.kernels.monomials).
    """
    import sympy

    from fsurf.kernels import monomials
    from fsurf.kernels.surface import comment

    lines = [
        "# fsurf pruned interval kernels: generated, do not edit.",
        *comment("equation", equation or sympy.sstr(expr)),  # user text: only ever as comment lines
        "# F(x, y, z): a polynomial, read from p[int(p[0])] as a table of monomials; no choices",
        f"# inclusion functions: fsurf/kernels/inclusion.py {inclusion.SOURCE_HASH}",
        f"# evaluator:  fsurf.kernels.monomials {monomials.SOURCE_HASH}",
        "import math",
        "",
        "from numba import njit",
        "",
        "from fsurf.kernels.inclusion import iadd, imul",
        "from fsurf.kernels.monomials import ipolynomial_eval, ipolynomial_value",
        "",
        "CHOICES = 1",
        "",
        "",
        f'@njit("{VALUE_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def value(xlo, xhi, ylo, yhi, zlo, zhi, p, c, o):",
        '    """Bounds of F over the box, by Horner\'s rule in interval arithmetic over the table."""',
        "    f = ipolynomial_value(p, int(p[0]), (xlo, xhi), (ylo, yhi), (zlo, zhi))",
        "    return f[0], f[1]",
        "",
        "",
        f'@njit("{SLOPE_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def slope(xlo, xhi, ylo, yhi, zlo, zhi, dxlo, dxhi, dylo, dyhi, dzlo, dzhi, p, c, o):",
        '    """Bounds of F and of ∇F·d over the box, for every direction d in the box `dx, dy, dz`."""',
        "    f, fx, fy, fz = ipolynomial_eval(p, int(p[0]), (xlo, xhi), (ylo, yhi), (zlo, zhi))",
        "    if not (f[0] <= 0.0 <= f[1]):",
        "        # no root in the box (or F undefined on all of it): its derivative is not needed",
        "        return f[0], f[1], math.nan, math.nan",
        "    s = iadd(iadd(imul(fx, (dxlo, dxhi)), imul(fy, (dylo, dyhi))), imul(fz, (dzlo, dzhi)))",
        "    return f[0], f[1], s[0], s[1]",
        "",
    ]
    return Generated("\n".join(lines), 1, 1)


@dataclass(frozen=True)
class PrunedKernels:
    """The compiled `value` and `slope` kernels of one equation, and the length of their choices arrays."""

    value: object
    slope: object
    choices: int
    source: str


_compiled: dict[tuple, PrunedKernels] = {}


def compile_pruned(expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "") -> PrunedKernels:
    """The pruned kernels for F = `expr`, compiled or loaded from the disk cache like the other kernels."""
    from fsurf.kernels import cache

    key = (expr, tuple(parameters))
    if key not in _compiled:
        generated = generate_source(expr, tuple(parameters), equation)
        module = cache.load_generated(generated.source, "pruned")
        _compiled[key] = PrunedKernels(module.value, module.slope, generated.choices, generated.source)
    return _compiled[key]
