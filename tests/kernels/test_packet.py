"""The packet kernel (fsurf.kernels.packet) against the point kernel it is made from, kernel kind by kind.

Every case is evaluated at the same points by both: the point kernel one
point at a time, the packet kernel over packets of every length up to a few
vector widths (so the vector loop's remainder is exercised too). With
vecmath (the default) every value must be within PACKET_ERROR of the point
kernel's, relative to the largest term that could have cancelled (vecmath
is within 1 ulp a function, and cse'd expressions of a few dozen operations
amplify that by at most their condition); NaN and inf exactly where the
point kernel has them. With `vector=False` (the point kernel's own math.* in
the loop) the values are the point kernel's, bit for bit.
"""

import math

import numpy as np
import pytest
from numba import njit, types

from fsurf.app.sampling import sample
from fsurf.fourier import files
from fsurf.fourier.spec import resolve_boxes
from fsurf.kernels import packet as pk
from fsurf.kernels.signatures import packet_type, surface_type
from fsurf.kernels.surface import compile_surface
from fsurf.scene import scene_from_text

PACKET_ERROR = 1e-13  # relative to 1 + |value|: a few ulps of every function, times the expression's condition
RNG = np.random.default_rng(17)

# kind → equation: every function vecmath has, the ones it lacks (scalar calls in the loop), parameters, helpers
CASES = {
    "eggcrate": "sin(x) sin(y) sin(z) = 0.1",
    "gyroid": "sin(x) cos(y) + sin(y) cos(z) + sin(z) cos(x) = 0",
    "quartic": "(x^2 + y^2 + z^2 + 0.8775)^2 = 4 (x^2 + y^2)",
    "composed": "exp(-x^2) + log(1 + y^2) + atan2(z, x + 2) + (2 + cos(y))^1.5 = 2",
    "others": "tanh(x) + atan(y z) + cbrt(x y) + abs(z) + sqrt(1 - x^2) + log(y) = 1",
    "parameters": "a := 0.3\nb := 2\nsin(a x) + b y = z",
    "no vector form": "tan(x) + sinh(y) = z",
}


def _kernels(text: str, tmp_path=None, vector: bool = True):
    scene = scene_from_text(text)
    eq = scene.equation
    expr = resolve_boxes(eq.expr, scene.bounds)
    kernel = compile_surface(expr, eq.parameters, eq.text)
    packet = pk.load_packet(expr, eq.parameters, eq.text, vector=vector)
    return kernel, packet, kernel.parameter_array(scene.env.parameters)


_F8 = types.float64[::1]


@njit(types.float64[:, ::1](surface_type, _F8, _F8, _F8, _F8))  # typed: compiled once for every kernel
def _scalar(surface, xs, ys, zs, p):
    out = np.empty((4, xs.size))
    for i in range(xs.size):
        out[0, i], out[1, i], out[2, i], out[3, i] = surface(xs[i], ys[i], zs[i], p)
    return out


@njit(types.float64[:, ::1](packet_type, _F8, _F8, _F8, _F8, types.int64))
def _packets(packet, xs, ys, zs, p, width):
    """The packet kernel over packets of `width` points (the last one shorter)."""
    n = xs.size
    f, fx, fy, fz = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for s in range(0, n, width):
        e = min(n, s + width)
        packet(xs[s:e], ys[s:e], zs[s:e], p, f[s:e], fx[s:e], fy[s:e], fz[s:e])
    out = np.empty((4, n))
    out[0], out[1], out[2], out[3] = f, fx, fy, fz
    return out


def _points(n: int = 600):
    """Points in and around the usual box, and a few that leave vecmath's ranges (huge, NaN, inf, zeros)."""
    xs, ys, zs = (RNG.uniform(-6.0, 6.0, n) for _ in range(3))
    special = [0.0, -0.0, 1e300, -1e300, 1e-310, math.inf, -math.inf, math.nan, 1e16, 710.0]
    for k, v in enumerate(special):
        xs[7 * k], ys[7 * k + 3], zs[7 * k + 5] = v, v, v
    return xs, ys, zs


def assert_within(a, b, bound):
    """a and b are NaN (and ±inf) at the same places and within bound · (1 + |b|) elsewhere."""
    same_nan = np.isnan(a) == np.isnan(b)
    assert same_nan.all(), f"NaN differs at {np.flatnonzero(~same_nan)[:5]}"
    finite = np.isfinite(b)
    assert (a[~finite & ~np.isnan(b)] == b[~finite & ~np.isnan(b)]).all(), "an infinity differs"
    err = np.abs(a[finite] - b[finite]) / (1.0 + np.abs(b[finite]))
    assert err.max(initial=0.0) <= bound, f"largest relative error {err.max():.3g} > {bound:g}"


@pytest.mark.parametrize("kind", CASES)
def test_packet_equals_the_point_kernel_within_its_error(kind):
    kernel, packet, p = _kernels(CASES[kind])
    xs, ys, zs = _points()
    expected = _scalar(kernel.surface, xs, ys, zs, p)
    for width in (1, 3, 64, 600):
        got = _packets(packet.kernel, xs, ys, zs, p, width)
        for row in range(4):
            assert_within(got[row], expected[row], PACKET_ERROR)


def test_exact_packets_are_the_point_kernel_bit_for_bit():
    kernel, packet, p = _kernels(CASES["composed"], vector=False)
    xs, ys, zs = _points()
    expected = _scalar(kernel.surface, xs, ys, zs, p)
    got = _packets(packet.kernel, xs, ys, zs, p, 64)
    assert np.array_equal(got, expected, equal_nan=True)


def test_the_header_says_whether_the_loop_vectorises():
    vectorised = pk.packet_source(scene_from_text("sin(x) + exp(y) = z").equation.expr)
    assert "straight-line, no call" in vectorised and "math.sin" not in vectorised.split("def surface_packet")[1]
    scalar = pk.packet_source(scene_from_text("tan(x) = z").equation.expr)
    assert "does not vectorise: math.tan" in scalar


@pytest.fixture(scope="module")
def fourier_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("packet-fourier")
    # periodic and not symmetric: a mirrored (even) series is real, and would hide a wrong sign in its imaginary parts
    data, box = sample("(x - 0.2)^2 + (y + 0.1)^2 + (z - 0.3)^2 - 1 + 0.3 x y z + 0.2 exp(x)", 12, bounds=(-1.5, 1.5))
    path = folder / "field.npz"
    files.save(path, data, box, True)
    return path


@pytest.mark.parametrize(
    "options",
    ["terms=27, select=lowest", "terms=125, select=lowest", "terms=343, select=lowest", "terms=729, select=lowest",
     "terms=40", "eval=spline", "eval=direct"],
    ids=["terms 3³", "terms 5³", "terms 7³", "terms 9³", "sparse", "spline", "direct"],
)  # fmt: skip
def test_fourier_terms_over_packets(fourier_files, options):
    """Each fourier evaluator over packets (direct dense or sparse, spline), inside the box and outside it.
    The dense cubes' z rows (the Hermitian half: 2, 3, 4, 5 and 7 terms) take the four-term groups and
    the three-term tail in each combination."""
    text = f"fourier({fourier_files}, {options}) + 0.1 sin(x) = 0\nbounds -1.5:1.5"
    kernel, packet, p = _kernels(text)
    if "terms=" in options and options != "terms=40":
        side = round(int(options.split("=")[1].split(",")[0]) ** (1 / 3))
        assert kernel.fourier[0].prepared.shape == (side, side, side // 2 + 1)  # dense: the Hermitian half
    xs, ys, zs = (RNG.uniform(-2.0, 2.0, 300) for _ in range(3))
    expected = _scalar(kernel.surface, xs, ys, zs, p)
    for width in (5, 64):
        got = _packets(packet.kernel, xs, ys, zs, p, width)
        scale = np.abs(expected).max(axis=1, keepdims=True)
        assert np.abs(got - expected).max() <= 1e-12 * (1 + scale.max()), "packet fourier differs"
