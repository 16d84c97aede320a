"""The robust marcher's "F turned twice" rule, both ways round (fsurf.march.robust.turned_twice).

bench/SKIPPING.md's 64³ Fourier octahedron changed depth by 1.8e-2 of the
scene size with skip_empty off: a ripple of the series dipped below zero for
0.027 (a quarter of robust's largest step) between two samples where F rose
at both, the second lower than the first, and robust stepped over it. Here
the same shape on a ray along x: F rises everywhere but for a narrow dip that
crosses zero, placed between two of robust's regular steps so that both see
F rising. Both the one-ray marcher and the packet marcher must find its first
root.
"""

import math

import numpy as np

from fsurf.kernels import packet as packet_kernels
from fsurf.kernels.surface import compile_surface
from fsurf.march import packets, robust
from fsurf.scene import scene_from_text

WIDTH = 0.02  # the dip's width: its negative stretch is about 0.044 long, a third of robust's largest step
DEPTH = 1.0


def _dip_case():
    """A ray from x = -3 along +x into the box -2:2, and F = 0.3 + 0.1 x - exp(-((x - c)/WIDTH)²) with the
    dip's centre c just before robust's 15th step (which sees only its rising tail)."""
    probe = scene_from_text("x = 0\nbounds -2:2")
    step = probe.march_settings().max_step
    c = -2.0 + 15 * step - 2 * WIDTH  # 2 widths before the sample: its tail lowers F there by e^-4 DEPTH
    assert DEPTH * math.exp(-4) > 0.1 * step  # ... more than the slope raises it over one step
    text = f"0.3 + 0.1 x - {DEPTH!r} exp(-((x - {c!r}) / {WIDTH!r})^2) = 0\nbounds -2:2\nset polynomial=0"
    scene = scene_from_text(text)
    root = _first_root(lambda x: 0.3 + 0.1 * x - DEPTH * np.exp(-(((x - c) / WIDTH) ** 2)), c - 5 * WIDTH, c)
    return scene, root + 3.0  # t along the ray from x = -3


def _first_root(g, a, b):
    xs = np.linspace(a, b, 100001)
    k = int(np.nonzero(g(xs) < 0)[0][0])
    lo, hi = xs[k - 1], xs[k]
    for _ in range(80):
        m = 0.5 * (lo + hi)
        lo, hi = (m, hi) if g(m) > 0 else (lo, m)
    return 0.5 * (lo + hi)


def test_a_dip_between_two_rising_samples_is_not_stepped_over():
    scene, root = _dip_case()
    eq = scene.equation
    kernel = compile_surface(eq.expr, eq.parameters, eq.text)
    p = kernel.parameter_array(scene.env.parameters)
    o, d = np.array([[-3.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]])
    settings = scene.march_settings()
    one = robust.march(kernel.surface, p, o, d, scene.bounds, settings)
    assert abs(one.t[0] - root) <= 2 * settings.tol, f"robust hit {one.t[0]}, the first root is at {root}"
    packet = packet_kernels.load_packet(eq.expr, eq.parameters, eq.text, vector=False)
    many = packets.march(kernel.surface, packet.kernel, p, o, d, scene.bounds, settings)
    assert many.t[0] == one.t[0] and many.evals[0] == one.evals[0]


def test_the_rule_reads_both_shapes():
    assert robust.turned_twice(1.0, -1.0, 2.0, -1.0)  # towards zero at both, further at the second: a bump
    assert robust.turned_twice(1.0, 1.0, 0.5, 1.0)  # away from zero at both, nearer at the second: a dip
    assert robust.turned_twice(-1.0, -1.0, -0.5, -1.0)  # the same below zero
    assert not robust.turned_twice(1.0, 1.0, 2.0, 1.0)  # rising all the way
    assert not robust.turned_twice(1.0, -1.0, 0.5, -1.0)  # falling all the way
