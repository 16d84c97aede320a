"""What parsing produces: immutable statements, and the Env of the user's definitions.

A REPL that hits an error keeps its old Env and Scene: nothing here is ever
changed in place.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fsurf.errors import FsurfError
from fsurf.lang.words import reserved

if TYPE_CHECKING:  # sympy loads only where an expression is built: a cached render never needs it
    import sympy


@dataclass(frozen=True)
class Env:
    """The user's definitions so far; never changed in place.

    `parameters` are runtime constants (`a := 0.3`) that stay symbols in
    equations; `expressions` (`r := sqrt(x^2+y^2)`) and `functions`
    (`g(u, v) := u^2 + v^2`, body in `Symbol(arg, real=True)`) are
    substituted where used. A name lives in at most one of the three.
    `ranges` holds the range (lo, hi) of each parameter defined with one
    (`a := 0.3 in 0:1`), for views that show a slider; a definition without
    `in` gives its parameter no range.
    """

    parameters: dict[str, float] = field(default_factory=dict)
    expressions: dict[str, sympy.Expr] = field(default_factory=dict)
    functions: dict[str, tuple[tuple[str, ...], sympy.Expr]] = field(default_factory=dict)
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)

    def with_parameter(self, name: str, value: float, range: tuple[float, float] | None = None) -> Env:  # noqa: A002
        """A new Env where parameter `name` has `value` (and `range`, or none)."""
        reason = reserved(name)
        if reason:
            raise FsurfError(reason)
        return self._define(name, "parameter", float(value), range)

    def names(self) -> list[str]:
        """Every user-defined name, sorted (for completion)."""
        return sorted({*self.parameters, *self.expressions, *self.functions})

    def _define(self, name: str, kind: str, value, range: tuple[float, float] | None = None) -> Env:  # noqa: A002
        tables = {
            "parameter": dict(self.parameters),
            "expression": dict(self.expressions),
            "function": dict(self.functions),
        }
        for table in tables.values():
            table.pop(name, None)
        tables[kind][name] = value
        ranges = {n: r for n, r in self.ranges.items() if n != name}
        if range is not None:
            ranges[name] = (float(range[0]), float(range[1]))
        return Env(tables["parameter"], tables["expression"], tables["function"], ranges)


@dataclass(frozen=True)
class Equation:
    """A surface F = 0, with F = lhs - rhs (or the bare expression)."""

    expr: sympy.Expr
    text: str
    line: int
    column: int

    @property
    def parameters(self) -> tuple[str, ...]:
        """The names of the parameters F uses, sorted: the order the kernels read them from `p`."""
        from fsurf.symbols import COORDINATES

        return tuple(sorted(s.name for s in self.expr.free_symbols if s not in COORDINATES))


@dataclass(frozen=True)
class Definition:
    """`name := ...`; kind is 'parameter' (float), 'expression' or 'function'; `range` (lo, hi) for
    `a := 0.3 in 0:1`, None without `in`."""

    name: str
    kind: str
    value: object
    line: int
    column: int
    range: tuple[float, float] | None = None


@dataclass(frozen=True)
class Setting:
    """A scene setting such as ('size', (512, 512)), values normalised."""

    name: str
    value: object
    line: int
    column: int


@dataclass(frozen=True)
class Save:
    """`save PATH`: write the render here."""

    path: str
    line: int
    column: int


@dataclass(frozen=True)
class Mesh:
    """`mesh PATH [resolution N]`: write the surface's triangles here (fsurf.app.mesh); resolution None: the default."""

    path: str
    resolution: int | None
    line: int
    column: int


@dataclass(frozen=True)
class Sweep:
    """One `NAME from START to END [ease ...]` of an animate statement; ease is 'linear', 'in', 'out' or 'in-out'."""

    name: str
    start: float
    end: float
    ease: str
    line: int
    column: int


@dataclass(frozen=True)
class Animate:
    """`animate ...`: sweeps over `frames` frames; `end` is the offset in the text just past the statement."""

    sweeps: tuple[Sweep, ...]
    frames: int
    fps: float
    line: int
    column: int
    end: int
