"""sympy F → generated packet kernel surface_packet(xs, ys, zs, p, f, fx, fy, fz): F and ∇F over a packet of points.

The point kernel (fsurf.kernels.surface) computes one point per call, and its
`math.sin` is a libm call that keeps any loop around it scalar. The packet
kernel takes structure-of-arrays inputs and outputs (float64[::1], which
vectorise 2.5–3× better than any-layout arrays) and computes every point in
one straight-line loop with fsurf.kernels.vecmath's branch-free functions,
which LLVM's loop vectoriser turns into 2-, 4- or 8-wide code. The same loop
counts the points where some vecmath function is outside its accurate range
(an integer sum, vectorised too); when there are any, a second loop gives
just those points to the point kernel's own code (`math.*`), compiled into
the same module. So every result is within vecmath's stated error (1 ulp per
function) of the point kernel's, and NaN, inf and huge arguments behave as
libm's.

The code comes from the same cse (`surface.point_parts`) as the point kernel,
so F and ∇F are the same expressions. Functions vecmath lacks (tan, asin,
acos, sinh, cosh, asinh, acosh, atanh) stay `math.*` calls in the loop: it is
still correct, but LLVM no longer vectorises it (`SCALAR_FUNCTIONS`; the
header says so). Fourier terms are evaluated over the whole packet first by
fsurf.kernels.fourier_packet (vectorised sums; splines point by point), and the
loop reads their values.

Every packet kernel has one numba signature, `PACKET_SIGNATURE`, so the
marchers take it as a first-class function; it is cached on disk like the
other kernels, under a name made of its code, whose header carries
vecmath's (and the fourier evaluator's) source hash: a change there compiles
afresh. The decorator has no signature, so importing the module compiles
nothing: `load_packet` asks numba's cache first, and a packet that is not
cached can compile in a background thread (`compile_in_background`) while
the point kernel renders, as the REPL does.
"""

from __future__ import annotations

import functools
import hashlib
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import sympy

from fsurf.kernels import surface
from fsurf.kernels.cache import digest, from_disk, load_generated
from fsurf.kernels.fourier_packet import SOURCE_HASH as FOURIER_HASH
from fsurf.kernels.signatures import packet_signature
from fsurf.kernels.surface import (
    FUNCTIONS,
    HELPERS,
    Printer,
    comment,
    common_parts,
    count_operations,
    gradient,
    parameter_comment,
    rewritten,
    source_names,
)

PACKET_FORMAT = 1

# sympy function → (vecmath function, its range predicate or None when every argument is in range)
VECTOR_FUNCTIONS = {
    sympy.sin: ("vm.sin", "vm.trig_in_range"),
    sympy.cos: ("vm.cos", "vm.trig_in_range"),
    sympy.exp: ("vm.exp", None),
    sympy.log: ("vm.log", "vm.log_in_range"),
    sympy.atan: ("vm.atan", None),
    sympy.atan2: ("vm.atan2", None),
    sympy.tanh: ("vm.tanh", None),
}
# functions of the language vecmath has no vector form of: math.* calls in the loop, which then stays scalar
SCALAR_FUNCTIONS = tuple(
    sorted(FUNCTIONS[f] for f in FUNCTIONS if FUNCTIONS[f].startswith("math.") and f not in VECTOR_FUNCTIONS)
)
# cbrt(u) = sign(u) |u|^(1/3) by vecmath's pow; u = 0 (and NaN, inf) is out of pow's range: the point kernel's
VECTOR_HELPERS = {"vcbrt": "def vcbrt(u):\n    return math.copysign(vm.pow(abs(u), 1.0 / 3.0), u)\n"}


def _hash(module_file: str) -> str:
    return hashlib.sha256(Path(module_file).read_bytes()).hexdigest()[:16]


@functools.cache
def vecmath_hash() -> str:
    """vecmath's source hash: packet kernels inline it, so their cache name carries it."""
    from fsurf.kernels import vecmath

    return _hash(vecmath.__file__)


@dataclass(frozen=True)
class PointParts:
    """The point kernel's code before it is put together (as fsurf.kernels.surface._generate makes it)."""

    calls: list  # the distinct fourier calls, in `p`'s order
    temps: list  # sympy's cse: (symbol, value) pairs
    results: list  # F, Fx, Fy, Fz in terms of the temporaries
    names: dict  # the source name of every symbol (temporaries not included)
    evaluations: list[str]  # lines: the fourier calls
    body: list[str]  # lines: the temporaries
    returns: list[str]  # the expressions of F, Fx, Fy, Fz
    helpers: tuple[str, ...]  # the HELPERS the code uses
    operations: int


def point_parts(expr: sympy.Expr, parameters: tuple[str, ...]) -> PointParts:
    """F → the point kernel's cse'd, printed code: the same steps as surface._generate, so the same expressions."""
    compiled = rewritten(expr)
    calls, temps, results, names = common_parts(compiled, gradient(compiled), parameters)
    printer = Printer(dict(names))
    slots = range(len(parameters), len(parameters) + len(calls))
    evaluations = []
    for slot, call in zip(slots, calls, strict=True):
        args = ", ".join(printer.expr(a) for a in call.args)
        evaluations.append(f"    {', '.join(call.names)} = fourier_eval(p, int(p[{slot}]), {args})")
    body = []
    for symbol, value in temps:
        body.append(f"    {symbol} = {printer.expr(value)}")
        printer.names[symbol] = str(symbol)
    returns = [printer.expr(v) for v in results]
    helpers = tuple(sorted(printer.helpers))
    return PointParts(
        calls, temps, results, names, evaluations, body, returns, helpers, count_operations(temps, results)
    )


def point_function(parts: PointParts, parameters: tuple[str, ...], decorator: str, name: str) -> list[str]:
    """The lines of a point kernel (F and its gradient at one point) under `decorator`."""
    in_source = source_names(parameters)
    return [
        decorator,
        f"def {name}(x, y, z, p):",
        '    """F and its gradient (dF/dx, dF/dy, dF/dz) at one point."""',
        *[f"    {in_source[n]} = p[{i}]" for i, n in enumerate(parameters)],
        *parts.evaluations,
        *parts.body,
        f"    f = {parts.returns[0]}",
        f"    fx = {parts.returns[1]}",
        f"    fy = {parts.returns[2]}",
        f"    fz = {parts.returns[3]}",
        "    return f, fx, fy, fz",
        "",
    ]


def helper_lines(helpers) -> list[str]:
    """The small helpers (sign, heaviside, cbrt) the code uses, inlined into it."""
    lines = []
    for name in sorted(helpers):
        lines += ['@njit(inline="always", error_model="numpy")', HELPERS[name], ""]
    return lines


class PacketPrinter(Printer):
    """The point printer with vecmath where it has a function; notes each range predicate it needs."""

    def __init__(self, names):
        super().__init__(names)
        self.predicates: dict[str, tuple] = {}  # predicate text → the sympy arguments it reads
        self.scalar_calls: set[str] = set()  # math.* functions left in the loop
        self.vector_helpers: set[str] = set()

    def _predicate(self, name: str | None, args: list[str], exprs) -> None:
        if name is not None:
            self.predicates.setdefault(f"{name}({', '.join(args)})", tuple(exprs))

    def call(self, e) -> str:
        if e.func in VECTOR_FUNCTIONS:
            name, predicate = VECTOR_FUNCTIONS[e.func]
            args = [self.expr(a) for a in e.args]
            self._predicate(predicate, args, e.args)
            return f"{name}({', '.join(args)})"
        if FUNCTIONS.get(e.func) == "cbrt":
            arg = self.expr(e.args[0])
            self._predicate("vm.pow_in_range", [f"abs({arg})", "0.3333333333333333"], e.args)
            self.vector_helpers.add("vcbrt")
            return f"vcbrt({arg})"
        if FUNCTIONS.get(e.func, "").startswith("math."):
            self.scalar_calls.add(FUNCTIONS[e.func])
        return super().call(e)

    def pow(self, e) -> str:
        base, exp = e.base, e.exp
        if exp == sympy.Rational(1, 2):
            return f"vm.sqrt({self.expr(base)})"
        if exp == -sympy.Rational(1, 2):
            return f"1.0 / vm.sqrt({self.expr(base)})"
        if exp.is_Integer:
            return super().pow(e)  # repeated multiplication: vectorises as it is
        b, x = self.expr(base), self.expr(exp)
        self._predicate("vm.pow_in_range", [b, x], (base, exp))
        return f"vm.pow({b}, {x})"


class _ExactPrinter(Printer):
    """The point printer, with PacketPrinter's bookkeeping (which it never needs)."""

    def __init__(self, names):
        super().__init__(names)
        self.predicates: dict[str, tuple] = {}
        self.scalar_calls: set[str] = set()
        self.vector_helpers: set[str] = set()


@dataclass(frozen=True)
class PacketSource:
    """A packet kernel's source and what the header says about it."""

    source: str
    scalar_calls: tuple[str, ...]  # math.* functions in the vector loop (it does not vectorise)
    predicates: tuple[str, ...]  # the range tests of the recount


def _needed(temps, exprs) -> list:
    """The cse temporaries (in order) that `exprs` depend on, directly or through other temporaries."""
    value = dict(temps)
    wanted, stack = set(), [s for e in exprs for s in e.free_symbols if s in value]
    while stack:
        s = stack.pop()
        if s not in wanted:
            wanted.add(s)
            stack.extend(t for t in value[s].free_symbols if t in value)
    return [(s, v) for s, v in temps if s in wanted]


def generate_packet(
    expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "", vector: bool = True
) -> PacketSource:
    """The packet kernel's Python source for F = `expr`.

    `vector=False` writes the loop with the point kernel's own `math.*` calls
    instead of vecmath's: a packet kernel that computes exactly what the
    point kernel does, point for point (the tests compare marchers with it).
    """
    parameters = tuple(parameters)
    parts = point_parts(expr, parameters)
    names = dict(parts.names)
    printer = PacketPrinter(names) if vector else _ExactPrinter(names)
    point_printer = Printer(dict(names))
    slots = range(len(parameters), len(parameters) + len(parts.calls))

    # fourier terms: their arguments (when not plain x, y, z) into arrays, then one packet evaluation each
    pre = []
    reads = []
    for slot, call in zip(slots, parts.calls, strict=True):
        arrays = []
        for axis, arg in zip("xyz", call.args, strict=True):
            if arg == sympy.Symbol(axis, real=True):
                arrays.append(f"{axis}s")
                continue
            arrays.append(f"{call.names[0]}_{axis}")
            pre.append(f"    {call.names[0]}_{axis} = np.empty(n)")
            pre += ["    for i in range(n):", "        x, y, z = xs[i], ys[i], zs[i]"]
            pre += [f"        {c.names[0]} = {c.names[0]}s[i]" for c in parts.calls[: parts.calls.index(call)]]
            pre.append(f"        {call.names[0]}_{axis}[i] = {point_printer.expr(arg)}")
        outs = ", ".join(f"{name}s" for name in call.names)
        pre.append(f"    {outs} = fourier_packet(p, int(p[{slot}]), {', '.join(arrays)})")
        reads += [f"        {name} = {name}s[i]" for name in call.names]

    body = []
    for symbol, value in parts.temps:
        body.append(f"        {symbol} = {printer.expr(value)}")
        names[symbol] = str(symbol)
    results = [printer.expr(v) for v in parts.results]
    predicates = tuple(printer.predicates)

    loop = [
        "    outside = 0",
        "    for i in range(n):",
        "        x, y, z = xs[i], ys[i], zs[i]",
        *reads,
        *body,
        *[f"        {out}[i] = {r}" for out, r in zip(("f", "fx", "fy", "fz"), results, strict=True)],
    ]
    recount = []
    if predicates:
        ok = " & ".join(predicates)
        needed = _needed(parts.temps, [a for p in printer.predicates.values() for a in p])
        recount_printer = PacketPrinter(dict(parts.names))
        for symbol, _ in needed:
            recount_printer.names[symbol] = str(symbol)
        loop.append(f"        outside += 0 if {ok} else 1")
        recount = [
            "    if outside:  # rare: those points again, with libm",
            "        for i in range(n):",
            "            x, y, z = xs[i], ys[i], zs[i]",
            *["    " + line for line in reads],
            *[f"            {s} = {recount_printer.expr(v)}" for s, v in needed],
            f"            if not ({ok}):",
            "                f[i], fx[i], fy[i], fz[i] = point(x, y, z, p)",
        ]

    helpers = set(parts.helpers) | printer.helpers
    scalar = tuple(sorted(printer.scalar_calls))
    header = [
        "# fsurf packet kernel: generated, do not edit.",
        *comment("equation", equation or sympy.sstr(expr)),
        *comment("F(x, y, z)", sympy.sstr(expr)),
        *parameter_comment(parameters, source_names(parameters)),
        *[
            line
            for slot, call in zip(slots, parts.calls, strict=True)
            for line in comment("fourier", f"{call.names[0]} = {call.spec.text()}, its data at p[int(p[{slot}])]")
        ],
        f"# vecmath:    fsurf.kernels.vecmath {vecmath_hash()}",
        *(
            [
                f"# evaluator:  fsurf.fourier.evaluate {surface._evaluator_hash()},"
                f" fsurf.kernels.fourier_packet {FOURIER_HASH}"
            ]
            if parts.calls
            else []
        ),
        f"# operations: {parts.operations} (F and gradient, after cse; the point kernel's)",
        "# vector loop: "
        + (f"does not vectorise: {', '.join(scalar)} stay libm calls" if scalar else "straight-line, no call"),
        f"# recount:    {', '.join(predicates) or 'none: every function is accurate everywhere'}",
        *([] if vector else ["# exact:      the point kernel's math.* in the loop (vector=False)"]),
        f"# packet format {PACKET_FORMAT}",
        "import math",
        "",
        "import numpy as np",
        "from numba import njit",
        "",
        *(
            [
                "from fsurf.fourier.evaluate import fourier_eval",
                "from fsurf.kernels.fourier_packet import fourier_packet",
            ]
            if parts.calls
            else []
        ),
        "from fsurf.kernels import vecmath as vm",
        "",
        "",
    ]
    vector_helpers = []
    for name in sorted(printer.vector_helpers):
        vector_helpers += ['@njit(inline="always", error_model="numpy")', VECTOR_HELPERS[name], ""]
    in_source = source_names(parameters)
    args = [f"    {in_source[n]} = p[{i}]" for i, n in enumerate(parameters)]
    function = [
        '@njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)',
        "def surface_packet(xs, ys, zs, p, f, fx, fy, fz):",
        '    """F and its gradient at every point of a packet: one vector loop, the point code where vecmath',
        '    is out of range."""',
        "    n = xs.size",
        *args,
        *pre,
        *loop,
        *recount,
        "",
    ]
    point = point_function(parts, parameters, '@njit(nogil=True, error_model="numpy")', "point")
    source = "\n".join(header + helper_lines(helpers) + vector_helpers + point + ["", *function])
    return PacketSource(source, scalar, predicates)


# --- compiling, loading, compiling in the background --------------------------------------------


@dataclass(frozen=True)
class Packet:
    """A compiled packet kernel: the numba dispatcher (PACKET_SIGNATURE compiled), its source, how it was made."""

    kernel: object
    source: str
    path: Path
    compile_s: float  # seconds spent compiling or loading in this process
    cached: bool  # True when numba loaded it from the on-disk cache
    vectorised: bool  # False when the loop keeps libm calls (SCALAR_FUNCTIONS)


_packets: dict[str, Packet] = {}
_pending: dict[str, Future] = {}
_lock = threading.Lock()
_compile_lock = threading.Lock()  # one packet compile at a time
_executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fsurf-packet")
compile_count = 0  # packet kernels compiled (not loaded from any cache) in this process


@functools.lru_cache(maxsize=256)
def generated(expr: sympy.Expr, parameters: tuple[str, ...], equation: str, vector: bool = True) -> PacketSource:
    return generate_packet(expr, parameters, equation, vector)


def load_packet(
    expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "", compile: bool = True, vector: bool = True
):
    """The packet kernel for F = `expr`: from memory, from the disk cache, or (when `compile`) compiled now.

    Returns None when it is neither in memory nor on disk and `compile` is False.
    """
    global compile_count
    made = generated(expr, tuple(parameters), equation, vector)
    key = digest(made.source)
    with _lock:
        if key in _packets:
            return _packets[key]
    # a caller that will not compile must not wait for a compile in progress either (the background's)
    if not _compile_lock.acquire(blocking=compile):
        return None
    try:
        with _lock:
            if key in _packets:
                return _packets[key]
        start = time.perf_counter()
        module = load_generated(made.source, "packet")
        dispatcher = module.surface_packet
        cached = from_disk(dispatcher, packet_signature)
        if not cached:
            if not compile:
                return None
            dispatcher.compile(packet_signature)
            compile_count += 1
        packet = Packet(
            dispatcher, made.source, Path(module.__file__), time.perf_counter() - start, cached, not made.scalar_calls
        )
        with _lock:
            _packets[key] = packet
        return packet
    finally:
        _compile_lock.release()


def compile_in_background(expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "") -> Future:
    """Start compiling the packet kernel in a worker thread (once per equation); the Future gives the Packet.

    The thread holds numba's compiler lock while it compiles, and the GIL for
    much of it: start it after the render that needs the point kernel has its
    compiled code, as the REPL does, and the render's nogil march runs beside it.
    """
    key = digest(generated(expr, tuple(parameters), equation).source)
    with _lock:
        if key in _packets:
            done: Future = Future()
            done.set_result(_packets[key])
            return done
        if key not in _pending:
            _pending[key] = _executor.submit(load_packet, expr, tuple(parameters), equation)
        return _pending[key]


def packet_source(expr: sympy.Expr, parameters: tuple[str, ...] = (), equation: str = "") -> str:
    """The generated packet source for F = `expr` (what `--show-code packet` prints)."""
    return generated(expr, tuple(parameters), equation).source
