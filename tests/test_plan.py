"""Render plans (fsurf.kernels.plan, fsurf.render): a cached equation renders without sympy, and only as it should."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import fsurf
from fsurf.kernels import cache
from fsurf.lang.parse import parse
from fsurf.render import _plan_key, _planned
from fsurf.scene import Scene, scene_from_text

EGGCRATE = "sin(x) sin(y) sin(z) = -0.1"
SPHERE = "a := 9\nx^2 + y^2 + z^2 = a"
SMALL = dict(width=32, height=32, method="robust")


@pytest.fixture(scope="module")
def marchers():
    """The robust marcher, the polynomial solver, the shader and the tests' kernels, loaded in this process from the
    machine's cache before any test moves the cache folder (a process keeps what it loaded)."""
    fsurf.render(EGGCRATE, **SMALL)
    fsurf.render(SPHERE, **SMALL)


@pytest.fixture
def fresh(marchers, tmp_path, monkeypatch):
    monkeypatch.setenv("FSURF_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("FSURF_PACKETS", "0")  # robust's plans hold only while the packet marcher cannot run
    return tmp_path


def plans(folder):
    return sorted((folder / "plans").glob("*.json"))


def test_a_second_render_uses_the_plan_and_draws_the_same(fresh):
    for text in (EGGCRATE, SPHERE):  # marched, and solved as a polynomial
        first = fsurf.render(text, **SMALL)
        again = fsurf.render(text, **SMALL)
        assert (first.stats["plan"], again.stats["plan"]) == ("written", "used")
        assert np.array_equal(first.depth, again.depth, equal_nan=True) and again.hit.any()
        assert again.metadata() == first.metadata() and again.stats["solver"] == first.stats["solver"]
        assert str(again.kernel.expr) == str(first.kernel.expr)  # F is still there when asked for
        assert again.kernel.source == first.kernel.source and again.kernel.path == first.kernel.path
    assert len(plans(fresh)) == 2


def test_a_changed_definition_gives_a_new_plan(fresh):
    sine = fsurf.render(f"s := sin(x)\n{EGGCRATE.replace('sin(x)', 's')}", **SMALL)
    cosine = fsurf.render(f"s := cos(x)\n{EGGCRATE.replace('sin(x)', 's')}", **SMALL)
    assert (sine.stats["plan"], cosine.stats["plan"]) == ("written", "written")
    assert sine.kernel.path != cosine.kernel.path
    assert not np.array_equal(sine.depth, cosine.depth)
    valued = fsurf.render(f"b := 0.2\ns := sin(x)\n{EGGCRATE.replace('sin(x)', 's').replace('-0.1', '-b')}", **SMALL)
    revalued = fsurf.render(f"b := 0.3\ns := sin(x)\n{EGGCRATE.replace('sin(x)', 's').replace('-0.1', '-b')}", **SMALL)
    assert revalued.stats["plan"] == "used"  # a parameter's value is read at render time: the same plan
    assert not np.array_equal(valued.depth, revalued.depth)


def test_a_damaged_plan_is_rebuilt(fresh, monkeypatch):
    from fsurf.kernels import surface

    monkeypatch.setattr(surface, "_loaded", {})  # as in a new process: the kernel's file is written in this cache
    monkeypatch.setattr(cache, "_modules", {})
    fsurf.render(EGGCRATE, **SMALL)
    (plan,) = plans(fresh)
    plan.write_text('{"format": 1, "kernel"')
    assert fsurf.render(EGGCRATE, **SMALL).stats["plan"] == "written"
    facts = json.loads(plan.read_text())  # whole again
    assert fsurf.render(EGGCRATE, **SMALL).stats["plan"] == "used"

    kernel = fresh / "kernels" / f"k_{facts['kernel']['digest']}.py"
    source = kernel.read_text()
    kernel.write_text(source.replace("return f, fx, fy, fz", "return f, fx, fy, -fz"))
    monkeypatch.setattr(cache, "_modules", {})  # as in a new process: the kernel is read from its file
    monkeypatch.setattr(surface, "_loaded", {})
    assert fsurf.render(EGGCRATE, **SMALL).stats["plan"] == "written"  # the changed file is not trusted
    kernel.write_text(source)
    assert fsurf.render(EGGCRATE, **SMALL).stats["plan"] == "used"

    facts["marcher"]["entries"] = [["fsurf.march.robust", "no such marcher"]]
    plan.write_text(json.dumps(facts))
    assert fsurf.render(EGGCRATE, **SMALL).stats["plan"] == "written"


def test_robust_plans_hold_only_while_the_pre_pass_and_packets_cannot_run(fresh, monkeypatch):
    from fsurf.march import packets

    fsurf.render(EGGCRATE, **SMALL)
    scene = scene_from_text(EGGCRATE).set("method", "robust").set("size", (32, 32))
    assert _planned(scene, _plan_key(scene)) is not None
    big = scene.set("size", (256, 256))  # the empty-space pre-pass pays off from 256² on
    assert _plan_key(big) == _plan_key(scene) and _planned(big, _plan_key(big)) is None
    assert _planned(big.set("set", {"skip_empty": 0}), _plan_key(scene)) is not None
    monkeypatch.setattr(packets, "enabled", lambda: True)
    monkeypatch.setattr(packets.ENTRY, "cached", lambda: True)
    assert _planned(scene, _plan_key(scene)) is None  # packets could march it now: choose again


def test_a_robust_plan_gives_way_where_the_pre_pass_would_run(fresh, monkeypatch):
    """The plan asks the pre-pass's own rule (skip.pays_off), not a copy of it: where skipping is wanted now
    (here forced, as tests/march/test_skip.py forces it), the render skips rather than replaying the plan."""
    from fsurf.march import skip

    assert fsurf.render(EGGCRATE, **SMALL).stats["plan"] == "written"
    skip.ENTRY.load()
    monkeypatch.setattr(skip, "pays_off", lambda expr, rays: True)
    again = fsurf.render(EGGCRATE, **SMALL)
    assert again.stats["skip_empty"] and again.stats["plan"] != "used"


def test_scenes_that_need_f_have_no_plan(fresh):
    assert _plan_key(scene_from_text(EGGCRATE).set("view", "fit")) is None
    parsed = Scene().apply(parse(EGGCRATE)[0][0])  # parsed in full, outside the meaning cache: no meaning key
    assert fsurf.render(parsed, **SMALL).stats["plan"].startswith("none")


CACHED = """
import sys
from pathlib import Path

import fsurf
from fsurf.ui.cli import main

folder = Path(sys.argv[1])
script = folder / "torus.fsurf"
script.write_text("a := 0.5 in 0:1\\nr := sqrt(x^2 + y^2)\\n(r - 2)^2 + z^2 = a\\nmethod robust\\nsize 48x48\\n")
assert main(["render", "sin(x) sin(y) sin(z) = -0.1", "--bounds", "-5:5", "--size", "256x256",
             "-o", str(folder / "f.png")]) == 0
assert main(["run", str(script), "-o", str(folder / "torus.png")]) == 0
r = fsurf.render("a := 0.2\\nx^2 + y^2 + z^2 + sin(3x) = 9 + a", width=48, height=48, method="robust")
print("sympy" in sys.modules, r.stats["plan"])
"""


def test_a_cached_render_never_imports_sympy(tmp_path):
    """A new process: the CLI's render (certified, 256²), a script with a definition and a parameter, and
    fsurf.render; the second process finds every plan and imports no sympy."""
    run = [sys.executable, "-c", textwrap.dedent(CACHED), str(tmp_path)]
    env = {**os.environ, "FSURF_PACKETS": "0"}  # robust's plans hold only while packets cannot run (`fsurf warmup`)
    subprocess.run(run, check=True, capture_output=True, env=env)
    done = subprocess.run(run, check=True, capture_output=True, text=True, env=env)
    assert done.stdout.split("\n")[-2] == "False used", done.stdout + done.stderr


def _sample(folder, function: str, name: str = "bl.npz") -> None:
    """A band-limited field sampled periodically on [-π, π]³ (its series is exact), written by `fsurf sample`."""
    from fsurf.ui.cli import main

    grid = ["--grid", "16", "--bounds=-pi:pi", "--periodic", "-o", str(folder / name)]
    assert main(["sample", function, *grid]) == 0


def test_fourier_terms_are_planned_with_their_data_and_the_bounds(fresh, monkeypatch):
    """A fourier() render's plan keeps its terms' specs and prepares them again from their files, so it is
    used while the files and the bounds (which a term with no box spans) are as they were, and the image is
    the one F itself gives; a changed file, or other bounds, gets a plan of its own."""
    monkeypatch.chdir(fresh)
    _sample(fresh, "cos(x) + cos(y) + cos(z)")
    text, view = 'fourier("bl.npz") = 0.5', dict(width=32, height=32, bounds=(-3, 3))

    def full(text, **view):  # parsed in full, outside the meaning cache: no plan
        return fsurf.render(Scene().apply(parse(text)[0][0]), **view)

    first, again = fsurf.render(text, **view), fsurf.render(text, **view)
    assert (first.stats["plan"], again.stats["plan"]) == ("written", "used")
    assert first.stats["method"] == "certified" and again.kernel.fourier and again.hit.mean() > 0.2
    assert np.array_equal(first.depth, again.depth, equal_nan=True)
    assert np.array_equal(again.depth, full(text, **view).depth, equal_nan=True)

    wider = dict(view, bounds=(-3.5, 3.5))
    assert fsurf.render(text, **wider).stats["plan"] == "written"
    assert np.array_equal(fsurf.render(text, **wider).depth, full(text, **wider).depth, equal_nan=True)

    stamp = os.stat(fresh / "bl.npz").st_mtime_ns
    _sample(fresh, "cos(x) + cos(y) + 0.5 cos(2z)")
    os.utime(fresh / "bl.npz", ns=(stamp + 10**9, stamp + 10**9))  # a later file, whatever the clock's step
    changed = fsurf.render(text, **view)
    assert changed.stats["plan"] == "written"
    assert not np.array_equal(changed.depth, first.depth, equal_nan=True)
    assert np.array_equal(changed.depth, full(text, **view).depth, equal_nan=True)


CACHED_FOURIER = """
import sys

import fsurf

r = fsurf.render('fourier("bl.npz") + 0.2 sin(x) = 0.5', width=48, height=48, bounds=(-3, 3))
print("sympy" in sys.modules, r.stats["plan"], r.hit.mean())
"""


def test_a_cached_fourier_render_never_imports_sympy(tmp_path):
    """A fourier() term and an elementary one: the second process renders from the plan without sympy."""
    _sample(tmp_path, "cos(x) + cos(y) + cos(z)")
    run = [sys.executable, "-c", CACHED_FOURIER]
    first = subprocess.run(run, check=True, capture_output=True, text=True, cwd=tmp_path)
    again = subprocess.run(run, check=True, capture_output=True, text=True, cwd=tmp_path)
    assert first.stdout.split()[:2] == ["True", "written"], first.stdout + first.stderr
    assert again.stdout.split() == ["False", "used", first.stdout.split()[2]], again.stdout + again.stderr
