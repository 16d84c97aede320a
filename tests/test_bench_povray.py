"""POV-Ray as a baseline: F in its function syntax, a camera casting fsurf's rays, depth back through a PNG.

The translator's text is checked everywhere; what needs POV-Ray itself (its
values of the translated F, the camera match on a sphere, its max_gradient
report) runs only where `povray` is on the PATH.
"""

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
import sympy

from bench import povray as table
from bench import scenes
from bench.baselines import povray
from fsurf.errors import FsurfError
from fsurf.kernels.surface import compile_surface
from fsurf.scene import scene_from_text
from fsurf.symbols import X, Y, Z

needs_povray = pytest.mark.skipif(shutil.which("povray") is None, reason="needs POV-Ray (`povray` on the PATH)")


def pov(text: str) -> str:
    return povray.pov_function(scene_from_text(text))


@pytest.mark.parametrize(
    "text, expected",
    [
        ("x^2 + y^2 + z^2 = 1", "x*x + y*y + z*z - 1"),
        ("log(x) = y", "ln(x) - y"),
        ("sign(x) = 0.5", "select(x, -1, 0, 1) - 0.5"),
        ("cbrt(x) = y", "select(x, -pow(-(x), 1/3), pow(x, 1/3)) - y"),
        ("a := -0.25; a x = min(y, z, 1)", "(-0.25)*x - min(1, y, z)"),
        ("sqrt(x) + 1/sqrt(y) = 1/z^2", "sqrt(x) + 1/sqrt(y) - 1/(z*z)"),
        ("x/(2 y) = 1/(y^2 (z - 1)^3)", "0.5*x/y - 1/(y*y*pow(z - 1, 3))"),
        ("atan2(y, x) = abs(z)^1.5", "atan2(y, x) - pow(abs(z), 1.5)"),
        ("x^7 = 2^y", "pow(x, 7) - pow(2, y)"),
    ],
)
def test_translated_text(text, expected):
    assert pov(text) == expected


def test_every_function_the_language_offers_translates():
    names = "sin cos tan asin acos atan sinh cosh tanh exp log sqrt cbrt abs sign".split()
    text = " + ".join(f"{n}(x/9)" for n in names) + " + atan2(x, y) + min(x, y) + max(y, z) + hypot(x, z) = 0"
    printed = pov(text)
    for name in [n for n in names if n not in ("log", "cbrt", "sign")] + ["ln", "select", "atan2", "min", "max"]:
        assert f"{name}(" in printed, name
    assert "log(" not in printed  # POV-Ray's log is base 10


def test_what_has_no_equivalent_is_a_clear_error(tmp_path):
    with pytest.raises(FsurfError, match="no equivalent of Heaviside"):
        povray.PovPrinter({X: "x"}).expr(sympy.Heaviside(X))
    np.save(tmp_path / "cube.npy", np.random.default_rng(0).normal(size=(4, 4, 4)))
    with pytest.raises(FsurfError, match="no equivalent of Fourier"):
        pov(f'fourier("{tmp_path / "cube.npy"}") = 0')
    with pytest.raises(FsurfError, match="bounded scene"):
        povray.pov_scene(scene_from_text("x^2 + y^2 + z^2 = 1; bounds none"), 0.001, 2.0)


def test_depth_survives_the_png(tmp_path):
    """Distances encoded as the depth pass's pigment does, quantised to 16 bits, decode to within the fine step."""
    import OpenImageIO as oiio

    near, far = 3.0, 20.0
    rng = np.random.default_rng(1)
    depth = rng.uniform(near, far, size=(16, 24))
    depth[0, 0], depth[0, 1], depth[0, 2] = near, far, np.inf
    wraps = near + (np.arange(1, 25)[:, None] / povray.FINE + np.array([-1e-7, 1e-7])) * (far - near)
    depth[1:13, :4] = wraps.reshape(12, 4)  # just either side of where green wraps
    s = np.where(np.isfinite(depth), (depth - near) / (far - near), 0.0)
    rgb = np.stack([s, np.mod(s * povray.FINE, 1.0), np.ones_like(s)], axis=-1)
    rgb[0, 2] = 0.0  # no hit: the background is black
    path = tmp_path / "depth.png"
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(24, 16, 3, "uint16"))
    assert out.write_image(np.round(rgb * povray.LEVELS).astype(np.uint16))
    out.close()
    back = povray.read_depth(path, near, far)
    assert np.isinf(back[0, 2])
    hit = np.isfinite(depth)
    step = (far - near) / (povray.LEVELS * povray.FINE)
    assert np.abs(back[hit] - depth[hit]).max() <= step
    # red alone would be 256 times coarser: the test would see it
    assert np.abs(near + np.round(s[hit] * povray.LEVELS) / povray.LEVELS * (far - near) - depth[hit]).max() > 10 * step


# --- with POV-Ray ------------------------------------------------------------------


def pov_values(function: str, points, folder) -> np.ndarray:
    """POV-Ray's own values of `function` at points, printed by #debug from a parse-only run."""
    lines = "".join(f'#debug concat("v=", str(F({x!r}, {y!r}, {z!r}), 0, 16), "\\n")\n' for x, y, z in points)
    source = f"#version 3.7;\nglobal_settings {{ assumed_gamma 1.0 }}\n#declare F = function {{ {function} }};\n{lines}"
    (folder / "values.pov").write_text(source)
    done = subprocess.run(
        ["povray", "-D", "-F", "+W1", "+H1", "+Ivalues.pov"], cwd=folder, capture_output=True, text=True, timeout=120
    )
    found = re.findall(r"v=(\S+)", done.stdout + done.stderr)
    assert len(found) == len(points), done.stderr[-2000:]
    return np.array([float(v.replace("-nan", "nan")) for v in found])


@needs_povray
@pytest.mark.parametrize(
    "text",
    [
        "sin(x) sin(y) sin(z) = -0.1",
        "a := 0.3; (x^2+y^2+z^2+1-a^2)^2 = 4(x^2+y^2)",
        "log(x^2 + 1) + exp(-y) tanh(z) = atan2(y, x) - cbrt(x - 0.5) sign(z)",
        "max(sqrt(x^2+y^2+z^2)*30 - 25, abs(sin(30x) cos(30y) + sin(30y) cos(30z) + sin(30z) cos(30x)) - 0.2) = 0",
        "sqrt(1 - x^2 - y^2) = z",
    ],
)
def test_povray_computes_the_same_f(text, tmp_path):
    """POV-Ray's values of the translated F equal fsurf's compiled kernel's, NaN (sqrt of a negative) included."""
    scene = scene_from_text(text)
    names = tuple(sorted(s.name for s in scene.equation.expr.free_symbols if s not in (X, Y, Z)))
    kernel = compile_surface(scene.equation.expr, names)
    p = kernel.parameter_array(scene.env.parameters)
    points = np.random.default_rng(2).uniform(-1.3, 1.3, size=(12, 3))
    expected = np.array([kernel.surface(*point, p)[0] for point in points])
    got = pov_values(povray.pov_function(scene), points.tolist(), tmp_path)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)  # NaN where sqrt is of a negative, in both


CAMERAS = [
    "(x-0.7)^2 + (y-0.3)^2 + (z+0.2)^2 = 1\nbounds -2:2\neye 4, 3, 5\nfov 35",
    "(x-0.7)^2 + (y-0.3)^2 + (z+0.2)^2 = 1\nbounds -2:2\neye 1, -4, 2\nup 0, 0, 1\nlook_at 0.5, 0, 0\nfov 50",
    "(x-0.7)^2 + (y-0.3)^2 + (z+0.2)^2 = 1\nbounds -2:2\norbit theta=40, phi=25, distance=6\nfov 30",
]


def exact_sphere(o, d):
    ex = scenes.exact()
    t0, t1, inside = ex.clip_to_box(o, d, (-2.0,) * 3, (2.0,) * 3)
    depth = ex.sphere_depth(o, d, (0.7, 0.3, -0.2), 1.0, np.where(inside, t0, 0), np.where(inside, t1, 0))
    return np.where(inside, depth, np.inf)


@needs_povray
@pytest.mark.parametrize("text", CAMERAS)
def test_povray_casts_fsurfs_rays(text):
    """POV-Ray's depth of an off-centre sphere, in a 48×32 image, meets the exact depth on fsurf's rays.

    Every pixel agrees on hit or miss, and where both hit POV-Ray lies
    within its accuracy beyond the surface (its hit is the far end of its
    last bracket). Rays through a pixel's corner instead of its centre
    (a half-pixel slip) would disagree on the silhouette: checked too.
    """
    width, height = 48, 32
    done = povray.povray_render(text, width, height, max_gradient=8.0, repeats=1)
    o, d = povray.scene_rays(text, width, height)
    exact = exact_sphere(o, d)
    assert np.isfinite(exact).sum() > 100
    np.testing.assert_array_equal(np.isfinite(done.depth), np.isfinite(exact))
    hit = np.isfinite(exact)
    behind = done.depth[hit] - exact[hit]
    resolution = povray.depth_resolution(scene_from_text(text))[1]
    assert behind.min() >= -2 * resolution
    assert behind.max() <= povray.ACCURACY + 2 * resolution
    from fsurf.camera import rays

    _, slipped = rays(scene_from_text(text).camera, width, height, jitter=(0.0, 0.0))
    assert (np.isfinite(exact_sphere(o, slipped)) != np.isfinite(done.depth)).sum() > 0


@needs_povray
def test_povray_reports_the_gradient_it_found_and_holes_follow_from_too_low_a_bound():
    text = "x^2 + y^2 + z^2 = 1\nbounds -2:2\neye 4, 3, 5\nfov 35"
    low = povray.povray_render(text, 32, 32, repeats=1)
    assert low.max_gradient is not None and low.max_gradient > povray.MAX_GRADIENT and low.advice == "holes"
    o, d = povray.scene_rays(text, 32, 32)
    ex = scenes.exact()
    t0, t1, inside = ex.clip_to_box(o, d, (-2.0,) * 3, (2.0,) * 3)
    exact = np.where(inside, ex.sphere_depth(o, d, (0, 0, 0), 1.0, np.where(inside, t0, 0), t1), np.inf)
    assert table.compare(low.depth, exact, 1.0, 1e-3)["missed"] > 0.5
    bound = 2 * math.sqrt(12)  # |∇F| = 2|p| ≤ 2 · the box's corner distance
    good = povray.povray_render(text, 32, 32, max_gradient=bound, repeats=1)
    assert table.compare(good.depth, exact, 1.0, 1e-3)["missed"] == 0


def test_without_povray_the_table_keeps_fsurfs_rows(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    result = table.measure([(scenes.SPHERE, 12)], 1, log=lambda *a, **k: None)
    assert [row["renderer"] for row in result.rows] == ["fsurf robust", "fsurf certified"]
    assert any("needs POV-Ray" in note for note in result.notes)
    assert all(row["missed"] == 0 for row in result.rows)


@needs_povray
def test_with_povray_the_table_has_its_rows():
    result = table.measure([(scenes.SPHERE, 16)], 1, log=lambda *a, **k: None)
    rows = {row["renderer"]: row for row in result.rows}
    assert {"POV-Ray default", "POV-Ray at sampled max |∇F|", "fsurf robust", "fsurf certified"} <= set(rows)
    assert rows["POV-Ray at sampled max |∇F|"]["missed"] == 0
    assert 0 < rows["POV-Ray at sampled max |∇F|"]["err_max"] * scenes.SPHERE.size <= povray.ACCURACY * 1.01


def _csg():
    from bench import hard_scenes

    return next(s for s in hard_scenes.SCENES if s.name == "sphere minus 3 cylinders")


def test_the_hard_scenes_table_is_skipped_cleanly_without_povray(monkeypatch):
    monkeypatch.setattr(table, "povray_missing", lambda: "skipped: needs POV-Ray")
    done = table.hard(16, 1, [_csg()], log=lambda *a, **k: None)
    assert done.skipped == "skipped: needs POV-Ray" and not done.rows


@needs_povray
def test_povray_on_a_hard_scene_meets_the_dense_reference():
    """At the sampled max |∇F| POV-Ray finds every first hit of the CSG difference on fsurf's rays: the
    translated F, the camera and the reference agree; fsurf's default misses none either."""
    done = table.hard(16, 1, [_csg()], log=lambda *a, **k: None)
    rows = {row["renderer"]: row for row in done.rows}
    assert list(rows)[0] == "POV-Ray default" and {"fsurf robust", "fsurf certified"} <= set(rows)
    assert rows["POV-Ray at sampled max |∇F|"]["missed_n"] == 0
    assert rows["fsurf certified"]["missed_n"] == 0 and rows["fsurf certified"]["err_max"] < 1e-6
