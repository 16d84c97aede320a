"""polynomial F → generated `along_ray` kernel: the coefficients of F along a ray, for exact root finding.

When F is a polynomial in x, y, z (sphere, torus, Clebsch, Kummer, Barth...),
F along a ray is a polynomial in one variable, and its first root in the box
can be isolated for certain instead of searched for, as SURFER does
(fsurf.march.roots). Here:

1. `plan` decides, once per scene, whether the path applies (a polynomial of
   degree 1 to MAX_DEGREE, the `polynomial` switch on, the robust or certified method) and
   says why not otherwise.
2. Per equation, a kernel is generated (readable, printed with
   fsurf.kernels.surface's printer and cached like the surface kernel):
   `along_ray(b, D, p, c)` writes the coefficients of P(s) = F(b + s D) by
   multiplying out powers of x(s) = b_x + s D_x (likewise y, z), and returns
   the sum of |terms|, which bounds their rounding error: a cheap measure of
   cancellation. Coefficients that depend on parameters are read from `p`,
   the surface kernel's own array: a new value never regenerates anything.

The expansion is generated per equation rather than expanded symbolically
(sympy takes seconds to expand Barth's sextic along a symbolic ray, the
powers of x(s) are a few hundred multiplications).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from fsurf.kernels import cache
from fsurf.kernels.signatures import ALONG_SIGNATURE

# sympy and the surface kernel's generator are imported by the functions that generate: fsurf.march.roots
# imports PolynomialSurface, and a render whose kernels come from the cache (fsurf.render's plan) never loads sympy

MAX_DEGREE = 12  # beyond this, coefficients lose too much to cancellation to trust (see bench/polynomial.py)
MAX_OPERATIONS = 4000  # a longer expansion takes numba over 20 s to compile (once): march instead
ROUNDING = 2.0**-52  # one ulp of 1.0

_OK, _FALLBACK = 0, 1


@dataclass(frozen=True)
class PolynomialSurface:
    """F as a polynomial, and its generated `along_ray` kernel: P's coefficients for one ray."""

    degree: int
    monomials: int
    along_ray: object  # numba dispatcher with ALONG_SIGNATURE
    source: str  # the generated kernel (readable, like the surface kernel)
    operations: int
    chain: int = 0  # roundings on any term's way into c, where `along_ray` says (the table's Horner rule); else 0

    def rounding(self) -> float:
        """Rounding error of P's coefficients, as a multiple of the sum of |terms| `along_ray` returns.

        Generated: each term is a product of at most degree + 2 rounded
        factors, and each coefficient a sum of at most (monomials + 1)(degree + 1)
        terms. The table's Horner rule: `chain` roundings
        (fsurf.kernels.monomials.along_chain), whatever the number of monomials.
        """
        if self.chain:
            return ROUNDING * self.chain
        return ROUNDING * ((self.degree + 2) + (self.monomials + 1) * (self.degree + 1))

    def bernstein_matrix(self) -> np.ndarray:
        """B[i, j] = C(i, j) / C(n, j): monomial coefficients on [0, 1] → Bernstein coefficients."""
        n = self.degree
        b = np.zeros((n + 1, n + 1))
        for i in range(n + 1):
            for j in range(i + 1):
                b[i, j] = math.comb(i, j) / math.comb(n, j)
        return b


@dataclass(frozen=True)
class Plan:
    """Which solver a scene gets: `surface` is None when it is marched; `reason` goes to stats["solver"]."""

    surface: PolynomialSurface | None
    reason: str


def plan(expr, parameters: tuple[str, ...], equation: str, *, method: str, enabled: bool) -> Plan:
    """The polynomial solver for F = `expr` when it applies, else the reason it is marched."""
    import sympy

    from fsurf.kernels import surface
    from fsurf.kernels.surface import degree_bound
    from fsurf.symbols import COORDINATES

    if method not in ("robust", "certified"):
        return Plan(None, f"{method} marching")
    if not enabled:
        return Plan(None, "marching (set polynomial=0)")
    bound = degree_bound(expr)
    if bound is None:
        return Plan(None, "marching (F is not a polynomial in x, y, z)")
    if bound > MAX_DEGREE:
        # the bound can exceed the degree when terms cancel: expand to be sure, if that stays small
        degree = sympy.Poly(expr, *COORDINATES).total_degree() if bound <= 2 * MAX_DEGREE else bound
        if degree > MAX_DEGREE:
            return Plan(None, f"marching (degree {degree} is above {MAX_DEGREE})")
    if surface.is_long_polynomial(expr) and surface.numeric_terms(expr) is not None:
        solver = compile_table(expr, equation)  # the same code for every such F: nothing to compile
        return Plan(solver, f"polynomial (degree {solver.degree}, {solver.monomials} monomials read from a table)")
    degree, monomials, source, operations = _generated(expr, tuple(parameters), equation)
    if degree < 1:
        return Plan(None, "marching (F does not depend on x, y, z)")
    if operations > MAX_OPERATIONS:
        return Plan(None, f"marching ({monomials} monomials: {operations} operations a ray, above {MAX_OPERATIONS})")
    return Plan(compile_polynomial(expr, tuple(parameters), equation), f"polynomial (degree {degree})")


@functools.lru_cache(maxsize=64)
def _generated(expr, parameters: tuple[str, ...], equation: str):
    """(degree, monomial count, `along_ray` source, its operation count), remembered: a re-render skips sympy."""
    from fsurf.kernels import surface

    terms = surface.monomials(expr)  # read off an expanded sum's terms; sympy.Poly for any other polynomial
    source, operations = generate_source(expr, terms, parameters, equation, limit=MAX_OPERATIONS)
    return max((sum(e) for e, _ in terms), default=0), len(terms), source, operations


@functools.lru_cache(maxsize=64)
def compile_polynomial(expr, parameters: tuple[str, ...], equation: str = "") -> PolynomialSurface:
    """F's generated `along_ray` kernel, compiled or loaded from the disk cache like the surface kernel."""
    degree, monomials, source, operations = _generated(expr, tuple(parameters), equation)
    module = cache.load_generated(source, "poly")
    return PolynomialSurface(degree, monomials, module.along_ray, source, operations)


@functools.lru_cache(maxsize=64)
def compile_table(expr, equation: str = "") -> PolynomialSurface:
    """A long polynomial with numeric coefficients: `along_ray` reads its monomials from p, the surface kernel's table.

    Generated per equation, its code would be too long to compile in time
    (MAX_OPERATIONS); read from the table it is one kernel for all of them.
    """
    import sympy

    from fsurf.kernels import monomials, surface

    terms = surface.numeric_terms(expr)
    degree = max(sum(e) for e, _ in terms)
    deepest: dict = {}  # x^i y^j → its largest power of z; x^i → its largest power of y
    for (i, j, k), _ in terms:
        deepest[i, j] = max(deepest.get((i, j), 0), k)
        deepest[i] = max(deepest.get(i, 0), j)
    # per ray: Horner's rule in s-polynomials, each multiplication by x(s), y(s) or z(s) about 3 (degree + 1) operations
    multiplications = sum(deepest.values()) + max(i for (i, _, _), _ in terms)
    operations = 3 * (degree + 1) * multiplications + (degree + 1) * (len(terms) + len(deepest))
    source = "\n".join(
        [
            "# fsurf polynomial kernel: generated, do not edit.",
            *surface.comment("equation", equation or sympy.sstr(expr)),
            "# F(x, y, z): a polynomial, read from p[int(p[0])] as a table of monomials",
            f"# evaluator:  fsurf.kernels.monomials {monomials.SOURCE_HASH}",
            f"# kernel format {surface.KERNEL_FORMAT}",
            "from numba import njit",
            "",
            "from fsurf.kernels.monomials import along_eval",
            "",
            "",
            f'@njit("{ALONG_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
            "def along_ray(bx, by, bz, dx, dy, dz, p, c):",
            '    """c[k] = the coefficient of s^k in F(b + s d), from the table; returns the sum of |terms|."""',
            "    return along_eval(p, int(p[0]), bx, by, bz, dx, dy, dz, c)",
            "",
        ]
    )
    module = cache.load_generated(source, "poly")
    return PolynomialSurface(degree, len(terms), module.along_ray, source, operations, monomials.along_chain(degree))


def generate_source(
    expr, terms, parameters: tuple[str, ...] = (), equation: str = "", limit: int | None = None
) -> tuple[str, int]:
    """The `along_ray` kernel's source for F's monomials `terms` ((i, j, k), coefficient), and its operation count.

    Along the ray x = bx + s dx (likewise y, z), x^i is a polynomial in s whose
    coefficients `x{i}_{k}` follow from x^(i-1)'s; monomials sharing x^i y^j are
    summed over z^k first (`q`), multiplied by x^i y^j (`w`), and added into c.
    Coefficients that depend on parameters are computed from `p` (sympy's cse).
    """
    import sympy

    from fsurf.kernels import surface

    names = {sympy.Symbol(n, real=True): f"p[{i}]" for i, n in enumerate(parameters)}
    temps, values = sympy.cse([c for _, c in terms], symbols=sympy.numbered_symbols("k"), order="none")
    printer = surface.Printer(names)
    body = ["    # the monomials' coefficients (they depend only on the parameters)"]
    for symbol, value in temps:
        body.append(f"    {symbol} = {printer.expr(value)}")
        names[symbol] = str(symbol)
    for m, ((e, _), v) in enumerate(zip(terms, values, strict=True)):
        body.append(f"    a{m} = {printer.expr(v)}  # {_monomial(e)}")
    degree = max((sum(e) for e, _ in terms), default=0)
    top = [max((e[axis] for e, _ in terms), default=0) for axis in range(3)]

    def power(axis, i, k):
        """The name of the coefficient of s^k in (b + s d)^i along one axis."""
        var = "xyz"[axis]
        return "1.0" if i == 0 else (f"b{var}", f"d{var}")[k] if i == 1 else f"{var}{i}_{k}"

    body.append("    # powers of x(s) = bx + s dx, y(s), z(s): x3_1 is the coefficient of s in x(s)^3")
    for axis in range(3):
        var = "xyz"[axis]
        for i in range(2, top[axis] + 1):
            for k in range(i + 1):
                parts = [f"b{var} * {power(axis, i - 1, k)}"] if k < i else []
                parts += [f"d{var} * {power(axis, i - 1, k - 1)}"] if k > 0 else []
                body.append(f"    {power(axis, i, k)} = {' + '.join(parts)}")

    groups: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for m, (e, _) in enumerate(terms):
        groups.setdefault(e[:2], []).append((e[2], m))
    into: list[list[str]] = [[] for _ in range(degree + 1)]
    body.append("    # for each x^i y^j: q = the sum of a z^k, w = x^i y^j, then c += w q")
    for g, ((i, j), members) in enumerate(groups.items()):
        deepest = max(k for k, _ in members)
        q = []
        for e in range(deepest + 1):
            parts = [f"a{m}" if k == 0 else f"a{m} * {power(2, k, e)}" for k, m in members if k >= e]
            q.append(f"q{g}_{e}")
            body.append(f"    q{g}_{e} = {' + '.join(parts) or '0.0'}  # x^{i} y^{j}: s^{e}")
        if i and j:
            w = [f"w{g}_{u}" for u in range(i + j + 1)]
            for u in range(i + j + 1):
                parts = [f"{power(0, i, a)} * {power(1, j, u - a)}" for a in range(max(0, u - j), min(i, u) + 1)]
                body.append(f"    w{g}_{u} = {' + '.join(parts)}")
        else:
            w = [power(0, i, u) if i else power(1, j, u) for u in range((i or j) + 1)]
        for u, wu in enumerate(w):
            for v, qv in enumerate(q):
                into[u + v].append(qv if wu == "1.0" else f"{wu} * {qv}")
    for e, parts in enumerate(into):
        body.append(f"    c[{e}] = " + (" + ".join(parts) or "0.0" if len(parts) < 4 else _wrapped(parts)))
    body.append("    # the sum of every term's size: what rounding errors are measured against")
    body.append("    xa, ya, za = abs(bx) + abs(dx), abs(by) + abs(dy), abs(bz) + abs(dz)")
    sizes = [
        " * ".join([f"abs(a{m})"] + [_power_of(v, n) for v, n in zip(("xa", "ya", "za"), e, strict=True) if n])
        for m, (e, _) in enumerate(terms)
    ]
    body.append("    return " + (" + ".join(sizes) if len(sizes) < 4 else _wrapped(sizes)))
    operations = sum(line.count(" * ") + line.count(" + ") + line.count(" - ") for line in body)
    if limit is not None and operations > limit:
        return "", operations  # too long to compile: plan() marches instead, so its text is never needed

    helpers = []
    for name in sorted(printer.helpers):
        helpers += ['@njit(inline="always", error_model="numpy")', surface.HELPERS[name], ""]
    header = [
        "# fsurf polynomial kernel: generated, do not edit.",
        *surface.comment("equation", equation or sympy.sstr(expr)),
        *surface.comment("F(x, y, z)", sympy.sstr(expr)),
        f"# degree:     {degree}, {len(terms)} monomials",
        *surface.parameter_comment(parameters),
        f"# operations: {operations}",
        f"# kernel format {surface.KERNEL_FORMAT}",
        "import math",
        "",
        "from numba import njit",
        "",
        "",
    ]
    function = [
        f'@njit("{ALONG_SIGNATURE}", cache=True, nogil=True, error_model="numpy")',
        "def along_ray(bx, by, bz, dx, dy, dz, p, c):",
        '    """c[k] = the coefficient of s^k in F(bx + s dx, by + s dy, bz + s dz); returns the sum of |terms|."""',
        *body,
        "",
    ]
    return "\n".join(header + helpers + function), operations


def _wrapped(parts: list[str]) -> str:
    """A long sum, one term a line, inside parentheses."""
    return "(\n        " + "\n        + ".join(parts) + "\n    )"


def _power_of(name: str, n: int) -> str:
    return name if n == 1 else f"{name} ** {n}"


def _monomial(m) -> str:
    parts = [f"{c}^{e}" if e > 1 else c for c, e in zip("xyz", m, strict=True) if e > 0]
    return " ".join(parts) or "1"
