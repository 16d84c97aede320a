"""The `fsurf` command as a user runs it: a subprocess, real files, exit codes and messages."""

import io
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers.cache import fresh_cache

from fsurf import image
from fsurf.ui import cli

EGGCRATE = "sin(x) sin(y) sin(z) = -0.1"


def fsurf(*args, env=None, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "fsurf", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        cwd=cwd,
        timeout=300,
    )


def test_render_png_and_exr(tmp_path):
    png, exr = tmp_path / "egg.png", tmp_path / "egg.exr"
    r = fsurf("render", EGGCRATE, "--size", "40x32", "--bounds", "-5:5", "--eye", "12,9,15", "-o", str(png), "--stats")
    assert r.returncode == 0, r.stderr
    assert "evaluations per ray" in r.stdout and "march" in r.stdout
    png_data = image.read(png)
    assert png_data.pixels.shape == (32, 40, 4)
    assert png_data.metadata["fsurf:equation"] == EGGCRATE
    r = fsurf("render", EGGCRATE, "--size", "40x32", "--eye", "-12,9,-15", "--bounds=-5:5", "-o", str(exr))
    assert r.returncode == 0, r.stderr
    exr_data = image.read(exr)
    # unproven: the certified default marks where a proof ran out (none here)
    assert exr_data.channels == ["R", "G", "B", "A", "Z", "evals", "unproven", "N.x", "N.y", "N.z", "P.x", "P.y", "P.z"]
    assert (exr_data.pixels[..., 6] == 0).all()
    alpha = exr_data.pixels[..., 3]
    z = exr_data.pixels[..., 4]
    assert (alpha > 0).any() and np.isfinite(z[alpha > 0]).all() and np.isinf(z[alpha == 0]).all()
    assert "eye -12, 9, -15" in exr_data.metadata["fsurf:camera"]


def test_show_code_prints_the_kernel():
    r = fsurf("render", "a := 2; x^2 + y^2 = a z", "--show-code")
    assert r.returncode == 0, r.stderr
    assert "def surface(x, y, z, p):" in r.stdout
    assert "a = p[0]" in r.stdout
    assert "# equation:   x^2 + y^2 = a z" in r.stdout


def test_a_second_process_finds_the_kernel_in_the_cache(tmp_path):
    env = {"FSURF_CACHE_DIR": str(fresh_cache(tmp_path / "cache"))}
    args = ("render", "x^2 + y^2 + z^2 = 1.2345", "--method", "robust", "--size", "8x8", "-o", str(tmp_path / "s.png"))
    args += ("--stats",)
    first, second = fsurf(*args, env=env), fsurf(*args, env=env)
    assert first.returncode == second.returncode == 0, first.stderr + second.stderr
    assert "kernel compiled" in first.stdout
    assert "kernel from cache" in second.stdout


def test_a_new_equation_says_what_it_compiled(tmp_path):
    """The certified default compiles a new equation's interval kernels: said as the equation's, not as a
    marcher compiled for this machine (which happens once, not for every new equation)."""
    env = {"FSURF_CACHE_DIR": str(fresh_cache(tmp_path / "cache"))}
    args = ("render", "sin(x) + y^2 + z^2 = 0.4321", "--size", "8x8", "-o", str(tmp_path / "s.png"), "--stats")
    r = fsurf(*args, env=env)
    assert r.returncode == 0, r.stderr
    assert re.search(r"kernel compiled in [\d.]+ s, its marcher's kernels in [\d.]+ s", r.stdout), r.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (("render", "sinn(x) = y", "-o", "out.png"), "unknown function 'sinn'"),
        (("render", "x^2 + (y = 1", "-o", "out.png"), "error: line 1"),
        (("render", "xy = 1", "-o", "out.png"), "write x*y or x y"),
        (("render", EGGCRATE, "--size", "0x0", "-o", "out.png"), "image size"),
        (("render", EGGCRATE, "--bounds", "5:-5", "-o", "out.png"), "min < max"),
        (("render", EGGCRATE, "--eye", "0,0,0", "-o", "out.png"), "look-at"),
        (("render", EGGCRATE, "--fov", "180", "-o", "out.png"), "fov"),
        (("render", EGGCRATE, "--size", "8x8", "-o", "no/such/folder/out.png"), "does not exist"),
        (("render", EGGCRATE, "--size", "8x8", "-o", "out.bmpx"), "unknown image format"),
        (("render", EGGCRATE), "-o FILE"),
        (("run", "missing.fsurf"), "cannot read"),
        (("render", "a := 1; x^2 + y^2 + z^2 = a; animate a from 1 to 2", "-o", "out.png"), "fsurf animate"),
        (("render",), "error:"),
    ],
)
def test_user_errors_exit_2_with_a_clear_message(tmp_path, args, message):
    r = fsurf(*args, cwd=tmp_path)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith("error:"), r.stderr
    assert message in r.stderr
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_run_a_script(tmp_path):
    script = tmp_path / "scene.fsurf"
    script.write_text(
        "# a torus with a parameter\n"
        "a := 0.4\n"
        "(x^2 + y^2 + z^2 + 1 - a^2)^2 = 4 (x^2 + y^2)\n"
        "size 24x24; bounds -2:2\n"
        "orbit theta=30, phi=-30, distance=6\n"
        'save "one.png"\n'
        "a := 0.2\n"
        'save "two.exr"\n'
    )
    r = fsurf("run", str(script), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    one, two = image.read(tmp_path / "one.png"), image.read(tmp_path / "two.exr")
    assert one.pixels.shape == (24, 24, 4)
    # the thinner torus covers fewer pixels
    assert (two.pixels[..., 3] > 0).sum() < (one.pixels[..., 3] > 0).sum()


def test_script_errors_point_into_the_script(tmp_path):
    script = tmp_path / "bad.fsurf"
    script.write_text("size 8x8\nx^2 + y^2 = cosh(z) +\n")
    r = fsurf("run", str(script), cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "bad.fsurf" in r.stderr and "line 2" in r.stderr and "^" in r.stderr


def test_dispatch_options_parse():
    import argparse

    parser = argparse.ArgumentParser()
    cli.add_dispatch_arguments(parser)
    args = parser.parse_args(["--workers", "3", "--scheduler", "tcp://10.0.0.1:8786"])
    assert (args.workers, args.scheduler) == (3, "tcp://10.0.0.1:8786")


def test_the_progress_bar_draws_only_on_a_terminal():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    shown, hidden = Terminal(), io.StringIO()
    for stream in (shown, hidden):
        bar = cli.ProgressBar("tiles", stream)
        for done in (1, 2, 4):
            bar(done, 4)
    assert "tiles [" in shown.getvalue() and shown.getvalue().rstrip().endswith("s") and "4/4" in shown.getvalue()
    assert hidden.getvalue() == ""
