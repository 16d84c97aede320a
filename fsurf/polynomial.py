"""polynomial F + rays → first roots along each ray, found exactly: no marching.

When F is a polynomial in x, y, z (sphere, torus, Clebsch, Kummer, Barth...),
F along a ray is a polynomial in one variable, and its first root in the box
can be isolated for certain instead of searched for, as SURFER does:

1. `plan` decides, once per scene, whether the path applies (a polynomial of
   degree 1 to MAX_DEGREE, the `polynomial` switch on, the robust method) and
   says why not otherwise.
2. Per equation, a kernel is generated (readable, printed with fsurf.kernel's
   printer and cached by its `load_generated`, like the surface kernel):
   `along_ray(b, D, p, c)` writes the coefficients of P(s) = F(b + s D) by
   multiplying out powers of x(s) = b_x + s D_x (likewise y, z), and returns
   the sum of |terms|, which bounds their rounding error: a cheap measure of
   cancellation. Coefficients that depend on parameters are read from `p`,
   the surface kernel's own array: a new value never regenerates anything.
3. Per ray, compiled once per machine: the ray is clipped to the box (or to
   [0, max_distance] when unbounded) and reparametrised to s ∈ [0, 1] from its
   entry point b, D = (t1 − t0) d, for conditioning. P goes to Bernstein form
   and is split by de Casteljau, nearest piece first: a piece whose
   coefficients all have one sign (beyond the error bound) holds no root; one
   sign change holds exactly one, found by safeguarded Newton on P and
   polished by Newton on the real F through the surface kernel. A piece still
   showing sign changes at the march tolerance is a tangential touch or a
   cluster of roots: a hit there.
4. A ray falls back to the robust marcher when P is too badly conditioned
   (the error bound is not small beside P), when P stays within its error of
   zero over a stretch (a flat root such as q³, where only F can say where
   the sign changes), when subdivision runs past its budget, or when Newton
   on F does not converge next to the polynomial's root; stats count them.

The expansion is generated per equation rather than expanded symbolically
(sympy takes seconds to expand Barth's sextic along a symbolic ray, the
powers of x(s) are a few hundred multiplications); the root finding is
compiled once per machine, like the marchers, and takes the generated
kernel as a first-class function.

Evaluations per ray count the work in units comparable to a marcher's: one
for the expansion, one per subdivision, one per polynomial evaluation, one per
surface-kernel evaluation (a ray outside the box costs none).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import sympy
from numba import njit, prange, types

from fsurf import kernel
from fsurf.jitcache import compile_parallel
from fsurf.march import MarchSettings, _at, _clip, _finite, _surface_type, box_array, ray_chunks
from fsurf.march import march as march_rays
from fsurf.symbols import COORDINATES

MAX_DEGREE = 12  # beyond this, coefficients lose too much to cancellation to trust (see bench/polynomial.py)
MAX_OPERATIONS = 4000  # a longer expansion takes numba over 20 s to compile (once): march instead
BLOCK = 64  # rays per block of the parallel loop: each block allocates its scratch arrays once
STACK = 96  # pending pieces per ray: one per halving, and the march tolerance needs about 35
MAX_SPLITS = 4000  # a ray needing more de Casteljau splits than this is marched instead
NEWTON_ITERS = 80  # safeguarded Newton/bisection steps on P in an isolating piece
POLISH_ITERS = 4  # Newton steps on the real F from the polynomial's root
ROUNDING = 2.0**-52  # one ulp of 1.0
CONDITION_LIMIT = 1e-7  # fall back when P's error bound exceeds this share of |P|'s largest Bernstein coefficient
AGREEMENT = 1e3  # the polished root may move this many march tolerances (plus P's own uncertainty), no more

ALONG_SIGNATURE = "float64(float64, float64, float64, float64, float64, float64, float64[::1], float64[::1])"

_along_type = types.FunctionType(types.float64(*([types.float64] * 6), types.float64[::1], types.float64[::1]))
_jit = functools.partial(njit, nogil=True, error_model="numpy")
_OK, _FALLBACK = 0, 1


@dataclass(frozen=True)
class PolynomialSurface:
    """F as a polynomial, and its generated `along_ray` kernel: P's coefficients for one ray."""

    degree: int
    monomials: int
    along_ray: object  # numba dispatcher with ALONG_SIGNATURE
    source: str  # the generated kernel (readable, like the surface kernel)
    operations: int

    def rounding(self) -> float:
        """Rounding error of P's coefficients, as a multiple of the sum of |terms| `along_ray` returns.

        Each term is a product of at most degree + 2 rounded factors, and each
        coefficient a sum of at most (monomials + 1)(degree + 1) terms.
        """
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


def plan(expr, parameters: tuple[str, ...], equation: str, *, method: str, enabled: bool) -> Plan:
    """The polynomial solver for F = `expr` when it applies, else the reason it is marched."""
    if method != "robust":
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
    degree, monomials, source, operations = _generated(expr, tuple(parameters), equation)
    if degree < 1:
        return Plan(None, "marching (F does not depend on x, y, z)")
    if operations > MAX_OPERATIONS:
        return Plan(None, f"marching ({monomials} monomials: {operations} operations a ray, above {MAX_OPERATIONS})")
    return Plan(compile_polynomial(expr, tuple(parameters), equation), f"polynomial (degree {degree})")


@functools.lru_cache(maxsize=64)
def _generated(expr, parameters: tuple[str, ...], equation: str):
    """(degree, monomial count, `along_ray` source, its operation count), remembered: a re-render skips sympy."""
    poly = sympy.Poly(expr, *COORDINATES)
    terms = sorted(poly.terms())
    source, operations = generate_source(expr, terms, parameters, equation)
    return poly.total_degree(), len(terms), source, operations


@functools.lru_cache(maxsize=64)
def compile_polynomial(expr, parameters: tuple[str, ...], equation: str = "") -> PolynomialSurface:
    """F's generated `along_ray` kernel, compiled or loaded from the disk cache like the surface kernel."""
    degree, monomials, source, operations = _generated(expr, tuple(parameters), equation)
    module = kernel.load_generated(source, "poly")
    return PolynomialSurface(degree, monomials, module.along_ray, source, operations)


def generate_source(expr, terms, parameters: tuple[str, ...] = (), equation: str = "") -> tuple[str, int]:
    """The `along_ray` kernel's source for F's monomials `terms` ((i, j, k), coefficient), and its operation count.

    Along the ray x = bx + s dx (likewise y, z), x^i is a polynomial in s whose
    coefficients `x{i}_{k}` follow from x^(i-1)'s; monomials sharing x^i y^j are
    summed over z^k first (`q`), multiplied by x^i y^j (`w`), and added into c.
    Coefficients that depend on parameters are computed from `p` (sympy's cse).
    """
    names = {sympy.Symbol(n, real=True): f"p[{i}]" for i, n in enumerate(parameters)}
    temps, values = sympy.cse([c for _, c in terms], symbols=sympy.numbered_symbols("k"), order="none")
    printer = kernel.Printer(names)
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

    helpers = []
    for name in sorted(printer.helpers):
        helpers += ['@njit(inline="always", error_model="numpy")', kernel.HELPERS[name], ""]
    header = [
        "# fsurf polynomial kernel: generated, do not edit.",
        f"# equation:   {equation or expr}",
        f"# F(x, y, z): {sympy.sstr(expr)}",
        f"# degree:     {degree}, {len(terms)} monomials",
        f"# parameters: {', '.join(f'{n} = p[{i}]' for i, n in enumerate(parameters)) or 'none'}",
        f"# operations: {operations}",
        f"# kernel format {kernel.KERNEL_FORMAT}",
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


# --- one ray ---------------------------------------------------------------------------


@_jit
def _horner(c, n, s):
    """P(s) and P'(s) from monomial coefficients."""
    f = c[n]
    g = 0.0
    for k in range(n - 1, -1, -1):
        g = g * s + f
        f = f * s + c[k]
    return f, g


@_jit
def _halves(stack, row, n, left):
    """de Casteljau at the middle: row `row` becomes its right half, row `left` its left half.

    Averaging in place, stack[row, k] keeps b_k^(n-k), the right half's k-th
    coefficient, and stack[row, 0] after round r is the left half's r-th.
    """
    stack[left, 0] = stack[row, 0]
    for r in range(1, n + 1):
        for k in range(n - r + 1):
            stack[row, k] = 0.5 * (stack[row, k] + stack[row, k + 1])
        stack[left, r] = stack[row, 0]


@_jit
def _classify(stack, row, n, err):
    """0: no root in the piece (one sign beyond the error); 1: exactly one simple root; 2: undecided."""
    lo, hi = stack[row, 0], stack[row, 0]
    changes = 0
    sure = True
    prev = 0.0
    for k in range(n + 1):
        b = stack[row, k]
        lo = min(lo, b)
        hi = max(hi, b)
        if abs(b) <= err:
            sure = False
        else:
            if prev != 0.0 and (b < 0.0) != (prev < 0.0):
                changes += 1
            prev = b
    if lo > err or hi < -err:
        return 0
    if sure and changes == 1:
        return 1
    return 2


@_jit
def _unsure(stack, row, n, err):
    """How many of a piece's Bernstein coefficients are within the rounding error of zero."""
    count = 0
    for k in range(n + 1):
        if abs(stack[row, k]) <= err:
            count += 1
    return count


@_jit
def _newton_on_p(c, n, u, fu, v, fv, close):
    """The root of P in [u, v] (P(u) = fu, P(v) = fv of opposite signs) to within `close`, by Newton
    from the secant's root, bisecting whenever a step leaves the bracket."""
    s = u + (v - u) * (fu / (fu - fv))
    evals = 0
    for _ in range(NEWTON_ITERS):
        f, g = _horner(c, n, s)
        evals += 1
        if f == 0.0:
            return s, evals
        if (f < 0.0) == (fu < 0.0):
            u, fu = s, f
        else:
            v = s
        nxt = s - f / g if g != 0.0 else math.nan
        if not (u < nxt < v):
            nxt = 0.5 * (u + v)
        if abs(nxt - s) <= close or v - u <= close:
            return nxt, evals
        s = nxt
    return s, evals


@_jit
def _first_root(c, expansion_err, n, bern, length, tol, stack, lo_s, hi_s):
    """(kind, s, uncertainty in s, evals) of P's first root in [0, 1]: kind 0 none, 1 simple, 2 touch, -1 fall back."""
    scale = 0.0
    for i in range(n + 1):
        acc = 0.0
        for j in range(i + 1):
            acc += bern[i, j] * c[j]
        stack[0, i] = acc
        scale = max(scale, abs(acc))
    # rounding in the expansion, then in the conversion and every later halving (averages: small)
    err = expansion_err + ROUNDING * 64.0 * scale
    if not (err <= CONDITION_LIMIT * scale):
        return -1, 0.0, 0.0, 1
    width_limit = max(tol / length, 64.0 * ROUNDING)
    close = max(0.1 * tol / length, 4.0 * ROUNDING)  # the polish on the real F takes it from here
    lo_s[0], hi_s[0] = 0.0, 1.0
    top = 1
    splits = 0
    while top > 0:
        top -= 1
        u, v = lo_s[top], hi_s[top]
        kind = _classify(stack, top, n, err)
        if kind == 0:
            continue
        fu, fv = stack[top, 0], stack[top, n]
        opposite = abs(fu) > err and abs(fv) > err and (fu < 0.0) != (fv < 0.0)
        if kind == 1 or (v - u <= width_limit and opposite):
            s, e = _newton_on_p(c, n, u, fu, v, fv, close)
            g = _horner(c, n, s)[1]
            sigma = err / abs(g) if g != 0.0 else v - u
            return 1, s, min(sigma, v - u), splits + e + 1
        if v - u <= width_limit:
            unsure = _unsure(stack, top, n, err)
            if unsure == 0:
                # clear sign changes in a piece as short as the tolerance: P touches zero here
                # (a double root, a ray grazing the surface) or its roots cluster
                return 2, 0.5 * (u + v), v - u, splits + 1
            if abs(fu) <= err:
                return 1, u, v - u, splits + 1  # P(u) is zero as far as P can tell: the polish decides
            if abs(fv) <= err and unsure == 1:
                return 1, v, v - u, splits + 1
            # P is within its rounding error of zero inside the piece (a flat, high-multiplicity root):
            # P cannot say where F changes sign here, the marcher can
            return -1, 0.0, 0.0, splits + 1
        if splits >= MAX_SPLITS or top + 2 > stack.shape[0]:
            return -1, 0.0, 0.0, splits + 1
        splits += 1
        # the right half stays in this row, the left goes above it: the nearer half is looked at first
        _halves(stack, top, n, top + 1)
        mid = 0.5 * (u + v)
        lo_s[top], hi_s[top] = mid, v
        lo_s[top + 1], hi_s[top + 1] = u, mid
        top += 2
    return 0, 0.0, 0.0, splits + 1


# --- one ray: all of it ----------------------------------------------------------------


@_jit
def _solve_ray(surface, along, n, bern, rounding, ox, oy, oz, dx, dy, dz, p, t0, t1, tol, c, stack, lo_s, hi_s):
    """(t, ∇F at the hit, evals, status) for one ray clipped to [t0, t1]."""
    length = t1 - t0
    if length == 0.0:  # the ray touches the box at one point (an edge or a corner)
        f, gx, gy, gz, _ = _at(surface, ox, oy, oz, dx, dy, dz, t0, p)
        return (t0, gx, gy, gz, 1, _OK) if f == 0.0 else (math.inf, math.nan, math.nan, math.nan, 1, _OK)
    if not _finite(length) or not (_finite(dx) and _finite(dy) and _finite(dz)):
        return math.inf, math.nan, math.nan, math.nan, 0, _FALLBACK
    size = along(ox + t0 * dx, oy + t0 * dy, oz + t0 * dz, length * dx, length * dy, length * dz, p, c)
    kind, s, sigma, evals = _first_root(c, rounding * size, n, bern, length, tol, stack, lo_s, hi_s)
    evals += 1  # the expansion
    if kind == -1:
        return math.inf, math.nan, math.nan, math.nan, evals, _FALLBACK
    if kind == 0:
        return math.inf, math.nan, math.nan, math.nan, evals, _OK
    t = t0 + s * length
    f, gx, gy, gz, g = _at(surface, ox, oy, oz, dx, dy, dz, t, p)
    evals += 1
    if kind == 2 or f == 0.0:
        return t, gx, gy, gz, evals, _OK
    # polish on the real F: Newton steps that must converge near the polynomial's root
    reach = AGREEMENT * tol + 4.0 * sigma * length
    tp = t
    for _ in range(POLISH_ITERS):
        if not (g != 0.0 and _finite(f) and _finite(g)):
            break
        tn = tp - f / g
        if not abs(tn - t) <= reach:
            break
        if abs(tn - tp) <= tol:
            return tn, gx, gy, gz, evals, _OK
        tp = tn
        f, gx, gy, gz, g = _at(surface, ox, oy, oz, dx, dy, dz, tp, p)
        evals += 1
        if f == 0.0:
            return tp, gx, gy, gz, evals, _OK
    # F and P disagree about where the root is: the marcher decides
    return math.inf, math.nan, math.nan, math.nan, evals, _FALLBACK


def _solve_rays(
    surface, along, n, bern, rounding, origins, directions, box, params, settings, t_out, grad_out, evals_out, fell
):
    """Every ray's first root, into the caller's arrays; `fell` marks the rays left to the marcher."""
    tol, max_distance = settings[2], settings[4]
    count = origins.shape[0]
    for block in prange((count + BLOCK - 1) // BLOCK):
        c = np.empty(n + 1)
        stack = np.empty((STACK, n + 1))
        lo_s = np.empty(STACK)
        hi_s = np.empty(STACK)
        for i in range(block * BLOCK, min(count, (block + 1) * BLOCK)):
            ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
            dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
            t0, t1 = _clip(ox, oy, oz, dx, dy, dz, box, max_distance)
            if not t0 <= t1:
                t, gx, gy, gz, evals, status = math.inf, math.nan, math.nan, math.nan, 0, _OK
            else:
                t, gx, gy, gz, evals, status = _solve_ray(
                    surface, along, n, bern, rounding, ox, oy, oz, dx, dy, dz, params, t0, t1, tol, c, stack, lo_s, hi_s
                )
            t_out[i] = t
            grad_out[i, 0] = gx
            grad_out[i, 1] = gy
            grad_out[i, 2] = gz
            evals_out[i] = evals
            fell[i] = status == _FALLBACK


@functools.cache
def load() -> Callable:
    """The parallel polynomial solver, compiled (or loaded from numba's cache) once per machine."""
    f8_2d, f8_1d = types.float64[:, ::1], types.float64[::1]
    signature = types.void(
        _surface_type,
        _along_type,
        types.int64,
        f8_2d,
        types.float64,
        f8_2d,
        f8_2d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_1d,
        f8_2d,
        types.int64[::1],
        types.boolean[::1],
    )
    return compile_parallel(signature, _solve_rays)


def march(
    solver: PolynomialSurface,
    surface,
    params: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    bounds,
    settings: MarchSettings,
    progress: Callable[[float], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """First roots of every ray: (t, ∇F at the hit, evaluations, fell back), t = inf where nothing was hit.

    Like fsurf.march.march (same arrays, chunks for Ctrl-C and `progress`);
    the rays the polynomial cannot be trusted on are marched by the robust
    marcher afterwards, and `fell back` marks them.
    """
    entry = load()
    shape = origins.shape[:-1]
    o = np.require(origins.reshape(-1, 3), np.float64, ["C", "W"])  # numba's signature wants writable arrays
    d = np.require(directions.reshape(-1, 3), np.float64, ["C", "W"])
    count = o.shape[0]
    t = np.empty(count)
    grad = np.empty((count, 3))
    evals = np.empty(count, dtype=np.int64)
    fell = np.empty(count, dtype=np.bool_)
    box = box_array(bounds)
    p = np.ascontiguousarray(params, dtype=np.float64)
    bern = solver.bernstein_matrix()
    s = settings.array()
    rounding = solver.rounding()
    for c in ray_chunks(count, progress, share=0.95):  # the fallback march takes the rest
        entry(
            surface, solver.along_ray, solver.degree, bern, rounding, o[c], d[c], box, p, s,
            t[c], grad[c], evals[c], fell[c],
        )  # fmt: skip
    if fell.any():
        mt, mg, me = march_rays(surface, p, o[fell], d[fell], bounds, settings, "robust")
        t[fell], grad[fell] = mt, mg
        evals[fell] += me
    if progress is not None:
        progress(1.0)
    return t.reshape(shape), grad.reshape(*shape, 3), evals.reshape(shape), fell.reshape(shape)
