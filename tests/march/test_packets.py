"""Robust marching in packets of rays (fsurf.march.packets) against robust marching one ray at a time.

With the exact packet kernel (`vector=False`: the point kernel's own math.*
in the packet loop) every rule must be the robust marcher's step for step:
t, ∇F, evaluations and the `exhausted` flag equal bit for bit, on scenes
that exercise each branch (refinement, dips and touches, domain edges,
poles, the finer re-march, running out of steps, rays that miss the box).
With the vecmath packet kernel the hits are the same and the depths within
2·tol (rays grazing a silhouette may go either way: at most a few pixels).
Renders through fsurf.render use the packet path once it is ready
(`packets.ready`) and give the same picture as FSURF_PACKETS=0.
"""

import numpy as np
import pytest
from helpers.packets import assert_same_hits_within_tol, packet_setup

from fsurf.fourier.spec import resolve_boxes
from fsurf.kernels import packet as packet_kernels
from fsurf.march import packets, robust
from fsurf.render import render_scene
from fsurf.scene import scene_from_text

SIZE = 24
CASES = {
    "eggcrate": "sin(x) sin(y) sin(z) = 0.1",
    "double root (touch)": "(x^2 + y^2 + z^2 - 1)^2 = 0; bounds -2:2",
    "domain edges": "sqrt(1 - x^2 - y^2) = z + 0.5; bounds -2:2",
    "pole": "1 / (x - 0.3) + z = 0; bounds -2:2",
    "thin shell": "abs(x^2 + y^2 + z^2 - 1) = 0.001; bounds -2:2",
    "few steps": "sin(3 x) sin(3 y) sin(3 z) = 0.1; set max_steps=12",
}


def _setup(text: str, vector: bool, size: int = SIZE):
    made = packet_setup(text, vector, size)
    return made.scene, made.kernel, made.packet, made.p, made.origins, made.directions


def _both(text: str, vector: bool, size: int = SIZE):
    scene, kernel, packet, p, o, d = _setup(text, vector, size)
    settings = scene.march_settings()
    one = robust.march(kernel.surface, p, o, d, scene.bounds, settings)
    many = packets.march(kernel.surface, packet.kernel, p, o, d, scene.bounds, settings)
    return one, many, settings


@pytest.mark.parametrize("case", CASES)
def test_exact_packets_march_as_robust_does_bit_for_bit(case):
    one, many, _ = _both(CASES[case], vector=False)
    assert np.isfinite(one.t).any() or case == "few steps"
    assert np.array_equal(one.t, many.t), f"{int((one.t != many.t).sum())} depths differ"
    assert np.array_equal(one.grad, many.grad, equal_nan=True)
    assert np.array_equal(one.evals, many.evals)
    assert np.array_equal(one.exhausted, many.exhausted)


def test_running_out_of_steps_is_flagged():
    one, many, _ = _both(CASES["few steps"], vector=False)
    assert many.exhausted.any() and not np.isfinite(many.t[many.exhausted]).any()


@pytest.mark.parametrize("case", ["eggcrate", "double root (touch)", "thin shell"])
def test_vecmath_packets_give_the_same_hits_within_tol(case):
    one, many, settings = _both(CASES[case], vector=True, size=48)
    assert_same_hits_within_tol(one, many, settings.tol)


def test_a_window_of_rays_marches_as_in_the_whole_image():
    scene, kernel, packet, p, o, d = _setup(CASES["eggcrate"], vector=True)
    settings = scene.march_settings()
    whole = packets.march(kernel.surface, packet.kernel, p, o, d, scene.bounds, settings)
    part = packets.march(kernel.surface, packet.kernel, p, o[5:17, 3:11], d[5:17, 3:11], scene.bounds, settings)
    assert np.array_equal(whole.t[5:17, 3:11], part.t)


def test_renders_use_packets_once_ready_and_give_the_same_picture(monkeypatch):
    text = f"{CASES['eggcrate']}\nsize 32x32\nset polynomial=0"
    scene = scene_from_text(text)
    expr = resolve_boxes(scene.equation.expr, scene.bounds)
    packet_kernels.load_packet(expr, scene.equation.parameters, scene.equation.text)  # compiled and cached
    packets.load()
    with_packets = render_scene(scene)
    assert packets.ready(expr, scene.equation.parameters, scene.equation.text) is not None
    monkeypatch.setenv("FSURF_PACKETS", "0")
    assert packets.ready(expr, scene.equation.parameters, scene.equation.text) is None
    one_by_one = render_scene(scene)
    same = np.isfinite(with_packets.depth) == np.isfinite(one_by_one.depth)
    assert same.mean() >= 1 - 2 / same.size
    both = np.isfinite(with_packets.depth) & np.isfinite(one_by_one.depth)
    assert np.abs(with_packets.depth[both] - one_by_one.depth[both]).max() <= 2 * scene.march_settings().tol
    assert with_packets.stats["evals_per_ray_mean"] == pytest.approx(one_by_one.stats["evals_per_ray_mean"], rel=0.01)


def _source(text: str) -> str:
    eq = scene_from_text(text).equation
    return packet_kernels.packet_source(eq.expr, eq.parameters, eq.text)


def test_the_packet_path_is_off_where_it_would_not_pay():
    scene = scene_from_text("tan(x) = z")
    eq = scene.equation
    assert packets.ready(eq.expr, eq.parameters, eq.text) is None  # math.tan keeps the packet loop scalar
    assert packets.pays(_source(CASES["eggcrate"])) and packets.pays(_source("exp(x) + y^2 = z"))
    assert not packets.pays(_source("(x^2 + y^2 + z^2 + 0.8775)^2 = 4 (x^2 + y^2)"))  # a polynomial: a few ns
    polynomial = scene_from_text(" + ".join(f"{k + 1} x^{k % 7} y^{k % 5} z^{k % 3}" for k in range(40)) + " = 1")
    assert not packets.may_pay(polynomial.equation.expr)  # so a long polynomial's packet source is never generated
    assert packets.may_pay(scene_from_text("sqrt(x) + y^1.5 = z").equation.expr)
    assert not packets.compile_for_next_image(scene_from_text("x^2 + y^2 + z^2 = 1; method certified"))


def test_the_next_image_s_packet_kernel_compiles_in_the_background():
    """After an image the REPL starts the packet kernel's compile in a worker thread; once done, `ready` has it."""
    packets.load()
    scene = scene_from_text("sin(1.25 x) sin(y) sin(z) = 0.05\nsize 8x8\nmethod robust")  # compiled by no other test
    eq = scene.equation
    expr = resolve_boxes(eq.expr, scene.bounds)
    assert packets.compile_for_next_image(scene)
    pending = packet_kernels.compile_in_background(expr, eq.parameters, eq.text)  # the one already started
    packet = pending.result(timeout=600)
    assert packet.vectorised
    assert packets.ready(expr, eq.parameters, eq.text) is packet
