"""The sympy vocabulary shared by the parser and the kernel generator.

The coordinates are real symbols, so sympy differentiates `abs(x)` to
`sign(x)` rather than to a complex expression. `Cbrt` is the real cube root
(sympy's `cbrt` is the principal, complex one, which is NaN for x < 0).
"""

from __future__ import annotations

import sympy

X, Y, Z = sympy.symbols("x y z", real=True)
COORDINATES = (X, Y, Z)


class Cbrt(sympy.Function):
    """Real cube root: cbrt(-8) = -2, with d/du cbrt(u) = 1 / (3 cbrt(u)^2)."""

    is_real = True

    @classmethod
    def eval(cls, arg):
        if arg.is_Number:
            value = abs(arg) ** sympy.Rational(1, 3)
            return -value if arg.is_negative else value
        return None

    def fdiff(self, argindex=1):
        return 1 / (3 * Cbrt(self.args[0]) ** 2)


def parameter(name: str) -> sympy.Symbol:
    """The symbol for a runtime parameter (`a := 0.3`)."""
    return sympy.Symbol(name, real=True)
