"""Generated interval kernels contain the point kernel's values; domain edges and poles of the inclusion functions.

Each inclusion function's containment and tightness is checked exactly (fractions, mpmath) in
tests/kernels/test_inclusion.py; here the generated kernels that nest them are sampled.
"""

import math

import numpy as np
import pytest

from fsurf.kernels import inclusion as iv
from fsurf.kernels.interval import compile_interval


def check(result, values):
    values = np.asarray(values, dtype=float)
    defined = values[np.isfinite(values)]
    if defined.size == 0:
        return
    lo, hi = result
    assert lo <= defined.min() and defined.max() <= hi, (result, defined.min(), defined.max())


def test_outside_the_domain_is_empty():
    for name, a in [("isqrt", (-3.0, -1.0)), ("ilog", (-2.0, 0.0)), ("iasin", (2.0, 3.0)), ("iacosh", (-1.0, 0.5))]:
        lo, hi = getattr(iv, name)(a)
        assert math.isnan(lo) and math.isnan(hi), name


def test_poles_give_the_whole_line():
    assert iv.idiv((1.0, 2.0), (-1.0, 1.0)) == (-math.inf, math.inf)
    assert iv.iinv((0.0, 0.0)) == (-math.inf, math.inf)
    assert iv.itan((1.5, 1.7)) == (-math.inf, math.inf)
    lo, hi = iv.iatan2((-0.1, 0.1), (-2.0, -1.0))  # across the branch cut: all of (−π, π], rounded outward
    assert lo == math.nextafter(-math.pi, -math.inf) and hi == math.nextafter(math.pi, math.inf)


@pytest.mark.parametrize(
    "text",
    [
        "sin(x) sin(y) sin(z) = -0.1",
        "(x^2 + y^2 + z^2 + 0.84)^2 = 4 (x^2 + y^2)",
        "sqrt(1 - x^2 - y^2) = z",
        "atan2(y, x) + exp(z/3) = 1 / (x - 0.3)",
        "a := 0.7; min(abs(x) - a, max(y, z^3)) + hypot(x, y) cbrt(z) = 0.2",
    ],
)
def test_generated_interval_kernel_contains_the_point_kernel(text):
    from fsurf.scene import scene_from_text
    from fsurf.symbols import COORDINATES

    scene = scene_from_text(text)
    expr = scene.equation.expr
    names = tuple(sorted(s.name for s in expr.free_symbols if s not in COORDINATES))
    from fsurf.kernels import surface as kernel

    point = kernel.compile_surface(expr, names, text)
    bounds = compile_interval(expr, names, text)
    p = point.parameter_array(scene.env.parameters)
    rng = np.random.default_rng(7)
    for _ in range(60):
        lo = rng.uniform(-2, 2, 3)
        hi = lo + rng.exponential(0.3, 3)
        box = bounds(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], p)
        pts = rng.uniform(lo, hi, (200, 3))
        values = np.array([point.surface(*q, p) for q in pts])
        for k in range(4):
            check((box[2 * k], box[2 * k + 1]), values[:, k])


def test_a_divisor_that_reaches_zero_at_an_end_gives_a_half_line():
    """1/b over (0, 2] is [1/2, inf]: the whole line there threw away the sign an even pole keeps on both
    sides (z^-2 = 1/z² ≥ 1/max z²), so no box beside z = 0 could be ruled out."""
    lo, hi = iv.iinv((0.0, 2.0))
    assert lo <= 0.5 < math.nextafter(0.5, 1.0) and lo > 0.49 and hi == math.inf
    lo, hi = iv.iinv((-2.0, 0.0))
    assert lo == -math.inf and -0.5 <= hi < -0.49
    lo, hi = iv.idiv((1.0, 3.0), (0.0, 2.0))
    assert 0.49 < lo <= 0.5 and hi == math.inf
    lo, hi = iv.idiv((-1.0, 3.0), (0.0, 2.0))  # a numerator of both signs: every value
    assert (lo, hi) == (-math.inf, math.inf)
    lo, hi = iv.ipow_int((-0.5, 0.25), -2)  # z^-2 for z in [-0.5, 0.25]: at least 4
    assert 3.99 < lo <= 4.0 and hi == math.inf
