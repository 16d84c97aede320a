"""The certified marcher with monotone cells sampled in packets (fsurf.march.frustum's packet queue) against the
same marcher sampling one ray at a time.

With the exact packet kernel (`vector=False`: the point kernel's own math.*
in the packet loop) the packet queue must change nothing: each ray's cells
are taken in its own order and every rule is `_monotone_ray`'s and
rays.refine's, so t, ∇F, point and interval evaluations and each pixel's
proof are equal bit for bit, on scenes that reach each branch (refinement,
touches, domain edges, poles, min/max/abs, proofs that run out of budget,
rays that miss the box). With the vecmath packet kernel the hits are the same
and the depths within 2·tol. Renders use the packets once F's packet kernel
and the marcher's packet form are compiled, from a render plan too (no sympy).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers.packets import assert_same_hits_within_tol, packet_setup

from fsurf.fourier.spec import resolve_boxes
from fsurf.kernels import packet as packet_kernels
from fsurf.kernels.pruned import compile_pruned
from fsurf.march import frustum
from fsurf.render import render_scene
from fsurf.scene import scene_from_text

SIZE = 32
CASES = {
    "eggcrate": "sin(x) sin(y) sin(z) = 0.1",
    "double root (touch)": "(x^2 + y^2 + z^2 - 1)^2 = 0; bounds -2:2",
    "domain edges": "sqrt(1 - x^2 - y^2) = z + 0.5; bounds -2:2",
    "pole": "1 / (x - 0.3) + z = 0; bounds -2:2",
    "lattice in a sphere": "max(sqrt(x^2+y^2+z^2)*6 - 5, abs(sin(6x) cos(6y) + sin(6y) cos(6z) + "
    "sin(6z) cos(6x)) - 0.2) = 0; bounds -1:1; eye 0, 0, 3.2; fov 36",
    "few interval evaluations": "sin(3 x) sin(3 y) sin(3 z) = 0.1; set max_steps=2",
}


def _both(text: str, vector: bool, size: int = SIZE):
    made = packet_setup(text, vector, size)
    scene, eq = made.scene, made.scene.equation
    pruned = compile_pruned(made.expr, eq.parameters, eq.text)
    settings = scene.march_settings()
    surface, p, o, d = made.kernel.surface, made.p, made.origins, made.directions
    one = frustum.march(surface, pruned, p, o, d, scene.bounds, settings)
    many = frustum.march(surface, pruned, p, o, d, scene.bounds, settings, packet=made.packet.kernel)
    return one, many, settings


@pytest.mark.parametrize("case", CASES)
def test_exact_packets_march_as_one_ray_at_a_time_bit_for_bit(case):
    one, many, _ = _both(CASES[case], vector=False)
    assert np.isfinite(one.t).any()
    if case != "double root (touch)":  # (no cell of it is monotone: its rays touch, and leave by the per-ray proof)
        assert one.cells[:, frustum.MONOTONE_CELLS].sum() > 0  # the packet queue had work
    assert np.array_equal(one.t, many.t), f"{int((one.t != many.t).sum())} depths differ"
    assert np.array_equal(one.grad, many.grad, equal_nan=True)
    assert np.array_equal(one.evals, many.evals)
    assert np.array_equal(one.interval_evals, many.interval_evals)
    assert np.array_equal(one.proof, many.proof)
    assert np.array_equal(one.cells, many.cells)


def test_the_budget_case_reaches_unproven_pixels():
    one, many, _ = _both(CASES["few interval evaluations"], vector=False)
    unproven = many.proof == frustum.UNPROVEN
    assert unproven.any() and np.array_equal(one.proof == frustum.UNPROVEN, unproven)


@pytest.mark.parametrize("case", ["eggcrate", "lattice in a sphere", "double root (touch)"])
def test_vecmath_packets_give_the_same_hits_within_tol(case):
    one, many, settings = _both(CASES[case], vector=True, size=48)
    assert_same_hits_within_tol(one, many, settings.tol)


def test_renders_use_packets_once_compiled_and_give_the_same_picture(monkeypatch):
    text = f"{CASES['eggcrate']}\nsize 32x32\nset polynomial=0"
    scene = scene_from_text(text)
    expr = resolve_boxes(scene.equation.expr, scene.bounds)
    packet_kernels.load_packet(expr, scene.equation.parameters, scene.equation.text)  # compiled and cached
    frustum.PACKET_ENTRY.load()
    with_packets = render_scene(scene)
    assert with_packets.stats["packets"] and with_packets.stats["method"] == "certified"
    monkeypatch.setenv("FSURF_PACKETS", "0")
    one_by_one = render_scene(scene)
    assert not one_by_one.stats["packets"]
    assert np.array_equal(np.isfinite(with_packets.depth), np.isfinite(one_by_one.depth))
    both = np.isfinite(with_packets.depth)
    assert np.abs(with_packets.depth[both] - one_by_one.depth[both]).max() <= 2 * scene.march_settings().tol


_RENDER = """
import json, sys
import fsurf
r = fsurf.render({text!r}, width=24, height=24)
print(json.dumps([r.stats["plan"], r.stats["packets"], "sympy" in sys.modules]))
"""


def test_a_planned_render_finds_the_packet_kernel_without_sympy():
    """A render plan names F's packet kernel; once it is compiled, a new process's cached render uses it."""
    text = "sin(1.5 x) sin(y) sin(z) = -0.1"  # an equation of its own, so that no other test planned it
    run = [sys.executable, "-c", _RENDER.format(text=text)]
    env = dict(os.environ)

    def render():
        done = subprocess.run(run, env=env, capture_output=True, text=True, check=True, timeout=600)
        return json.loads(done.stdout.splitlines()[-1])

    assert render()[0] in ("written", "used")
    plan, packets_used, sympy_imported = render()
    assert plan == "used" and not sympy_imported
    scene = scene_from_text(text)
    expr = resolve_boxes(scene.equation.expr, scene.bounds)
    packet_kernels.load_packet(expr, scene.equation.parameters, scene.equation.text)
    frustum.PACKET_ENTRY.load()
    assert render() == ["used", True, False]
