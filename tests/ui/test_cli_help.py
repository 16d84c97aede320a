"""The CLI's help, version and messages for a first-time user: every option says its form and default."""

import argparse
import os
import re
import subprocess
import sys

import pytest

from fsurf.camera import DEFAULT_OFFSET, Orbit, Pinhole
from fsurf.scene import Scene
from fsurf.shade import BACK, FRONT
from fsurf.ui import cli
from fsurf.version import __version__


def fsurf(*args, env=None, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "fsurf", *args],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        cwd=cwd,
        timeout=300,
    )


def commands():
    parser = cli._parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


@pytest.mark.parametrize("command", sorted(commands()))
def test_every_option_shows_its_form_and_default(command):
    parser = commands()[command]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or not action.option_strings:
            continue
        text = action.help or ""
        assert "(default: " in text or "(required" in text, f"fsurf {command} {action.option_strings[0]}: {text!r}"
        if action.nargs != 0:  # an option that takes a value names its form
            assert action.metavar or action.choices, f"fsurf {command} {action.option_strings[0]} has no form"
        assert action.metavar != "VALUE", f"fsurf {command} {action.option_strings[0]} says VALUE, not its form"


def test_the_help_defaults_are_the_scenes():
    """The defaults --help states are written out (so it needs no sympy): they must be the real ones."""
    scene, help_of = Scene(), {o: d for o, (_, _, d) in cli.SCENE_HELP.items()}
    assert help_of["--size"] == f"{scene.width}x{scene.height}"
    assert help_of["--bounds"] == "-5:5" and scene.bounds == ((-5.0, 5.0),) * 3
    assert "12,9,15" in help_of["--eye"] and Pinhole().eye == DEFAULT_OFFSET == scene.camera.eye
    assert help_of["--up"] == ",".join(f"{v:g}" for v in Pinhole().up)
    assert help_of["--fov"] == f"{Pinhole().fov:g}" and help_of["--method"] == scene.method
    assert help_of["--front"] == cli._hex(FRONT) and help_of["--back"] == cli._hex(BACK)
    assert help_of["--view"] == scene.view
    assert Orbit().fov == Pinhole().fov


def test_version():
    done = fsurf("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"fsurf {__version__}"


def test_help_imports_none_of_the_heavy_stages():
    done = subprocess.run(
        [sys.executable, "-c", "import sys; from fsurf.ui import cli; cli._parser().format_help(); "
         "print(sorted(m for m in ('sympy', 'numba', 'numpy', 'lark', 'OpenImageIO', 'prompt_toolkit')"
         " if m in sys.modules))"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]", done.stdout


def test_fsurf_render_and_mesh_stay_the_functions_when_their_modules_load():
    # `import fsurf` loads nothing heavy (the CLI and `fsurf serve`'s clients start at once); the
    # modules fsurf.render and fsurf.mesh, imported later, must not take the functions' names
    code = (
        "import sys, fsurf; heavy = 'numpy' in sys.modules; import fsurf.mesh.cells, fsurf.render, fsurf.app.mesh;"
        "from fsurf import mesh, render; print(heavy, callable(fsurf.render), callable(fsurf.mesh), mesh is fsurf.mesh,"
        " render.__module__, fsurf.Render.__name__, fsurf.Mesh.__name__, 'render' in dir(fsurf))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.stdout.split() == ["False", "True", "True", "True", "fsurf.render", "Render", "Mesh", "True"], (
        done.stderr
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (("render", "spin.fsurf", "-o", "x.png"), "'spin.fsurf' is a script, not an equation: run it with 'fsurf run"),
        (("render", "x^2 + y^2 + z^2 = 1", "--eye", "3,2,4", "--theta", "30", "-o", "x.png"), "--eye and --theta"),
        (("render", "x^2 + y^2 + z^2 = 1", "--up", "0,0,1", "--distance", "9", "-o", "x.png"), "--up and --distance"),
        (("render", "x^2 + y^2 + z^2 = 1", "--fit", "--look-at", "1,0,0", "-o", "x.png"), "--look-at and --fit"),
    ],
)
def test_first_time_mistakes_get_one_clear_sentence(args, message, tmp_path):
    done = fsurf(*args, cwd=tmp_path)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_render_says_what_it_wrote(tmp_path):
    out = tmp_path / "s.png"
    done = fsurf("render", "x^2 + y^2 + z^2 = 1", "--size", "8x8", "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"wrote {out}" and out.exists()


def test_the_evals_view_prints_its_scale(tmp_path):
    done = fsurf("render", "x^2 + y^2 + z^2 = 1", "--size", "16x16", "--view", "evals", "-o", str(tmp_path / "e.png"))
    assert done.returncode == 0, done.stderr
    assert re.search(r"evals view: point evaluations per pixel: 1 black, \d+ purple, .*, \d+ yellow", done.stdout)
